"""The gate's own seabed plane (issue 17, seabed-17): which measured points the gate scores.

The detector's fit (`Detector.above_seabed`) takes any plane up to 30 degrees from level and
cuts at max(min_height, 3 sigma of the points under it). Inside a target box the seabed is a
minority of the points: a hull side (27 degrees on ship-stbd-far-noisy) or a slab of the
target can win the fit, and the 3-sigma cut of a noisy seabed swings with it, so the points
scored jump with box changes smaller than the detection's error (15,091 -> 35,476 points for
0.3 m). This fit takes planes up to `max_tilt` from level only and, with `cut`, scores the
points from a fixed height above the plane.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hfrecon.target_detect.detector import SEABED_FIT_POINTS
from hfrecon.target_detect.fit import above_plane
from hfrecon.target_detect.ransac import ransac_plane


def level_plane(points: np.ndarray, *, threshold: float, iterations: int, max_tilt: float, seed=0):
    """The detector's RANSAC plane (`fit.ransac_plane`: unit normal up, offset d) within
    `max_tilt` degrees of level, least-squares refitted on its inliers when the refit stays that
    level; None when no level plane is drawn."""
    p = np.asarray(points, np.float64)
    if len(p) < 3:
        return None
    found = ransac_plane(
        p, threshold=threshold, iterations=iterations, seed=seed, max_tilt=max_tilt
    )
    if found is None:
        return None
    n, d, _ = found
    cos = math.cos(math.radians(max_tilt))
    q = p[np.abs(p @ n + d) < threshold]
    if len(q) >= 3:
        centroid = q.mean(axis=0)
        vt = np.linalg.svd(q - centroid, full_matrices=False)[2]
        refit = vt[2] if vt[2][2] > 0 else -vt[2]
        if refit[2] >= cos:
            n, d = refit, -float(refit @ centroid)
    return n, d


@dataclass(frozen=True)
class GateSeabed:
    """`above_seabed(points)` as the detector's, with the gate's tilt limit and cut."""

    threshold: float
    iterations: int
    max_tilt: float
    cut: float | None  # None: max(min_height, 3 sigma of the points below the plane)
    min_height: float

    def above_seabed(self, points: np.ndarray) -> np.ndarray:
        """(N,) bool: the points above the seabed plane (all of them when none is found)."""
        p = np.asarray(points, np.float64)
        fit = p[:: max(1, len(p) // SEABED_FIT_POINTS)]
        plane = level_plane(
            fit, threshold=self.threshold, iterations=self.iterations, max_tilt=self.max_tilt
        )
        if len(p) < 10 or plane is None:
            return np.ones(len(p), bool)
        n, d = plane
        if self.cut is None:
            return above_plane(p, n, d, min_height=self.min_height, fallback=self.threshold)[0]
        return p @ n + d > self.cut


@dataclass(frozen=True)
class BandSeabed:
    """The seabed fitted on the points near the box's bottom only (prior.gate_seabed_band,
    issue-17-shiftcap-20.md). The box says where the target starts (a detected box's bottom is
    the survey's seabed plane, `target_detect/frame.py`; a hand-written one the target's
    underside), so the seabed lies within `band` m of that face. In the whole crop a one-sided
    view shows only a strip of seabed, and a hull's flank (27 deg on ship-stbd-far-noisy) or a
    barge's deck outnumbers it; below the band's top only the flank's lowest `band` m is left
    and no deck. A strip does not fix its own roll (any plane within ~30 deg through its middle
    holds its inliers), so the plane is `level_plane`'s, within `max_tilt` (prior.
    gate_seabed_tilt) of level, and the cut `GateSeabed`'s (the detector's without `cut`)."""

    threshold: float
    iterations: int
    max_tilt: float
    cut: float | None
    min_height: float
    band: float

    def above_seabed_in(self, points: np.ndarray, target) -> np.ndarray | None:
        """(N,) bool: the points above the band's seabed plane; None when no plane is found
        among the band's points (fewer than 10 of them, or none within `max_tilt`)."""
        p = np.asarray(points, np.float64)
        T = np.asarray(target.T_world_target, np.float64)
        z = (p - T[:3, 3]) @ T[:3, 2]  # height along the box's own z, from its centre
        low = p[z < self.band - 0.5 * float(np.asarray(target.size)[2])]
        if len(low) < 10:
            return None
        fit = low[:: max(1, len(low) // SEABED_FIT_POINTS)]
        plane = level_plane(
            fit, threshold=self.threshold, iterations=self.iterations, max_tilt=self.max_tilt
        )
        if plane is None:
            return None
        n, d = plane
        if self.cut is None:
            return above_plane(p, n, d, min_height=self.min_height, fallback=self.threshold)[0]
        return p @ n + d > self.cut
