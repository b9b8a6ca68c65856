"""Studies of many vs3d runs on Dask: ``python -m vs3d.sweep SPEC.toml --out DIR``.

SPEC (TOML)::

    command = "simulate"            # or "replay", "basin"
    [base]                          # flags of every run (Python keyword names, see vs3d)
    geometry = true
    duration = 30
    [grid]                          # flag -> list of values; the runs are the cartesian product
    lam = [0.1, 0.2, 0.4]
    interaction = ["current", "mean"]
    [random]                        # optional: n random starts per grid point
    n = 100
    seed = 1
    angle = [90, 180]               # uniform, degrees (flag --angle)
    axis = "sphere"                 # uniform on the unit sphere (flag --axis)
    # translation = 0.05            # uniform in [-0.05, 0.05] m per axis (flag --translation)

Each run is one Dask task that calls the package in-process; its outputs go to
``DIR/runs/<run-id>/`` (the run id is a stable hash of the command and its flags) and
``DIR/results.csv`` gets one row per run (``run``, ``status``, each varied flag, the summary's
scalars, ``error``), rewritten atomically as runs finish. Running the same command again runs
only the runs that have no row yet (``--retry-failed`` also those whose row is a failure). A run
that fails records its error in its row and the sweep goes on; a worker that dies loses no run
(Dask runs its tasks again elsewhere, and rows are keyed by run id, so none is duplicated).

Default cluster: Dask's local cluster on 127.0.0.1, one single-threaded worker process per core
(``--workers N`` to choose). ``--scheduler tcp://HOST:PORT`` uses a running scheduler instead.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import itertools
import json
import logging
import math
import os
import random as _random
import sys
import time
from pathlib import Path
from typing import Any, Dict, List, Optional, Tuple

COMMANDS = ("simulate", "replay", "basin")
# The first columns of results.csv, before the varied flags and the summary's scalars.
FIRST = ["run", "status"]


class SpecError(ValueError):
    """A sweep specification that cannot run (its message says what to change)."""


def load_spec(path: Path) -> dict:
    try:
        import tomllib  # Python ≥ 3.11
    except ModuleNotFoundError:  # pragma: no cover
        import tomli as tomllib  # type: ignore
    try:
        with open(path, "rb") as f:
            spec = tomllib.load(f)
    except FileNotFoundError:
        raise FileNotFoundError(f"sweep spec {path} not found") from None
    except tomllib.TOMLDecodeError as e:
        raise SpecError(f"{path}: not valid TOML: {e}") from None
    return check_spec(spec, str(path))


def check_spec(spec: dict, where: str = "spec") -> dict:
    known = {"command", "base", "grid", "random"}
    extra = set(spec) - known
    if extra:
        raise SpecError(f"{where}: unknown key(s) {sorted(extra)}; known: {sorted(known)}")
    cmd = spec.get("command")
    if cmd not in COMMANDS:
        raise SpecError(f"{where}: command must be one of {list(COMMANDS)}, got {cmd!r}")
    base = spec.get("base", {})
    grid = spec.get("grid", {})
    if not isinstance(base, dict) or not isinstance(grid, dict):
        raise SpecError(f"{where}: [base] and [grid] must be tables")
    for k, v in grid.items():
        if not isinstance(v, list) or not v:
            raise SpecError(f"{where}: grid.{k} must be a non-empty list of values")
    for k in ("out", "json"):
        if k in base or k in grid:
            raise SpecError(f"{where}: {k!r} is set by the sweep (each run writes DIR/runs/<run-id>/)")
    if cmd == "replay" and "path" not in base and "path" not in grid:
        raise SpecError(f"{where}: a replay sweep needs `path` (the sequence) in [base] or [grid]")
    rnd = spec.get("random")
    if rnd is not None:
        if not isinstance(rnd, dict):
            raise SpecError(f"{where}: [random] must be a table")
        bad = set(rnd) - {"n", "seed", "angle", "axis", "translation"}
        if bad:
            raise SpecError(f"{where}: unknown [random] key(s) {sorted(bad)}; known: n, seed, angle, axis, translation")
        n = rnd.get("n")
        if not isinstance(n, int) or n < 1:
            raise SpecError(f"{where}: random.n must be an integer ≥ 1, got {n!r}")
        a = rnd.get("angle")
        if a is not None and not (isinstance(a, list) and len(a) == 2 and all(isinstance(x, (int, float)) for x in a) and a[0] <= a[1]):
            raise SpecError(f"{where}: random.angle must be [min, max] in degrees, got {a!r}")
        if rnd.get("axis") not in (None, "sphere"):
            raise SpecError(f"{where}: random.axis can only be \"sphere\" (uniform on the unit sphere)")
        t = rnd.get("translation")
        if t is not None and not (isinstance(t, (int, float)) and t >= 0):
            raise SpecError(f"{where}: random.translation must be a half-width ≥ 0 in metres, got {t!r}")
    return {"command": cmd, "base": base, "grid": grid, "random": rnd}


def _random_starts(rnd: dict) -> List[Dict[str, Any]]:
    """n starts from a generator seeded by `seed` (the same starts for every grid point, so that
    grid points are compared on the same starts)."""
    g = _random.Random(rnd.get("seed", 0))
    starts = []
    for _ in range(rnd["n"]):
        s: Dict[str, Any] = {}
        if rnd.get("axis") == "sphere":
            z = g.uniform(-1.0, 1.0)
            phi = g.uniform(0.0, 2.0 * math.pi)
            r = math.sqrt(max(0.0, 1.0 - z * z))
            s["axis"] = [round(r * math.cos(phi), 12), round(r * math.sin(phi), 12), round(z, 12)]
        if rnd.get("angle") is not None:
            lo, hi = rnd["angle"]
            s["angle"] = round(g.uniform(lo, hi), 9)
        if rnd.get("translation") is not None:
            h = float(rnd["translation"])
            s["translation"] = [round(g.uniform(-h, h), 12) for _ in range(3)]
        starts.append(s)
    return starts


def run_id(command: str, flags: Dict[str, Any]) -> str:
    """A stable id of a run: the hash of its command and flags (key order does not matter)."""
    text = json.dumps({"command": command, "flags": flags}, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def expand(spec: dict) -> Tuple[List[str], List[Tuple[str, Dict[str, Any], Dict[str, Any]]]]:
    """The runs of a spec: (varied flag names, [(run id, all flags, varied flags)])."""
    grid = spec["grid"]
    names = list(grid)
    points = [dict(zip(names, combo)) for combo in itertools.product(*(grid[k] for k in names))] or [{}]
    starts = _random_starts(spec["random"]) if spec["random"] else [{}]
    varied = names + [k for k in (starts[0] if starts else {}) if k not in names]
    if spec["random"]:
        varied.append("start")
    runs = []
    for p in points:
        for i, s in enumerate(starts):
            flags = {**spec["base"], **p, **s}
            v = {k: flags.get(k) for k in varied if k != "start"}
            if spec["random"]:
                v["start"] = i
            runs.append((run_id(spec["command"], flags), flags, v))
    ids = [r[0] for r in runs]
    if len(set(ids)) != len(ids):
        raise SpecError("two runs of the spec have the same flags (a grid list repeats a value?)")
    return varied, runs


def _scalars(summary: dict, prefix: str = "") -> Dict[str, Any]:
    """The scalar entries of a summary (bools, numbers, strings, null), nested tables flattened
    one level as `table.key`."""
    out: Dict[str, Any] = {}
    for k, v in summary.items():
        if isinstance(v, (bool, int, float, str)) or v is None:
            out[prefix + k] = v
        elif isinstance(v, dict) and not prefix:
            out.update(_scalars(v, k + "."))
    return out


def run_one(command: str, flags: Dict[str, Any], out_dir: str) -> Dict[str, Any]:
    """One run in this process (a Dask task): the row of results.csv it gives. A run that
    fails gives a row with status "failed" and its error; it never raises."""
    import vs3d

    # TOML has no null: "" leaves a flag out (e.g. a grid over `adaptive_gain = ["", "4,0.4,30"]`).
    flags = {k: v for k, v in flags.items() if v != ""}
    row: Dict[str, Any] = {}
    t0 = time.perf_counter()
    try:
        if command == "simulate":
            flags.setdefault("no_plots", True)
            r = vs3d.simulate(out=out_dir, **flags)
            row.update(_scalars(r.summary))
            row["exit_code"] = r.exit_code
        elif command == "replay":
            path = flags.pop("path")
            flags.setdefault("no_plots", True)
            r = vs3d.replay(path, out=out_dir, **flags)
            row.update(_scalars(r.summary))
            row["exit_code"] = r.exit_code
        else:
            d = vs3d.basin(out=out_dir, **flags)
            row.update(_scalars(d))
            row["exit_code"] = 0
        row["status"] = "ok"
        row["error"] = ""
    except Exception as e:  # recorded in the row; the sweep goes on
        row["status"] = "failed"
        row["error"] = f"{type(e).__name__}: {e}".strip()
    row["run_wall_s"] = round(time.perf_counter() - t0, 6)
    return row


def _cell(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, (list, tuple)):
        return ",".join(_cell(x) for x in v)
    return str(v).replace("\n", " ")


def read_results(path: Path) -> Dict[str, Dict[str, str]]:
    """results.csv as run id → row (empty when absent)."""
    if not path.exists():
        return {}
    with open(path, newline="") as f:
        return {r["run"]: r for r in csv.DictReader(f) if r.get("run")}


def write_results(path: Path, rows: Dict[str, Dict[str, Any]], varied: List[str]) -> None:
    """Write all rows atomically (a temporary file renamed over results.csv)."""
    keys: List[str] = []
    for r in rows.values():
        for k in r:
            if k not in keys:
                keys.append(k)
    tail = [k for k in keys if k not in FIRST and k not in varied and k != "error"]
    header = FIRST + varied + sorted(tail) + ["error"]
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        for rid in sorted(rows):
            r = rows[rid]
            w.writerow([_cell(r.get(k)) if not isinstance(r.get(k), str) else r.get(k) for k in header])
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


class _Progress:
    """A one-line progress bar on stderr (a plain line per 10 % when stderr is not a terminal)."""

    def __init__(self, total: int, quiet: bool):
        self.total, self.quiet, self.done, self.failed = total, quiet, 0, 0
        self.t0 = time.monotonic()
        self.tty = sys.stderr.isatty()
        self.last_decile = -1

    def step(self, failed: bool) -> None:
        self.done += 1
        self.failed += int(failed)
        if self.quiet or self.total == 0:
            return
        el = time.monotonic() - self.t0
        eta = el / self.done * (self.total - self.done)
        line = f"{self.done}/{self.total} runs, {self.failed} failed, {el:.0f} s (eta {eta:.0f} s)"
        if self.tty:
            n = int(30 * self.done / self.total)
            sys.stderr.write(f"\r[{'#' * n}{' ' * (30 - n)}] {line}")
            if self.done == self.total:
                sys.stderr.write("\n")
            sys.stderr.flush()
        else:
            d = 10 * self.done // self.total
            if d != self.last_decile:
                self.last_decile = d
                print(line, file=sys.stderr, flush=True)


def plot_summary(path: Path, rows: Dict[str, Dict[str, Any]], varied: List[str],
                 binned: Tuple[str, ...] = ()) -> bool:
    """DIR/summary.png: for each varied flag, the convergence rate and the median time to 1 %
    per value (the flags in `binned`, random starts' angles, in 8 equal bins). Random axes and
    translations are not plotted. False when matplotlib is missing."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return False
    flags = [k for k in varied if k not in ("start", "axis", "translation")] or ["run"]
    fig, axes = plt.subplots(2, len(flags), figsize=(4.2 * len(flags), 6.5), squeeze=False)
    for j, k in enumerate(flags):
        label = _binner([r.get(k) for r in rows.values()]) if k in binned else None
        groups: Dict[Any, List[Dict[str, Any]]] = {}
        for r in rows.values():
            key = "all" if k == "run" else (label(r.get(k)) if label else _cell(r.get(k)))
            groups.setdefault(key, []).append(r)
        keys = sorted(groups, key=_order)
        rate, t1 = [], []
        for v in keys:
            g = groups[v]
            conv = [str(r.get("converged")).lower() in ("true", "1") for r in g]
            rate.append(100.0 * sum(conv) / len(g))
            ts = sorted(float(r["time_to_1pct"]) for r in g if r.get("time_to_1pct") not in (None, ""))
            t1.append(ts[len(ts) // 2] if ts else float("nan"))
        x = list(range(len(keys)))
        names = [v[1] if isinstance(v, tuple) else v for v in keys]
        axes[0][j].bar(x, rate, color="tab:blue")
        axes[0][j].set_ylim(0, 100)
        axes[0][j].set_ylabel("converged (%)")
        axes[1][j].bar(x, t1, color="tab:orange")
        axes[1][j].set_ylabel("median time to 1 % (s)")
        for a in (axes[0][j], axes[1][j]):
            a.set_xticks(x)
            a.set_xticklabels(names, rotation=30, ha="right")
            a.set_xlabel(k + (" (bins)" if label else ""))
    fig.suptitle(f"vs3d sweep: {len(rows)} runs")
    fig.tight_layout()
    tmp = path.with_name(path.name + ".tmp.png")
    fig.savefig(tmp, dpi=100)
    plt.close(fig)
    os.replace(tmp, path)
    return True


def _order(v: Any):
    if isinstance(v, tuple):
        return (0, v[0])
    try:
        return (0, float(v))
    except ValueError:
        return (1, v)


def _binner(values: List[Any], bins: int = 8):
    """A function from a value to its bin, as (bin index, "lo–hi")."""
    xs = [float(v) for v in values if v not in (None, "")]
    lo, hi = (min(xs), max(xs)) if xs else (0.0, 1.0)
    w = (hi - lo) / bins or 1.0

    def label(v: Any):
        if v in (None, ""):
            return (bins, "none")
        i = min(int((float(v) - lo) / w), bins - 1)
        return (i, f"{lo + i * w:.0f}–{lo + (i + 1) * w:.0f}")

    return label


def _client(scheduler: Optional[str], workers: Optional[int]):
    from dask.distributed import Client, LocalCluster

    if scheduler:
        return Client(scheduler), None
    n = workers or os.cpu_count() or 1
    cluster = LocalCluster(
        n_workers=n,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address=None,
        silence_logs=logging.ERROR,
    )
    return Client(cluster), cluster


def sweep(spec: dict, out: Path, scheduler: Optional[str] = None, workers: Optional[int] = None,
          retry_failed: bool = False, quiet: bool = False, client=None) -> Dict[str, Any]:
    """Run a (checked) spec into `out`; returns counts and the wall time. `client`: an existing
    dask.distributed Client (else one is made from `scheduler`/`workers`)."""
    from dask.distributed import as_completed

    out.mkdir(parents=True, exist_ok=True)
    (out / "runs").mkdir(exist_ok=True)
    varied, runs = expand(spec)
    results_path = out / "results.csv"
    rows: Dict[str, Dict[str, Any]] = dict(read_results(results_path))
    wanted = {rid for rid, _, _ in runs}
    todo = [(rid, f, v) for rid, f, v in runs
            if rid not in rows or (retry_failed and rows[rid].get("status") != "ok")]
    with open(out / "spec.json", "w") as f:
        json.dump(spec, f, indent=2, sort_keys=True)
    t0 = time.monotonic()
    own = client is None
    cluster = None
    if own and todo:
        client, cluster = _client(scheduler, workers)
    prog = _Progress(len(todo), quiet)
    try:
        futures = {}
        for rid, flags, v in todo:
            fut = client.submit(run_one, spec["command"], flags, str(out / "runs" / rid),
                                key=f"vs3d-run-{rid}", pure=False, retries=2)
            futures[fut] = (rid, v)
        last_write = 0.0
        for fut in (as_completed(futures) if futures else []):
            rid, v = futures[fut]
            try:
                row = fut.result()
            except Exception as e:  # the task itself was lost (workers died more than allowed)
                row = {"status": "failed", "error": f"{type(e).__name__}: {e}"}
            rows[rid] = {"run": rid, **v, **row}
            prog.step(row.get("status") != "ok")
            now = time.monotonic()
            if now - last_write > 1.0:
                write_results(results_path, rows, varied)
                last_write = now
        write_results(results_path, rows, varied)
    finally:
        if own and client is not None:
            client.close()
            if cluster is not None:
                cluster.close()
    mine = {k: r for k, r in rows.items() if k in wanted}
    binned = tuple(k for k in ("angle",) if spec["random"] and spec["random"].get(k) is not None)
    plotted = plot_summary(out / "summary.png", mine, varied, binned) if mine else False
    failed = sum(1 for r in mine.values() if r.get("status") != "ok")
    return {
        "runs": len(runs),
        "ran": len(todo),
        "skipped": len(runs) - len(todo),
        "failed": failed,
        "wall_time_s": round(time.monotonic() - t0, 3),
        "results": str(results_path),
        "summary_png": str(out / "summary.png") if plotted else None,
    }


def main(argv: Optional[List[str]] = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m vs3d.sweep",
        description="Run a grid (and random starts) of vs3d runs on Dask; one row per run in DIR/results.csv.",
        epilog="SPEC format: see the module doc (python -c 'import vs3d.sweep; help(vs3d.sweep)') or README, 'Python'.",
    )
    p.add_argument("spec", type=Path, help="sweep specification (TOML)")
    p.add_argument("--out", type=Path, required=True, help="output directory (results.csv, runs/, summary.png)")
    p.add_argument("--scheduler", help="address of a running Dask scheduler, tcp://HOST:PORT (default: a local cluster on 127.0.0.1)")
    p.add_argument("--workers", type=int, help="worker processes of the local cluster (default: one per core)")
    p.add_argument("--retry-failed", action="store_true", help="run again the runs whose row is a failure")
    p.add_argument("--dry-run", action="store_true", help="print the number of runs and the first run's flags, run nothing")
    p.add_argument("--json", action="store_true", help="print the outcome as JSON")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    a = p.parse_args(argv)
    if a.workers is not None and a.workers < 1:
        p.error(f"--workers must be ≥ 1, got {a.workers}")
    if a.scheduler and a.workers is not None:
        p.error("--workers is for the local cluster; a --scheduler has its own workers")
    try:
        spec = load_spec(a.spec)
        if a.dry_run:
            varied, runs = expand(spec)
            print(json.dumps({"runs": len(runs), "varied": varied, "first": runs[0][1] if runs else None}, indent=2))
            return 0
        res = sweep(spec, a.out, a.scheduler, a.workers, a.retry_failed, a.quiet)
    except (SpecError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if a.json:
        print(json.dumps(res, indent=2))
    else:
        print(f"{res['runs']} runs: {res['ran']} run now, {res['skipped']} already in {res['results']}, "
              f"{res['failed']} failed; {res['wall_time_s']:.1f} s")
        if res["summary_png"]:
            print(f"plot: {res['summary_png']}")
    return 1 if res["failed"] else 0


if __name__ == "__main__":
    sys.exit(main())
