"""Type stubs of the compiled module vs3d._vs3d (python/src/lib.rs)."""

from typing import List, Tuple

import numpy as np
import numpy.typing as npt

__version__: str

def run(argv: List[str]) -> Tuple[int, str, str]:
    """Run ``vs3d ARGV…`` in-process (GIL released); (exit code, stdout, stderr)."""

def help(command: List[str]) -> str:
    """The CLI's ``--help`` text of a command."""

def law(
    target: npt.NDArray[np.float64], current: npt.NDArray[np.float64], flags: List[str]
) -> npt.NDArray[np.float64]:
    """The twist [vx, vy, vz, wx, wy, wz] of the law for (n, 3) arrays; flags as on the CLI."""
