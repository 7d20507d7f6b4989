"""Occupancy from density: P_g(x) in [0, 1] from the prior's log-density, calibrated per shape.

Reasoning. A log-density value by itself is not an occupancy: its scale depends on the units,
on how spread out the predicted shape is and on the latent, so a fixed threshold would mean
something different for every shape. What IS comparable between shapes is probability mass: the
superlevel set {x : log p(x|z) >= l} is the smallest region that holds its share of the shape's
mass (a highest-density region). So the level is calibrated from the model's own samples
x_i ~ p(x|z), whose exact log-densities l_i come with decoding:

- ``level`` l_a = the (1 - a) quantile of the l_i, a = ``prior.mass``: the superlevel set at
  l_a holds the share a of the predicted shape's mass. That level maps to P_g = 0.5.
- ``width`` b = (l_{a/2} - l_a) / logit(0.9): the denser level that holds only half that mass
  maps to P_g = 0.9. Both levels come from the same samples, so b is in the shape's own units of
  log-density spread (nats; differences of log-densities do not depend on the metric scale).
- P_g(x) = sigmoid((log p(x|z) - l_a) / b): smooth, strictly increasing in the density, in (0, 1).

The map depends only on the model, the latent and the calibration draw (fixed seed and count),
never on where or how many points are queried, so the same point gets the same P_g at every grid
resolution (tested). Calibration works in model log-density units; the metric change of variables
(-3 log s) shifts l and l_a alike and cancels.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from hfrecon.errors import CheckpointError, ConfigError

#: the denser level (holding mass a/2) maps to this occupancy; fixes the width of the transform
P_AT_HALF_MASS = 0.9
MIN_WIDTH = 1e-3  # nats; guards a degenerate draw whose log-densities are all equal


def logit(p: float) -> float:
    """log(p / (1 - p))."""
    return math.log(p / (1.0 - p))


@dataclass(frozen=True)
class OccupancyCalibration:
    """P_g = sigmoid((log p - level) / width), log p in model units."""

    level: float
    width: float
    mass: float

    def __call__(self, logp: np.ndarray) -> np.ndarray:
        """Occupancy in [0, 1] for model log-densities (M,)."""
        u = (np.asarray(logp, np.float64) - self.level) / self.width
        return 0.5 * (1.0 + np.tanh(0.5 * u))  # = sigmoid(u), without overflow

    def logp_at(self, p: float) -> float:
        """The model log-density at which P_g equals p (the inverse map)."""
        return self.level + self.width * logit(p)

    def as_dict(self) -> dict:
        """Plain floats (for summaries)."""
        return asdict(self)


def calibrate(sample_logp: np.ndarray, mass: float) -> OccupancyCalibration:
    """Calibration from the exact log-densities (n,) of samples drawn from the shape (T = 1)."""
    lp = np.asarray(sample_logp, np.float64)
    if lp.ndim != 1 or lp.size < 16 or not np.all(np.isfinite(lp)):
        raise CheckpointError(
            f"calibration needs >= 16 finite sample log-densities, got {lp.size}; "
            "the prior's weights may be broken (NaN densities)"
        )
    if not 0.0 < mass < 1.0:
        raise ConfigError(f"prior.mass must lie in (0, 1), got {mass}")
    level = float(np.quantile(lp, 1.0 - mass))
    dense = float(np.quantile(lp, 1.0 - 0.5 * mass))
    width = max((dense - level) / logit(P_AT_HALF_MASS), MIN_WIDTH)
    return OccupancyCalibration(level=level, width=width, mass=float(mass))
