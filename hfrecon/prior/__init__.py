"""PointFlow-compatible shape prior: `ShapePrior` (world-frame API), model, loader, density."""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:  # the type checker sees the name that __getattr__ hands out
    from hfrecon.prior.shape_prior import ShapePrior

__all__ = ["ShapePrior"]


def __getattr__(name: str):
    # lazy, so `import hfrecon.prior.pointflow` (training code) does not pull in the whole prior
    if name == "ShapePrior":
        from hfrecon.prior.shape_prior import ShapePrior

        return ShapePrior
    raise AttributeError(f"module 'hfrecon.prior' has no attribute {name!r}")
