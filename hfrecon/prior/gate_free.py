"""Free space against the prior's completion (issue 17, "freegate"): what the prior ADDS.

The gate (`hfrecon.prior.gate`) scores the measured points' likelihood under the prior's own
completion of them; an aircraft prior explains a hull's seen flank as a fuselage, so the seen
points cannot tell it what the prior adds. What the prior adds is surface where the sonar
measured none (wings, a fin, a fuselage's other half); where that surface lies in cells the
sonar's rays crossed without a return, the data contradicts the prior.

`FreeSpace` is a world-axis lattice around the target box with, per cell, the rays that crossed
it without a return (`counts.trace_passes`, as the pass tally traces them: up to `stop` m short
of each hit) and the hits in it. `free_share(points)` is the share of (world) points in cells
that at least `min_passes` rays crossed and that lie more than `margin` cells from any hit
cell (a completion a cell or two off the measured surface is not contradicted). Points outside
the lattice count as not free (no evidence). The statistic the screen reports is
`free_share` of the prior's calibration samples (its completion: `prior.calibration(z)[1]`,
drawn from the shape at T = 1, so P_g's mass), encoded as the gate encodes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hfrecon.counts import trace_passes


@dataclass
class FreeSpace:
    """Passes and hits on a world-axis lattice (`lower`, `resolution`, `passes.shape`)."""

    lower: np.ndarray
    resolution: float
    stop: float
    passes: np.ndarray  # float32 (nx, ny, nz): rays through the cell without a return there
    hits: np.ndarray  # float32 (nx, ny, nz): hits in the cell

    @classmethod
    def around(cls, target, *, pad: float, resolution: float, stop: float) -> FreeSpace:
        """An empty lattice over the target box's world bounds plus `pad` m on each side."""
        corners = np.array(
            [[sx, sy, sz] for sx in (-0.5, 0.5) for sy in (-0.5, 0.5) for sz in (-0.5, 0.5)]
        ) * np.asarray(target.size, np.float64)
        world = target.to_world(corners)
        lo, hi = world.min(0) - pad, world.max(0) + pad
        shape = tuple(int(n) for n in np.ceil((hi - lo) / resolution))
        z = np.zeros(shape, np.float32)
        return cls(lo, float(resolution), float(stop), z, z.copy())

    def add(self, origin_world: np.ndarray, points_world: np.ndarray) -> None:
        """One frame: its rays from `origin_world` (3,) to the (N, 3) world hits."""
        pts = np.asarray(points_world, np.float64).reshape(-1, 3)
        if len(pts) == 0:
            return
        trace_passes(origin_world, pts, self.lower, self.resolution, self.stop, self.passes)
        idx, ok = self.cells(pts)
        np.add.at(self.hits, tuple(idx[ok].T), np.float32(1.0))

    def cells(self, points_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, 3) cell indices of world points and whether each lies in the lattice."""
        idx = np.floor((np.asarray(points_world, np.float64) - self.lower) / self.resolution)
        idx = idx.astype(np.int64)
        ok = np.all((idx >= 0) & (idx < np.asarray(self.passes.shape)), axis=1)
        return idx, ok

    def near_mask(self, margin: int) -> np.ndarray:
        """Cells within `margin` cells (chessboard) of a cell with a hit."""
        from scipy.ndimage import distance_transform_cdt

        near = self.hits > 0
        if margin <= 0 or not near.any():
            return near
        d = np.asarray(distance_transform_cdt(~near, metric="chessboard"))
        return d <= int(margin)

    def free_mask(self, *, min_passes: float, margin: int) -> np.ndarray:
        """Cells crossed by >= `min_passes` rays and more than `margin` cells from a hit."""
        return (self.passes >= min_passes) & ~self.near_mask(margin)

    def free_share(
        self, points_world: np.ndarray, *, min_passes: float = 2.0, margin: int = 1, mask=None
    ) -> float:
        """Share of the points in free cells (`free_mask`; points off the lattice: not free)."""
        p = np.asarray(points_world, np.float64).reshape(-1, 3)
        if len(p) == 0:
            return 0.0
        m = self.free_mask(min_passes=min_passes, margin=margin) if mask is None else mask
        idx, ok = self.cells(p)
        hit = np.zeros(len(p), bool)
        hit[ok] = m[tuple(idx[ok].T)]
        return float(hit.mean())


def completion_world(prior, latent, target) -> np.ndarray:
    """The prior's completion of a latent as world points: its calibration samples."""
    return prior.to_world(prior.calibration(latent)[1], target)
