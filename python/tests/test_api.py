"""The Python API against the CLI on the same flags, its errors, and the GIL release."""

import csv
import json
import math
import os
import threading
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

import vs3d
from conftest import cli


def read_csv_text(path: Path):
    with open(path, newline="") as f:
        return list(csv.reader(f))


def assert_columns_equal(cols: dict, path: Path):
    """Every column of `cols` (as vs3d parsed it) equals the CSV file the CLI wrote, cell for cell."""
    rows = read_csv_text(path)
    header, body = rows[0], rows[1:]
    assert list(cols) == header
    for j, name in enumerate(header):
        want = [r[j] for r in body]
        got = cols[name]
        assert len(got) == len(want), name
        for g, w in zip(got, want):
            if w == "":
                assert isinstance(g, str) and g == "" or (isinstance(g, float) and math.isnan(g)), (name, g)
            elif got.dtype.kind == "f":
                assert g == float(w), (name, g, w)
            else:
                assert g == w, (name, g, w)


GEOMETRY = dict(geometry=True, angle=150, axis=(0.3, 0.2, 1.0), translation=(0.01, 0, -0.05),
                duration=12, lam=0.3, pivot="centroid")
GEOMETRY_ARGS = ["simulate", "--geometry", "--angle", "150", "--axis", "0.3,0.2,1.0",
                 "--translation", "0.01,0,-0.05", "--duration", "12", "--lambda", "0.3",
                 "--pivot", "centroid"]


def test_simulate_geometry_equals_the_cli(vs3d_bin, tmp_path):
    cli(vs3d_bin, *GEOMETRY_ARGS, "--out", tmp_path / "cli", "--no-plots")
    run = vs3d.simulate(out=tmp_path / "py", no_plots=True, **GEOMETRY)
    assert run.exit_code == 0
    # The same files, byte for byte.
    for name in ("summary.json", "trajectory.csv"):
        assert (tmp_path / "py" / name).read_bytes() == (tmp_path / "cli" / name).read_bytes(), name
    assert run.summary == json.loads((tmp_path / "cli" / "summary.json").read_text())
    assert_columns_equal(run.trajectory, tmp_path / "cli" / "trajectory.csv")
    # In memory (no out=): the same summary and columns, and nothing written.
    mem = vs3d.simulate(**GEOMETRY)
    assert mem.out is None
    assert mem.summary == run.summary
    assert_columns_equal(mem.trajectory, tmp_path / "cli" / "trajectory.csv")


def test_simulate_writes_nothing_without_out(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    run = vs3d.simulate(geometry=True, angle=40, duration=3)
    assert len(run.trajectory["t"]) == 91
    assert list(tmp_path.iterdir()) == []


def test_simulate_plots_only_with_out(tmp_path):
    vs3d.simulate(out=tmp_path, geometry=True, angle=40, duration=3)
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "error_twist.png", "image_plane.png", "projection_plane.png", "summary.json", "trajectory.csv"]


def test_simulate_vision_equals_the_cli(vs3d_bin, tmp_path):
    args = ["simulate", "--angle", "60", "--duration", "1", "--keyframes", "0"]
    cli(vs3d_bin, *args, "--out", tmp_path / "cli", "--no-plots")
    run = vs3d.simulate(out=tmp_path / "py", no_plots=True, angle=60, duration=1, keyframes=0)
    assert run.summary["mode"] == "vision"
    want = json.loads((tmp_path / "cli" / "summary.json").read_text())
    assert run.summary == want
    assert (tmp_path / "py" / "trajectory.csv").read_bytes() == (tmp_path / "cli" / "trajectory.csv").read_bytes()
    assert_columns_equal(run.trajectory, tmp_path / "cli" / "trajectory.csv")


def strip_paths(d: dict) -> dict:
    """replay.json names its own output files; everything else must be equal."""
    return {k: v for k, v in d.items() if k not in ("csv",)}


def test_replay_equals_the_cli(vs3d_bin, datasets, tmp_path):
    seq = datasets / "sequences" / "vision-122deg-centroid"
    cli(vs3d_bin, "replay", seq, "--out", tmp_path / "cli", "--no-plots", "--lambda", "0.25")
    rp = vs3d.replay(seq, out=tmp_path / "py", no_plots=True, lam=0.25)
    assert rp.exit_code == 0
    want = json.loads((tmp_path / "cli" / "replay.json").read_text())
    assert strip_paths(rp.summary) == strip_paths(want)
    assert rp.summary["csv"] == str(tmp_path / "py" / "replay.csv")
    assert_columns_equal(rp.frames, tmp_path / "cli" / "replay.csv")
    mem = vs3d.replay(seq, lam=0.25)
    assert strip_paths(mem.summary) == strip_paths(want)
    assert_columns_equal(mem.frames, tmp_path / "cli" / "replay.csv")
    df = mem.to_pandas()
    assert len(df) == want["frames"] and list(df.columns) == read_csv_text(tmp_path / "cli" / "replay.csv")[0]


def test_basin_equals_the_cli(vs3d_bin, tmp_path):
    r = cli(vs3d_bin, "basin", "--trials", "24", "--seed", "5", "--json")
    want = json.loads(r.stdout)
    got = vs3d.basin(trials=24, seed=5)
    for d in (want, got):
        d.pop("wall_time_s")
    assert got == want
    assert got["trials"] == 24


def points_file(path: Path, pts) -> Path:
    path.write_text(json.dumps({"points": np.asarray(pts).tolist()}))
    return path


def test_diagnose_and_law_equal_the_cli(vs3d_bin, datasets, tmp_path):
    target = json.loads((datasets / "paper_target_37.json").read_text())["points"]
    current = json.loads((datasets / "examples" / "current_30deg.json").read_text())["points"]
    r = cli(vs3d_bin, "diagnose", "--target", datasets / "paper_target_37.json",
            "--current", datasets / "examples" / "current_30deg.json", "--lambda", "0.4",
            "--interaction", "mean", "--json")
    want = json.loads(r.stdout)
    got = vs3d.diagnose(np.array(target), np.array(current), lam=0.4, interaction="mean")
    assert got == want
    # A points file path works as well as an array.
    assert vs3d.diagnose(datasets / "paper_target_37.json", datasets / "examples" / "current_30deg.json",
                         lam=0.4, interaction="mean") == want
    tw = vs3d.law(np.array(target), np.array(current), lam=0.4, interaction="mean")
    assert tw.shape == (6,) and tw.dtype == np.float64
    assert tw.tolist() == want["twist"]


def test_law_of_a_pure_translation_is_lambda_p():
    # e = s − s* = p at every point; L = [−I, [s]×] gives L⁺e = [−p; 0], so v = λ p, ω = 0.
    t = np.array([[0.1, 0.0, 0.5], [0.0, 0.1, 0.6], [-0.1, -0.05, 0.55], [0.05, -0.1, 0.5]])
    p = np.array([0.01, -0.02, 0.03])
    tw = vs3d.law(t, t + p, lam=0.5)
    np.testing.assert_allclose(tw, [0.005, -0.01, 0.015, 0, 0, 0], atol=1e-12)
    # The adaptive gain at x = ‖L⁺e‖∞ = 0.03: λ = (λ0 − λ∞) exp(−λ'0 x / (λ0 − λ∞)) + λ∞.
    l0, linf, s0 = 4.0, 0.4, 30.0
    lam = (l0 - linf) * math.exp(-s0 * 0.03 / (l0 - linf)) + linf
    np.testing.assert_allclose(vs3d.law(t, t + p, adaptive_gain=(l0, linf, s0)), lam * np.r_[p, 0, 0, 0], atol=1e-12)


@pytest.mark.parametrize("call, exc, words", [
    (lambda: vs3d.simulate(geometry=True, lam=-1), ValueError, "invalid gain λ = -1"),
    (lambda: vs3d.simulate(geometry=True, no_such_flag=3), ValueError, "unexpected argument '--no-such-flag'"),
    (lambda: vs3d.simulate(geometry=True, dt=0), ValueError, "dt"),
    (lambda: vs3d.simulate(geometry=True, target="/nonexistent/target.json"), FileNotFoundError,
     "cannot read points file /nonexistent/target.json"),
    (lambda: vs3d.replay("/nonexistent/sequence"), FileNotFoundError, "/nonexistent/sequence"),
    (lambda: vs3d.basin(trials=0), ValueError, "trials"),
    (lambda: vs3d.law(np.zeros((4, 2)), np.zeros((4, 2))), ValueError, "(n, 3)"),
    (lambda: vs3d.law(np.ones((2, 3)), np.ones((2, 3))), ValueError, "invalid feature pair"),
    (lambda: vs3d.law([[0, 0, 1], [1, 0, 1], [0, 1, 1]], [[0, 0, 1], [1, 0, 1], [0, 1, float("nan")]]),
     ValueError, "invalid feature pair"),
    (lambda: vs3d.law(np.eye(3) + 1, np.eye(3) + 1, adaptive_gain=(0.1, 1, 3)), ValueError, "adaptive"),
    (lambda: vs3d.diagnose(np.eye(3) + 1, np.eye(4, 3) + 1), ValueError, "invalid feature pair"),
])
def test_bad_input_raises_with_the_cli_message(call, exc, words):
    with pytest.raises(exc) as e:
        call()
    assert words in str(e.value), str(e.value)


def test_a_slow_start_warns():
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        vs3d.simulate(geometry=True, duration=1)  # the paper's 178° start
    assert any(issubclass(x.category, vs3d.Vs3dWarning) and "slow" in str(x.message) for x in w), [str(x.message) for x in w]


def test_help_shows_the_cli_flags():
    doc = vs3d.simulate.__doc__
    for flag in ("--max-linear", "--interaction", "--adaptive-gain", "--geometry", "--lambda"):
        assert flag in doc, flag
    assert "--target-frame" in vs3d.replay.__doc__
    assert "--trials" in vs3d.basin.__doc__


def test_long_calls_release_the_gil():
    """While one thread is inside a long call, another runs Python code. With the GIL held
    for the call, the counter thread could not run until the call returned (count ≈ 0)."""
    started, done = threading.Event(), threading.Event()
    count = [0]

    def counter():
        started.wait()
        while not done.is_set():
            count[0] += 1

    th = threading.Thread(target=counter)
    th.start()
    started.set()
    vs3d.basin(trials=400, seed=1, duration=30)
    done.set()
    th.join()
    assert count[0] > 10000, count[0]


def test_two_threads_run_in_parallel():
    """Two runs in two threads, against the same two in series (printed, not asserted: timing
    depends on the machine; see README, "Python")."""
    kw = dict(geometry=True, angle=170, duration=60, dt=0.005)
    t0 = time.perf_counter()
    vs3d.simulate(**kw)
    vs3d.simulate(**kw)
    serial = time.perf_counter() - t0
    res = []
    ths = [threading.Thread(target=lambda: res.append(vs3d.simulate(**kw))) for _ in range(2)]
    t0 = time.perf_counter()
    for t in ths:
        t.start()
    for t in ths:
        t.join()
    parallel = time.perf_counter() - t0
    assert len(res) == 2 and res[0].summary == res[1].summary
    print(f"two simulate runs: serial {serial:.2f} s, two threads {parallel:.2f} s ({serial / parallel:.2f}x)")
