"""Shared fixtures: the `vs3d` binary of the same checkout (for CLI equality) and its datasets."""

import os
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def vs3d_bin() -> Path:
    """The CLI built from this checkout (cargo build --release), or $VS3D_BIN."""
    p = Path(os.environ.get("VS3D_BIN", ROOT / "target" / "release" / "vs3d"))
    if not p.exists():
        pytest.fail(f"{p} not found: build the CLI first (cargo build --release) or set VS3D_BIN")
    return p


@pytest.fixture(scope="session")
def datasets() -> Path:
    return ROOT / "datasets"


def cli(binary: Path, *args: str, ok_codes=(0,)) -> subprocess.CompletedProcess:
    r = subprocess.run([str(binary), *map(str, args)], capture_output=True, text=True, timeout=600)
    assert r.returncode in ok_codes, f"vs3d {' '.join(map(str, args))}: exit {r.returncode}\n{r.stderr}"
    return r
