"""One-sided views: where is the plane of symmetry, and so the unseen half?

A side pass sees one side of the target. The plane of symmetry is parallel to the heading (the
footprint's long axis) but its offset is not observable from mirror consistency: the seen half
mirrored across ANY plane lands in space with no measurements. It is observable from FREE
space: the seen half mirrored across the right plane lands on the unseen half, where the rays
stopped (hits) or never went (shadow); mirrored across a wrong plane it lands, in part, where
the rays went through and found nothing. A box or a hull whose top was seen from above has its
plane in the middle of the seen part (its mirror image beyond the far edge would lie in the
free water the rays crossed over the seabed); an aircraft seen from the side has it at the
fuselage, the far edge of what was seen (the near wing's image is the far wing, in the
fuselage's shadow).

Method: the rays from each sensor origin to its hit, up to `FREE_GAP` before the hit, mark the
cells of a `voxel` grid (in the target's local frame) they cross as free; cells holding a hit
are not free. For candidate offsets from the middle of the seen extent across the heading to
its far edge (away from the sensor), the cost is the share of the mirrored cluster points that
land in free cells. The offset with the lowest cost wins (the one nearest the middle on ties,
within `TIE` of the lowest).
"""

from __future__ import annotations

import numpy as np

FREE_GAP = 0.3  # m before a hit that a ray is not counted as crossing (range noise)
STEP = 0.1  # m between samples along a ray
TIE = 0.01  # costs within this of the lowest are ties
MAX_RAYS = 60_000


def free_cells(points, origins, lo, hi, voxel: float) -> np.ndarray:
    """(nx, ny, nz) bool: cells of the box [lo, hi] (voxel cells) that a ray crossed, not
    holding a hit. `points`, `origins` (N, 3) in the same frame as lo, hi."""
    shape = np.maximum(np.ceil((hi - lo) / voxel).astype(int), 1)
    free = np.zeros(shape, bool)
    hit = np.zeros(shape, bool)
    idx = np.floor((points - lo) / voxel).astype(int)
    inside = np.all((idx >= 0) & (idx < shape), axis=1)
    hit[tuple(idx[inside].T)] = True
    d = points - origins
    length = np.linalg.norm(d, axis=1)
    u = d / np.maximum(length, 1e-9)[:, None]
    # where each ray is inside the box (slab method): only there is it marched
    with np.errstate(divide="ignore", invalid="ignore"):
        t_a, t_b = (lo - origins) / u, (hi - origins) / u
    t0 = np.nan_to_num(np.minimum(t_a, t_b), nan=-np.inf).max(axis=1)
    t1 = np.minimum(np.nan_to_num(np.maximum(t_a, t_b), nan=np.inf).min(axis=1), length - FREE_GAP)
    crosses = np.flatnonzero(t1 > np.maximum(t0, 0.0))
    crosses = crosses[:: max(1, len(crosses) // MAX_RAYS)]
    o, u, t0, t1 = origins[crosses], u[crosses], np.maximum(t0[crosses], 0.0), t1[crosses]
    if len(o) == 0:
        return free
    for s in np.arange(float(t0.min()), float(t1.max()), STEP):
        live = (t0 <= s) & (s <= t1)
        if not live.any():
            continue
        q = o[live] + s * u[live]
        k = np.floor((q - lo) / voxel).astype(int)
        ok = np.all((k >= 0) & (k < shape), axis=1)
        free[tuple(k[ok].T)] = True
    return free & ~hit


def plane_offset(local, scene_local, origins_local, *, voxel: float) -> float:
    """The local y of the plane of symmetry for a one-sided view. `local`: the cluster (M, 3)
    in the target's local frame (x along the heading); `scene_local`, `origins_local`: every
    measured point and its sensor origin in that frame."""
    y_lo, y_hi = np.percentile(local[:, 1], [0.5, 99.5])
    mid = 0.5 * (y_lo + y_hi)
    width = y_hi - y_lo
    # the sensor's side: the far edge is the other one
    far = y_lo if float(np.median(origins_local[:, 1])) > mid else y_hi
    pad = np.array([1.0, width + 1.0, 0.5])
    lo = local.min(axis=0) - pad
    hi = local.max(axis=0) + pad
    free = free_cells(scene_local, origins_local, lo, hi, voxel)
    shape = np.array(free.shape)
    candidates = mid + (far - mid) * np.linspace(0.0, 1.0, 11)
    costs = []
    for o in candidates:
        m = local.copy()
        m[:, 1] = 2.0 * o - m[:, 1]
        k = np.floor((m - lo) / voxel).astype(int)
        ok = np.all((k >= 0) & (k < shape), axis=1)
        costs.append(float(free[tuple(k[ok].T)].sum()) / max(len(m), 1))
    costs = np.asarray(costs)
    best = int(np.flatnonzero(costs <= costs.min() + TIE)[0])
    return float(candidates[best])
