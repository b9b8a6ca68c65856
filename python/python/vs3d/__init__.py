"""vs3d from Python: 3D feature-based visual servoing after Costanzo, De Maria, Natale, Russo,
"Stability and Convergence Analysis of 3D Feature-Based Visual Servoing", IEEE RA-L 2022.

The functions mirror the ``vs3d`` command line and run the same code in this process (the
GIL is released while they run, so threads run in parallel):

- keyword arguments are the long flags with ``-`` → ``_`` (``--max-linear`` → ``max_linear``),
  and ``--lambda`` → ``lam``; ``True`` gives a switch (``geometry=True`` → ``--geometry``),
  ``False``/``None`` leaves a flag out, a sequence gives ``a,b,c`` (``axis=(0, 0, 1)``);
- point sets are ``(n, 3)`` float64 arrays in metres in the camera frame, or a points file path;
- outputs (CSV, JSON, plots) are written only when ``out=`` is given;
- bad input raises ``ValueError`` (or ``FileNotFoundError``) with the CLI's message.

>>> import vs3d
>>> run = vs3d.simulate(geometry=True, angle=120, duration=20)
>>> run.summary["converged"], run.trajectory["error_norm"][-1]   # doctest: +SKIP
"""

from __future__ import annotations

import csv
import json
import os
import tempfile
import warnings
from pathlib import Path
from typing import Any, Dict, Mapping, Optional, Sequence, Union

import numpy as np

from . import _vs3d

__all__ = [
    "law",
    "diagnose",
    "simulate",
    "replay",
    "basin",
    "Run",
    "Replay",
    "Vs3dWarning",
    "cli",
]
__version__ = _vs3d.__version__

PathLike = Union[str, "os.PathLike[str]"]
Points = Union[np.ndarray, Sequence[Sequence[float]], PathLike]


class Vs3dWarning(UserWarning):
    """A warning the CLI prints on stderr (e.g. a slow start near an undesired equilibrium)."""


# Flags that take points files: an array given for them is written to a temporary file.
_POINT_FLAGS = ("target", "initial", "current")


def _flag(name: str) -> str:
    return "--lambda" if name == "lam" else "--" + name.replace("_", "-")


def _is_points(v: Any) -> bool:
    return isinstance(v, np.ndarray) or (
        isinstance(v, (list, tuple)) and len(v) > 0 and isinstance(v[0], (list, tuple, np.ndarray))
    )


def _points_file(name: str, v: Any, tmp: str) -> str:
    a = np.asarray(v, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"{name}: expected an (n, 3) array of points in metres, got shape {a.shape}")
    path = os.path.join(tmp, f"{name}.json")
    with open(path, "w") as f:
        # repr-exact floats: the file holds the array's values bit for bit.
        json.dump({"points": a.tolist()}, f)
    return path


def _value(name: str, v: Any) -> str:
    if isinstance(v, (os.PathLike, str)):
        return os.fspath(v)
    if isinstance(v, (list, tuple, np.ndarray)):
        return ",".join(_value(name, x) for x in np.asarray(v).ravel().tolist())
    if isinstance(v, float):
        return repr(v)
    return str(v)


def _argv(flags: Mapping[str, Any], tmp: str) -> list:
    """The command-line flags of keyword arguments (see the module doc)."""
    argv = []
    for k, v in flags.items():
        if v is None or v is False:
            continue
        if v is True:
            argv.append(_flag(k))
            continue
        if k in _POINT_FLAGS and _is_points(v):
            v = _points_file(k, v, tmp)
        argv += [_flag(k), _value(k, v)]
    return argv


def _run(argv: list) -> "tuple[int, str]":
    code, out, err = _vs3d.run(argv)
    for line in err.splitlines():
        if line.startswith("warning: "):
            warnings.warn(line[len("warning: "):], Vs3dWarning, stacklevel=3)
    return code, out


def cli(*argv: str) -> "tuple[int, str, str]":
    """Run ``vs3d ARGV…`` in this process as the binary would; returns (exit code, stdout,
    stderr) of what it printed. Errors raise as in the other functions."""
    return _vs3d.run([os.fspath(a) for a in argv])


def _read_csv(path: Path) -> Dict[str, np.ndarray]:
    """A CSV file as columns: numbers as float64 (an empty cell is NaN: e.g. no error while
    holding), other columns as str arrays."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    if not rows:
        raise ValueError(f"{path}: empty CSV file")
    header, body = rows[0], rows[1:]
    cols: Dict[str, np.ndarray] = {}
    for j, name in enumerate(header):
        cells = [r[j] if j < len(r) else "" for r in body]
        try:
            cols[name] = np.array([float(c) if c != "" else np.nan for c in cells], dtype=np.float64)
        except ValueError:
            cols[name] = np.array(cells, dtype=str)
    return cols


class _Table:
    """Columns of one CSV file, with ``to_pandas()``."""

    _table: Dict[str, np.ndarray]

    def to_pandas(self):
        """The columns as a ``pandas.DataFrame`` (needs pandas)."""
        import pandas as pd

        return pd.DataFrame(self._table)


class Run(_Table):
    """A finished ``simulate``: ``summary`` (summary.json as a dict), ``trajectory``
    (trajectory.csv, column → numpy array), ``exit_code`` (0, or 3 when the run stopped early:
    see ``summary["stop_reason"]``) and ``out`` (the output directory, or None)."""

    def __init__(self, summary: dict, trajectory: Dict[str, np.ndarray], exit_code: int, out: Optional[Path]):
        self.summary = summary
        self.trajectory = trajectory
        self._table = trajectory
        self.exit_code = exit_code
        self.out = out

    def __repr__(self) -> str:
        s = self.summary
        return (
            f"vs3d.Run(mode={s.get('mode')!r}, converged={s.get('converged')}, "
            f"time_to_1pct={s.get('time_to_1pct')}, steps={len(self.trajectory.get('t', []))})"
        )


class Replay(_Table):
    """A finished ``replay``: ``summary`` (replay.json as a dict), ``frames`` (replay.csv,
    column → numpy array), ``exit_code`` (0, or the CLI's non-zero code, e.g. 4 when no frame
    matched the target) and ``out``."""

    def __init__(self, summary: dict, frames: Dict[str, np.ndarray], exit_code: int, out: Optional[Path]):
        self.summary = summary
        self.frames = frames
        self._table = frames
        self.exit_code = exit_code
        self.out = out

    def __repr__(self) -> str:
        return f"vs3d.Replay(frames={len(next(iter(self.frames.values()), []))}, complete={self.summary.get('complete')})"


def law(target: Points, current: Points, lam: float = 0.2, interaction: str = "current",
        adaptive_gain: Optional[Union[str, Sequence[float]]] = None) -> np.ndarray:
    """The twist ``[vx, vy, vz, wx, wy, wz]`` (m/s, rad/s) of eq. (9), v = −λ L⁺ e, for the
    features ``current`` matched by order to ``target`` (``(n, 3)`` arrays, or points files).
    ``interaction``: "current" (the paper's L(s)), "desired" (L(s*)) or "mean";
    ``adaptive_gain=(l0, linf, slope0)`` uses ViSP's adaptive gain instead of ``lam``."""
    t = _load_points("target", target)
    c = _load_points("current", current)
    flags = ["--interaction", str(interaction)]
    if adaptive_gain is not None:
        flags += ["--adaptive-gain", _value("adaptive_gain", adaptive_gain)]
    else:
        flags += ["--lambda", _value("lam", lam)]
    return _vs3d.law(t, c, flags)


def _load_points(name: str, v: Points) -> np.ndarray:
    if isinstance(v, (str, os.PathLike)):
        with open(v) as f:
            try:
                d = json.load(f)
            except json.JSONDecodeError as e:
                raise ValueError(f"{name}: {os.fspath(v)} is not a JSON points file: {e}") from None
        v = d.get("points") if isinstance(d, dict) else None
        if v is None:
            raise ValueError(f"{name}: {os.fspath(v)} has no \"points\" list")
    a = np.ascontiguousarray(np.asarray(v, dtype=np.float64))
    if a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"{name}: expected an (n, 3) array of points in metres, got shape {a.shape}")
    return a


def diagnose(target: Points, current: Points, **flags: Any) -> dict:
    """``vs3d diagnose --json``: the law's twist, ‖e‖, ‖e_I‖, ‖e_N‖, the rigid fit, the three
    undesired equilibria, the slow-start check and the FoV condition, as a dict."""
    with tempfile.TemporaryDirectory(prefix="vs3d-") as tmp:
        argv = ["diagnose"] + _argv({"target": target, "current": current, **flags, "json": True}, tmp)
        _, out = _run(argv)
    return json.loads(out)


def _out_dir(out: Optional[PathLike], tmp: str) -> Path:
    return Path(out) if out is not None else Path(tmp) / "out"


def simulate(out: Optional[PathLike] = None, **flags: Any) -> Run:
    """``vs3d simulate``: the closed-loop simulation (``geometry=True`` for the geometric loop
    on 3D points, else the vision loop on rendered RGB-D images). Returns a :class:`Run`.
    Files (trajectory.csv, summary.json, plots) are written only when ``out`` is given."""
    with tempfile.TemporaryDirectory(prefix="vs3d-") as tmp:
        d = _out_dir(out, tmp)
        extra = {"out": d, "json": True}
        if out is None:
            extra["no_plots"] = True
        argv = ["simulate"] + _argv({**flags, **extra}, tmp)
        code, text = _run(argv)
        summary = json.loads(text)
        trajectory = _read_csv(d / "trajectory.csv")
    return Run(summary, trajectory, code, Path(out) if out is not None else None)


def replay(path: PathLike, out: Optional[PathLike] = None, **flags: Any) -> Replay:
    """``vs3d replay PATH``: a recorded sequence (vs3d, ViSP, TUM or a rosbag2 bag) through the
    front end and the law, open loop. Returns a :class:`Replay`; files only with ``out``."""
    with tempfile.TemporaryDirectory(prefix="vs3d-") as tmp:
        d = _out_dir(out, tmp)
        extra = {"out": d, "json": True}
        if out is None:
            extra["no_plots"] = True
        argv = ["replay", os.fspath(path)] + _argv({**flags, **extra}, tmp)
        code, text = _run(argv)
        summary = json.loads(text)
        csv_path = Path(summary.get("csv") or d / "replay.csv")
        if not csv_path.is_absolute() and not csv_path.exists():
            csv_path = d / csv_path.name
        frames = _read_csv(csv_path)
    return Replay(summary, frames, code, Path(out) if out is not None else None)


def basin(out: Optional[PathLike] = None, **flags: Any) -> dict:
    """``vs3d basin --json``: the Monte-Carlo basin of attraction (Proposition 3) as a dict;
    basin.json is written only when ``out`` is given."""
    with tempfile.TemporaryDirectory(prefix="vs3d-") as tmp:
        argv = ["basin"] + _argv({**flags, "out": out, "json": True}, tmp)
        _, text = _run(argv)
    return json.loads(text)


def _with_cli_help(fn, command, intro):
    try:
        text = _vs3d.help(command)
    except Exception:  # the docstring is a convenience; never fail the import for it
        return
    fn.__doc__ = (fn.__doc__ or "") + "\n\n" + intro + "\n\n" + text


_INTRO = "The keyword arguments are these flags of the CLI (``--flag-name`` → ``flag_name``, ``--lambda`` → ``lam``):"
for _fn, _cmd in ((diagnose, ["diagnose"]), (simulate, ["simulate"]), (replay, ["replay"]), (basin, ["basin"])):
    _with_cli_help(_fn, _cmd, _INTRO)
del _fn, _cmd
