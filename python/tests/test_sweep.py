"""vs3d.sweep on Dask, on 127.0.0.1 only: the local cluster, resume, failed runs, and a real
scheduler with two workers, one killed mid-sweep."""

import csv
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from vs3d import sweep

PY = sys.executable


def rows(path: Path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def write_spec(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


SPEC = """
command = "simulate"
[base]
geometry = true
duration = 8
pivot = "centroid"
ignore_fov = true
[grid]
lam = [0.2, 0.5]
dt = [0.05, -1.0]
[random]
n = 3
seed = 7
angle = [20, 120]
axis = "sphere"
"""


def run_sweep(*args, timeout=600):
    return subprocess.run([PY, "-m", "vs3d.sweep", *map(str, args)], capture_output=True, text=True, timeout=timeout)


def test_local_cluster_sweep_resumes_and_records_failures(tmp_path):
    spec = write_spec(tmp_path / "spec.toml", SPEC)
    out = tmp_path / "out"
    r = run_sweep(spec, "--out", out, "--workers", "2", "--json")
    # 2 × 2 grid points × 3 starts; dt = −1 fails (its error in the row), so exit 1.
    assert r.returncode == 1, r.stderr
    res = rows(out / "results.csv")
    assert len(res) == 12 and len({x["run"] for x in res}) == 12
    failed = [x for x in res if x["status"] == "failed"]
    assert len(failed) == 6 and all(x["dt"] == "-1.0" for x in failed)
    assert all("dt" in x["error"] and x["error"].startswith("ValueError") for x in failed), failed[0]["error"]
    ok = [x for x in res if x["status"] == "ok"]
    assert all(x["converged"] in ("true", "false") and x["final_error_norm"] for x in ok)
    # The varied flags first, then the summary's scalars.
    assert list(res[0])[:6] == ["run", "status", "lam", "dt", "axis", "angle"]
    # Each run's own outputs, under its id.
    for x in ok:
        assert (out / "runs" / x["run"] / "summary.json").exists()
        assert (out / "runs" / x["run"] / "trajectory.csv").exists()
    assert (out / "summary.png").stat().st_size > 1000
    # Again: nothing to run.
    r2 = run_sweep(spec, "--out", out, "--json")
    assert '"ran": 0' in r2.stdout and '"skipped": 12' in r2.stdout, r2.stdout + r2.stderr
    assert rows(out / "results.csv") == res
    # Rows lost (as if the sweep had been killed before writing them): only those run again.
    keep = [x for x in res if x["run"] not in {res[0]["run"], res[5]["run"]}]
    with open(out / "results.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(res[0]))
        w.writeheader()
        w.writerows(keep)
    r3 = run_sweep(spec, "--out", out, "--workers", "1", "--json")
    assert '"ran": 2' in r3.stdout, r3.stdout + r3.stderr
    again = rows(out / "results.csv")
    assert len(again) == 12
    strip = lambda x: {k: v for k, v in x.items() if k != "run_wall_s"}
    assert [strip(x) for x in again] == [strip(x) for x in res]


def test_run_ids_are_stable_and_order_free():
    a = sweep.run_id("simulate", {"lam": 0.2, "angle": 30.0})
    assert a == sweep.run_id("simulate", {"angle": 30.0, "lam": 0.2})
    assert a != sweep.run_id("simulate", {"angle": 30.0, "lam": 0.3})
    assert a != sweep.run_id("basin", {"angle": 30.0, "lam": 0.2})


@pytest.mark.parametrize("text, words", [
    ('command = "walk"', "command must be one of"),
    ('command = "simulate"\n[grid]\nlam = 0.2', "grid.lam must be a non-empty list"),
    ('command = "simulate"\n[base]\nout = "x"', "set by the sweep"),
    ('command = "simulate"\n[random]\nn = 0', "random.n must be an integer ≥ 1"),
    ('command = "replay"', "needs `path`"),
    ('command = "simulate"\ngird = 1', "unknown key"),
    ('command = "simulate"\n[grid', "not valid TOML"),
])
def test_bad_specs_are_refused(tmp_path, text, words):
    spec = write_spec(tmp_path / "spec.toml", text)
    r = run_sweep(spec, "--out", tmp_path / "out")
    assert r.returncode == 2 and words in r.stderr, r.stderr
    assert not (tmp_path / "out").exists()


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def dask_cli(*args):
    return [str(Path(PY).parent / "dask"), *args]


def test_a_worker_killed_mid_sweep_loses_and_duplicates_no_run(tmp_path):
    port = free_port()
    addr = f"tcp://127.0.0.1:{port}"
    env = {**os.environ, "DASK_DISTRIBUTED__WORKER__DAEMON": "False"}
    procs = []
    try:
        sched = subprocess.Popen(dask_cli("scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"),
                                 stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
        procs.append(sched)
        workers = [subprocess.Popen(dask_cli("worker", addr, "--nthreads", "1", "--no-nanny", "--no-dashboard",
                                             "--host", "127.0.0.1", "--name", f"w{i}"),
                                    stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
                   for i in range(2)]
        procs += workers
        spec = write_spec(tmp_path / "spec.toml", """
command = "simulate"
[base]
geometry = true
duration = 40
dt = 0.01
pivot = "centroid"
ignore_fov = true
[random]
n = 60
seed = 3
angle = [20, 120]
axis = "sphere"
""")
        out = tmp_path / "out"
        sw = subprocess.Popen([PY, "-m", "vs3d.sweep", str(spec), "--out", str(out), "--scheduler", addr, "--json"],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        procs.append(sw)
        # Kill one worker once some runs are done, while the sweep goes on.
        t0 = time.monotonic()
        while time.monotonic() - t0 < 240:
            if (out / "results.csv").exists() and len(rows(out / "results.csv")) >= 5:
                break
            assert sw.poll() is None, sw.communicate()
            time.sleep(0.1)
        done_at_kill = len(rows(out / "results.csv"))
        assert done_at_kill < 60, "the sweep finished before the worker could be killed"
        workers[0].send_signal(signal.SIGKILL)
        workers[0].wait(timeout=10)
        stdout, stderr = sw.communicate(timeout=300)
        assert sw.returncode == 0, stderr
        res = rows(out / "results.csv")
        assert len(res) == 60 and len({x["run"] for x in res}) == 60
        assert all(x["status"] == "ok" for x in res), [x["error"] for x in res if x["status"] != "ok"]
        assert '"ran": 60' in stdout
        print(f"worker killed after {done_at_kill} of 60 rows; all 60 rows present once")
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait(timeout=10)
