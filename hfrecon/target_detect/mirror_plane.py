"""A one-sided view's plane of symmetry (and heading axis) by the mirror's support, where the
view sees both sides.

On a side pass the seen half mirrored across any plane lands mostly where nothing was measured
(`hfrecon.target_detect.unseen`): mirror consistency cannot place the plane, and the ridge (the
fuselage's top) does. A view from high above a low, wide target (the suite's twin-boom
c337-port-far-high, c182-stbd-near's high wing) sees the far side too: there, the cluster
mirrored across the true plane lands on measured points (the far boom on the near one, the far
wing on the near one) while across the ridge (one boom's top, 1.35 m off on c337) much of it
does not. The ridge is then replaced by the mirror's best plane.

Method: the cluster in the box's frame (x along the heading, y across, z up); for candidate
planes y = o every `STEP` m from the seen far edge to `EXT` x the seen width beyond the seen
middle (the ridge's and the twin-boom test's range widened toward the sensor), the **support**:
the share of (a fixed sample of) the cluster's points whose mirror image lies within `RADIUS`
of a measured cluster point. The best candidate (the first of the ties) replaces the ridge only
when the view sees both sides: the support of the points more than `BAND` from that plane
(`both_sides`) at least `detect.plane_mirror` (0.8). Measured on the suite's one-sided views
(docs/dev-notes/issue-17-detect-11.md, -12.md): the best plane lies 0.2-0.7 m toward the sensor
from the ridge on every aircraft (the seen flank maps onto itself there), its support (all
points) 0.52-0.79 on the side passes of the airliners, e90, f16, f18, citation and t38-stbd,
0.887 on t38-port-far-noisy (the truth 0.25 m away: a small fuselage is "supported" within
0.3 m anyway), 0.934-0.958 on c182-stbd-near and 0.957 on c337's fuselage axis. A plane inside
the seen flank supports the points near it by themselves (an image within `RADIUS` of its own
point); without the points within `BAND` of the plane the side passes fall to 0.71 at most
(f18-stbd-far-high; t38-port 0.64) and the two views from high stay at 0.88-0.95.

Where the mirror placed the plane, the heading is taken by it too (`refine_yaw`): the yaw
within 6 deg of the box's whose best plane has the highest support, instead of the ridge's
line (on c337 a boom's, which turned the heading 2 deg the wrong way).

The same support tells the heading AXIS (`axis_support`, `detect.axis_mirror`): an aircraft's
cluster mirrored across the plane through the wing's line (the wrong axis: front onto back)
lands on less of itself than across the fuselage's plane. On c337 the prior takes the wing's
axis (1.23 vs 0.90 nats/point) where the support says 0.70 against 0.90.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import KDTree

RADIUS = 0.3  # m: a mirrored point within this of a measured one is supported
BAND = 0.3  # m: the threshold's support leaves out the points this near the plane
STEP = 0.05  # m between candidate planes
EXT = 0.1  # candidates reach this share of the seen width beyond the seen middle
SAMPLE = 4000  # cluster points mirrored (a fixed subsample)
SEED = 0


def support(
    local, offsets, *, radius: float = RADIUS, sample: int = SAMPLE, band: float = 0.0
) -> np.ndarray:
    """(len(offsets),) share of the cluster's points (M, 3; x along the heading, y across)
    whose mirror image across y = o lies within `radius` of a cluster point, per offset o;
    with `band` > 0, of the points more than `band` from the plane only (0 where none)."""
    local = np.asarray(local, float)
    rng = np.random.default_rng(SEED)
    p = local if len(local) <= sample else local[rng.choice(len(local), sample, replace=False)]
    tree = KDTree(local)
    out = np.zeros(len(offsets))
    for i, o in enumerate(offsets):
        m = p[np.abs(p[:, 1] - float(o)) >= band] if band > 0 else p.copy()
        if len(m) == 0:
            continue
        m[:, 1] = 2.0 * float(o) - m[:, 1]
        dist, _ = tree.query(m, distance_upper_bound=radius)
        out[i] = float(np.mean(dist <= radius))
    return out


def candidates(local, far: float) -> np.ndarray:
    """The candidate planes' y: from the seen far edge `far` to `EXT` x the seen width beyond
    the seen middle (toward the sensor)."""
    lo, hi = (float(v) for v in np.percentile(np.asarray(local, float)[:, 1], [0.5, 99.5]))
    mid = 0.5 * (lo + hi)
    beyond = mid + EXT * (hi - lo) * float(np.sign(mid - far) or 1.0)
    a, b = sorted((float(far), beyond))
    return np.arange(a, b + 1e-9, STEP)


def best_plane(local, far: float) -> tuple[float, float] | None:
    """(y of the best-supported plane, its support) of a one-sided cluster (None: too few
    points)."""
    if len(local) < 10:
        return None
    offs = candidates(local, far)
    if len(offs) == 0:
        return None
    s = support(local, offs)
    k = int(np.argmax(s))
    return float(offs[k]), float(s[k])


def both_sides(local, y: float) -> float:
    """The threshold's support of the plane `y`: `support` of the points more than `BAND`
    from it (a plane inside the seen flank maps the points near it onto themselves)."""
    return float(support(local, [y], band=BAND)[0])


def mirror_offset(local, far: float, y: float, min_support: float) -> float:
    """The plane `y` (the ridge's) replaced by the best-supported one when its support away
    from the plane (`both_sides`) is at least `min_support` (0: off)."""
    if min_support <= 0:
        return y
    best = best_plane(local, far)
    return best[0] if best is not None and both_sides(local, best[0]) >= min_support else y


def axis_support(det) -> float:
    """The best support (`best_plane`) of a one-sided detection's cluster in its box's frame:
    how well the view's cluster maps onto itself across a plane along this heading."""
    from hfrecon.geometry import rpy_matrix

    R = rpy_matrix(det.rpy_deg)
    c = np.asarray(det.center, float)
    local = (np.asarray(det.points, float) - c) @ R
    if len(local) < 10 or det.scene is None:
        return 0.0
    org = (np.asarray(det.scene[1], float) - c) @ R
    lo, hi = np.percentile(local[:, 1], [0.5, 99.5])
    far = float(lo if float(np.median(org[:, 1])) > 0.5 * (lo + hi) else hi)
    best = best_plane(local, far)
    return 0.0 if best is None else best[1]


YAW_SPAN_DEG = 6.0  # the heading searched within this of the box's (a view seeing both sides)
YAW_STEP_DEG = 1.0


def refine_yaw(det, origins, min_support: float, ridge_y) -> float | None:
    """The heading (rad) of a one-sided detection whose plane the mirror placed (a ridge, and
    support at least `min_support`, as `mirror_offset`): the yaw within `YAW_SPAN_DEG` of the
    box's whose best plane has the highest support (the ridge's line, which turns the heading
    otherwise, is a boom's on c337); None where the mirror does not place the plane.
    `ridge_y`: `unseen.ridge_y` (passed in: unseen imports this module)."""
    from hfrecon.geometry import rpy_matrix

    if min_support <= 0 or len(det.points) < 10:
        return None
    c = np.asarray(det.center, float)
    yaw0, roll = np.radians(det.rpy_deg[2]), np.radians(det.rpy_deg[0])

    def frame(yaw):
        R = rpy_matrix((float(np.degrees(roll)), 0.0, float(np.degrees(yaw))))
        local = (np.asarray(det.points, float) - c) @ R
        org = (np.asarray(origins, float) - c) @ R
        lo, hi = np.percentile(local[:, 1], [0.5, 99.5])
        mid = 0.5 * (lo + hi)
        far = float(lo if float(np.median(org[:, 1])) > mid else hi)
        return local, far, float(mid)

    local, far, mid = frame(yaw0)
    best = best_plane(local, far)
    if (
        ridge_y(local, 1.0 if far > mid else -1.0) is None
        or best is None
        or both_sides(local, best[0]) < min_support
    ):
        return None  # no ridge: the plane is free space's (mirror_offset is not asked there)
    yaws = yaw0 + np.radians(np.arange(-YAW_SPAN_DEG, YAW_SPAN_DEG + 1e-9, YAW_STEP_DEG))
    scores = [(b[1] if (b := best_plane(*frame(y)[:2])) else 0.0) for y in yaws]
    return float(yaws[int(np.argmax(scores))])
