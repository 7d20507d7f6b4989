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

The free-space cost is flat where the seen half's image falls in the fuselage's shadow, and its
lowest point lies on the sensor's side of the true plane on most aircraft (f18-port-near,
f16-port-roll-buried, e90, t38-stbd: 0.3-0.8 m; the box then is too narrow too). The **ridge**
(`ridge_offset`, `detect.plane_ridge`) places the plane where the target stands highest
across the heading: in strips along the heading, the cross position of each strip's highest
points (the fuselage's top, the fin; their upper quartile toward the far edge), the median over
the strips. Held between the
middle of the seen extent and its far edge (the free-space test's range). A flat top (a box, a
hull's deck: the highest points spread across it) has no ridge: the free-space cost places it.

The ridge is also a line along the heading (`ridge_slope`, `along_ridge`, `detect.ridge_yaw`):
the footprint's arms of a side view come on a 1-degree grid, skewed by what the sensor saw
(f18-stbd-far-high 6 deg off, f18-port-near 4, f16-port-roll-buried 3); the heading is turned
onto the ridge's line (0.4-1.1 deg off on those three).
"""

from __future__ import annotations

import math

import numpy as np

FREE_GAP = 0.3  # m before a hit that a ray is not counted as crossing (range noise)
STEP = 0.1  # m between samples along a ray
TIE = 0.01  # costs within this of the lowest are ties
MAX_RAYS = 60_000
RIDGE_STRIPS = 24  # strips along the heading for the ridge
RIDGE_TOP = 95.0  # a strip's highest points: above this height percentile in the strip
RIDGE_MIN = 20  # points a strip needs
RIDGE_SPREAD = 0.12  # no ridge when the highest points spread wider (IQR) than this x the width
RIDGE_FAR = 75.0  # a strip's ridge: this percentile of its highest points' y toward the far edge
RIDGE_MIN_STRIPS = 8  # strips the ridge line's slope needs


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


def ridge_strips(
    local, toward: float = 1.0, body_only: bool = False
) -> tuple[np.ndarray, np.ndarray] | None:
    """(x, y) per strip along x of where the cluster (M, 3; x along the heading, z up) stands
    highest across the heading: each strip's highest points' y (their `RIDGE_FAR` percentile in
    the direction `toward` (+1: +y, -1: -y), the far side: the top of a wide fuselage is seen
    from its near flank), at the strip's middle x. None when no strip has `RIDGE_MIN` points,
    or when the highest points are spread across (a flat top: their interquartile range, median
    over the strips, > `RIDGE_SPREAD` x the seen width; on the suite: aircraft 0.017-0.066, the
    box 0.17, the hull 0.29). `body_only`: without the strips that overlap the fin
    (`fin.fin_points`' extent along x): where the view grazes the body's top, the fin stands at
    the plane and the seen top of the body beside it, so a line through both is skewed."""
    x, h = local[:, 0], local[:, 2]
    y_lo, y_hi = np.percentile(local[:, 1], [0.5, 99.5])
    edges = np.linspace(float(x.min()), float(x.max()), RIDGE_STRIPS + 1)
    strip = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, RIDGE_STRIPS - 1)
    xs, ys, spread = [], [], []
    for k in range(RIDGE_STRIPS):
        m = strip == k
        if m.sum() < RIDGE_MIN:
            continue
        y_top = local[m][h[m] >= np.percentile(h[m], RIDGE_TOP), 1]
        xs.append(0.5 * float(edges[k] + edges[k + 1]))
        ys.append(toward * float(np.percentile(toward * y_top, RIDGE_FAR)))
        spread.append(float(np.subtract(*np.percentile(y_top, [75, 25]))))
    if not ys or float(np.median(spread)) > RIDGE_SPREAD * max(float(y_hi - y_lo), 1e-9):
        return None
    xs_a, ys_a = np.asarray(xs), np.asarray(ys)
    if body_only:
        from hfrecon.target_detect.fin import fin_points

        m = fin_points(local)
        if m is not None:
            half = 0.5 * float(edges[1] - edges[0])
            keep = (xs_a < float(x[m].min()) - half) | (xs_a > float(x[m].max()) + half)
            xs_a, ys_a = xs_a[keep], ys_a[keep]
    return xs_a, ys_a


def ridge_y(local, toward: float = 1.0) -> float | None:
    """The local y where the cluster (M, 3; x along the heading, z up) stands highest across
    the heading: the median of `ridge_strips` (None where that is None)."""
    r = ridge_strips(local, toward)
    return None if r is None else float(np.median(r[1]))


def ridge_slope(local, toward: float = 1.0, body_only: bool = False) -> float | None:
    """dy/dx of the ridge line (`ridge_strips`; the fuselage's top runs along the heading): the
    Theil-Sen slope (median of the pairwise slopes) of the strips' ridge points. None without a
    ridge or with fewer than `RIDGE_MIN_STRIPS` strips. On the suite's one-sided dives its angle
    matched the true axis's in the detected frame within 0.5 deg on 10 of 13 (f18-stbd-far-high
    -5.5 vs -6.0 deg, f16-port-roll-buried +3.3 vs +3.0). `body_only`: as `ridge_strips`."""
    r = ridge_strips(local, toward, body_only)
    if r is None or len(r[0]) < RIDGE_MIN_STRIPS:
        return None
    from hfrecon.target_detect.theil_sen import theil_sen

    return theil_sen(*r)[0]


def far_side(local, origins_local) -> float:
    """+1 when the far edge (away from the sensors) is the cluster's +y side, else -1."""
    y_lo, y_hi = np.percentile(local[:, 1], [0.5, 99.5])
    return -1.0 if float(np.median(origins_local[:, 1])) > 0.5 * (y_lo + y_hi) else 1.0


RIDGE_YAW_MAX_DEG = 10.0  # the ridge's line turns the heading by at most this
RIDGE_YAW_ROUNDS = 2


def rot_yaw_roll(yaw: float, roll: float) -> np.ndarray:
    """Rz(yaw) @ Rx(roll): the target's local frame (x along the heading) in the world."""
    cy, sy, cr, sr = math.cos(yaw), math.sin(yaw), math.cos(roll), math.sin(roll)
    rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    return rz @ rx


def grazing(local, origins_local, toward: float, fin_elevation: float, up=None) -> bool:
    """Whether the sensor sees the body's top from under `fin_elevation` deg
    (`fin.view_elevation` from the ridge; False without a ridge or with 0)."""
    if fin_elevation <= 0:
        return False
    y = ridge_y(local, toward)
    if y is None:
        return False
    from hfrecon.target_detect.fin import view_elevation

    return view_elevation(local, origins_local, y, up) < fin_elevation


def along_ridge(
    cl,
    c0,
    yaw: float,
    roll: float,
    origins,
    fin_elevation: float = 0.0,
    flank: float = 0.0,
    outer: float = 0.0,
) -> float:
    """The one-sided view's heading `yaw` (rad) turned onto the line of the ridge (the
    fuselage's top, `ridge_slope`): the footprint's arms are found
    on a 1-degree grid and a side view's arms are skewed by what the sensor saw; the top of a
    fuselage runs along the heading. Kept where there is no ridge (a flat top). Where the view
    grazes the top (`grazing` under `fin_elevation` deg, 0: never; `detect.plane_fin_heading`
    passes `detect.plane_fin_elevation`), the line of the body's top
    without the fin's strips (`ridge_slope(body_only=True)`: b737-port-far-yaw's fin lies on
    the plane, its seen fuselage top 0.35 m toward the sensor, and the line through both
    turned the heading 1.1 deg off). `flank` > 0: a flat top's heading along its seen flank
    (`flank.flank_slope` over that middle share of the length; `detect.flank_yaw`); `outer`
    > 0: along the outermost straight run of the flank instead (`flank.outer_flank_slope`,
    that tolerance, m; `detect.flank_outer`)."""
    for _ in range(RIDGE_YAW_ROUNDS):
        R = rot_yaw_roll(yaw, roll)
        local = (cl - c0) @ R
        org = (origins - c0) @ R
        toward = far_side(local, org)
        body = grazing(local, org, toward, fin_elevation, R[2])
        slope = ridge_slope(local, toward, body_only=body)
        if slope is None and (flank > 0 or outer > 0) and ridge_strips(local, toward) is None:
            from hfrecon.target_detect.flank import flank_slope, outer_flank_slope

            # a flat top: the wall facing the sensor
            if outer > 0:
                slope = outer_flank_slope(local, -toward, outer)
            else:
                slope = flank_slope(local, -toward, flank)
        if slope is None:
            break
        turn = float(np.clip(math.atan(slope), *np.radians([-1, 1]) * RIDGE_YAW_MAX_DEG))
        yaw += turn
        if abs(turn) < math.radians(0.2):
            break
    return yaw


def plane_offset(
    local,
    scene_local,
    origins_local,
    *,
    voxel: float,
    ridge: bool = False,
    twin: bool = False,
    fin: bool = False,
    mirror: float = 0.0,
    fin_elevation: float = 0.0,
    up=None,
    body_line: bool = False,
) -> float:
    """The local y of the plane of symmetry for a one-sided view. `local`: the cluster (M, 3)
    in the target's local frame (x along the heading); `scene_local`, `origins_local`: every
    measured point and its sensor origin in that frame. `ridge`: at the ridge (held between the
    middle and the far edge), else by the free-space cost. `twin` (with `ridge`): between two
    parallel ridges when the highest points say so (`hfrecon.target_detect.twin`); `fin` (with
    `ridge`): at the fin when it stands near the ridge (`hfrecon.target_detect.fin`), or, with
    `fin_elevation` > 0, where the sensor looks at the body's top from under that many degrees
    (`fin.view_elevation`, heights along `up`, the world's up in this frame (None: z): the far
    half of the top unseen), carried along the body's line without the fin's strips with
    `body_line` (`ridge_slope(body_only=True)`, `detect.plane_fin_heading`); `mirror`
    (with `ridge`, > 0): at the mirror's best-supported plane when its support is at least this
    (a view that sees both sides, `hfrecon.target_detect.mirror_plane`)."""
    y_lo, y_hi = np.percentile(local[:, 1], [0.5, 99.5])
    mid = 0.5 * (y_lo + y_hi)
    width = y_hi - y_lo
    # the sensor's side: the far edge is the other one
    far = y_lo if float(np.median(origins_local[:, 1])) > mid else y_hi
    if ridge:
        y = ridge_y(local, 1.0 if far > mid else -1.0)
        if y is not None:
            y = float(np.clip(y, min(mid, far), max(mid, far)))
            if twin:
                from hfrecon.target_detect.twin import between_ridges

                y = between_ridges(local, float(far), y, RIDGE_TOP)
            if fin or fin_elevation > 0:
                from hfrecon.target_detect.fin import at_fin, view_elevation

                toward = 1.0 if far > mid else -1.0
                if fin:
                    y = at_fin(local, y, ridge_slope(local, toward))
                elif view_elevation(local, origins_local, y, up) < fin_elevation:
                    y = at_fin(local, y, ridge_slope(local, toward, body_only=body_line))
            if mirror > 0:
                from hfrecon.target_detect.mirror_plane import mirror_offset

                y = mirror_offset(local, float(far), y, mirror)
            return y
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
