"""hfrecon: underwater target reconstruction from sonar logs.

An online Hilbert occupancy map fused with a PointFlow-compatible normalizing-flow shape prior
(Surve et al., "Normalizing flow-based Hilbert mapping for 3D reconstruction using imaging sonar").
"""

from typing import TYPE_CHECKING

if TYPE_CHECKING:  # the type checker sees the names that __getattr__ hands out
    from hfrecon.run import RunSummary, reconstruct

__version__ = "0.1.0"

__all__ = ["__version__", "reconstruct", "RunSummary"]


def __getattr__(name: str):
    # lazy: `import hfrecon` (and `hfrecon --help`) must not pay for numpy, torch or the readers
    if name in ("reconstruct", "RunSummary"):
        from hfrecon import run

        return getattr(run, name)
    raise AttributeError(f"module 'hfrecon' has no attribute {name!r}")
