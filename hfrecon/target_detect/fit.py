"""The target from measured points alone: seabed plane, the largest cluster above it, the
plane of bilateral symmetry, and the oriented box that the symmetry plane implies.

Seen from around, the heading is the symmetry plane's (the footprint's long axis is an aircraft's
wing half the time); the nose/tail direction is not observable from a mirror plane: modulo 180."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage
from scipy.spatial import KDTree

from hfrecon.errors import InputError
from hfrecon.target_detect.ransac import ransac_plane
from hfrecon.target_detect.span import slice_extent
from hfrecon.target_detect.unseen import rot_yaw_roll as _rot


@dataclass(frozen=True)
class Detection:
    """A detected target. `center`, `rpy_deg`, `size` are in the `[target]` convention (world
    frame box centre; roll/pitch/yaw; full extents along target x fwd, y port, z up); the mirror
    plane is target y = 0 (normal (0, 1, 0), offset 0). `confidence` values are in [0, 1]."""

    center: tuple[float, float, float]
    rpy_deg: tuple[float, float, float]
    size: tuple[float, float, float]
    seabed_normal: tuple[float, float, float]
    seabed_offset: float  # plane n.x + d = 0, n up
    symmetry_normal_world: tuple[float, float, float]
    confidence: dict[str, float]
    counts: dict[str, int]
    nose_tail: str = "ambiguous"  # "resolved" when the prior's likelihood told nose from tail
    nose_tail_note: str = "not tested"
    footprint_yaw_deg: float = 0.0  # long axis of the footprint's minimum-area rectangle
    points: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)), repr=False)  # the cluster
    seabed_points: np.ndarray = field(
        default_factory=lambda: np.zeros((0, 3)), repr=False
    )  # a sample
    axes_deg: tuple[float, ...] = ()  # one-sided view: the footprint's heading axis candidates
    scene: tuple[np.ndarray, np.ndarray] | None = field(default=None, repr=False)  # (pts, origins)


def fit_seabed(points, *, threshold, iterations, seed=0):
    """RANSAC plane through the lowest points (`ransac_plane`, up to 30 degrees: a hull side is a
    plane too), refitted on its inliers: (unit normal pointing up, offset d, inlier mask)."""
    found = ransac_plane(points, threshold=threshold, iterations=iterations, seed=seed)
    if found is None or found[2] <= -1:
        raise InputError("no seabed plane found in the measured points")
    n, d, _ = found
    inl = np.abs(points @ n + d) < threshold
    if inl.sum() < 3:
        raise InputError("no seabed plane found in the measured points")
    # least-squares refit on the inliers
    q = points[inl]
    centroid = q.mean(axis=0)
    _, _, vt = np.linalg.svd(q - centroid, full_matrices=False)
    n = vt[2] if vt[2][2] > 0 else -vt[2]
    d = -float(n @ centroid)
    inl = np.abs(points @ n + d) < threshold
    return n, d, inl


def above_plane(points, n, d, *, min_height, fallback):
    """(mask of the points above the seabed plane n.x + d = 0, the height cut): the cut is
    max(min_height, 3 sigma), sigma the seabed's spread from the points BELOW the plane (the
    target is all above it; `fallback` when none is below)."""
    height = points @ n + d
    below = height[height < 0]
    sigma = 1.4826 * float(np.median(-below)) if len(below) else fallback
    cut = max(min_height, 3.0 * sigma)
    return height > cut, cut


def largest_cluster(points, *, voxel, near, radius, min_hits):
    """Mask of the largest 26-connected set of occupied `voxel` cells (by point count); with
    `near` (x, y) and `radius`, only points inside that circle take part."""
    keep = np.ones(len(points), bool)
    if near is not None:
        r = radius if radius is not None else 15.0
        keep = np.hypot(points[:, 0] - near[0], points[:, 1] - near[1]) <= r
    if not keep.any():
        return keep
    p = points[keep]
    ijk = np.floor((p - p.min(axis=0)) / voxel).astype(np.int64)
    shape = ijk.max(axis=0) + 1
    if int(np.prod(shape)) > 50_000_000:
        raise InputError(
            "the points above the seabed span too large a volume: narrow with --near X Y --radius R"
        )
    # a cell needs two hits: lone noise hits above the seabed must not bridge clusters
    grid = np.zeros(shape, np.int32)
    np.add.at(grid, tuple(ijk.T), 1)
    grid = grid >= min_hits
    labels, n = ndimage.label(grid, structure=np.ones((3, 3, 3), bool))  # pyright: ignore[reportGeneralTypeIssues]
    point_label = labels[tuple(ijk.T)]
    counts = np.bincount(point_label, minlength=n + 1)
    counts[0] = 0
    mask = np.zeros(len(points), bool)
    mask[np.flatnonzero(keep)] = (point_label == int(np.argmax(counts))) & (point_label > 0)
    return mask


def min_area_rect_yaw(xy):
    """Yaw (rad) of the long side of the footprint's minimum-area rectangle, and its aspect ratio
    (short / long side)."""
    from scipy.spatial import ConvexHull

    hull = xy[ConvexHull(xy).vertices]
    edges = np.diff(np.vstack([hull, hull[:1]]), axis=0)
    best = (math.inf, 0.0, 1.0)
    for ex, ey in edges:
        a = math.atan2(ey, ex)
        c, s = math.cos(a), math.sin(a)
        u = hull @ np.array([c, s])
        v = hull @ np.array([-s, c])
        lu, lv = float(np.ptp(u)), float(np.ptp(v))
        if lu * lv < best[0]:
            yaw = a if lu >= lv else a + math.pi / 2
            best = (lu * lv, yaw, min(lu, lv) / max(lu, lv, 1e-9))
    yaw = (best[1] + math.pi / 2) % math.pi - math.pi / 2
    return yaw, best[2]


def azimuth_gap_deg(directions, bins=72):
    """The widest azimuth range (deg) that none of the xy `directions` falls in."""
    az = np.degrees(np.arctan2(directions[:, 1], directions[:, 0])) % 360.0
    hit = np.zeros(bins, bool)
    hit[(az / (360.0 / bins)).astype(np.int64) % bins] = True
    if not hit.any():
        return 360.0
    run, best = 0, 0
    for h in np.concatenate([hit, hit]):  # twice round: a gap may wrap past 0 deg
        run = 0 if h else run + 1
        best = max(best, run)
    return min(best, bins) * 360.0 / bins


def _normal(yaw, roll):
    """World normal of target y under roll then yaw (pitch 0)."""
    return np.array(
        [-math.sin(yaw) * math.cos(roll), math.cos(yaw) * math.cos(roll), math.sin(roll)]
    )


def mirror_score(points, tree, normal, offset, cap):
    """Mean cost of the points mirrored in the plane n.x = offset: their distance to the nearest
    measured point (truncated at `cap`): low when the plane maps the seen surface onto it."""
    s = points @ normal - offset
    mirrored = points - 2.0 * s[:, None] * normal[None, :]
    dist, _ = tree.query(mirrored, distance_upper_bound=cap)
    return float(np.minimum(dist, cap).mean())


def find_symmetry(points, center, *, max_roll_deg, cap, sample, seed=0):
    """(yaw, roll, offset, best score, score margin) of the best mirror plane containing the
    vertical through `center`, searched over yaw in [-90, 90) and roll within +-max_roll_deg,
    then refined locally (offset along the normal included)."""
    rng = np.random.default_rng(seed)
    p = points if len(points) <= sample else points[rng.choice(len(points), sample, False)]
    tree = KDTree(points)

    def score(yaw, roll, shift):
        n = _normal(yaw, roll)
        return mirror_score(p, tree, n, float(n @ center) + shift, cap)

    yaws = np.radians(np.arange(-90.0, 90.0, 3.0))
    rolls = np.radians(np.arange(-max_roll_deg, max_roll_deg + 1e-9, 5.0))
    coarse = np.array([[score(y, r, 0.0) for r in rolls] for y in yaws])
    iy, ir = np.unravel_index(int(np.argmin(coarse)), coarse.shape)
    # how much better than the best plane that is not this one (yaw >= 30 deg away)
    dyaw = np.abs((np.degrees(yaws - yaws[iy]) + 90.0) % 180.0 - 90.0)
    other = float(coarse[dyaw >= 30.0].min())
    yaw, roll, shift = float(yaws[iy]), float(rolls[ir]), 0.0
    for step_deg, step_m in ((1.5, 0.4), (0.5, 0.15), (0.2, 0.05)):
        best = (score(yaw, roll, shift), yaw, roll, shift)
        for _ in range(6):  # a few rounds of coordinate descent at this step
            moved = False
            for dy, dr, ds in (
                (1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1)
            ):  # fmt: skip
                cand = (
                    yaw + math.radians(dy * step_deg),
                    roll + math.radians(dr * step_deg),
                    shift + ds * step_m,
                )
                if abs(cand[1]) > math.radians(max_roll_deg + 5.0):
                    continue
                sc = score(*cand)
                if sc < best[0] - 1e-9:
                    best, moved = (sc, *cand), True
            _, yaw, roll, shift = best
            if not moved:
                break
    best_score = score(yaw, roll, shift)
    margin = max(0.0, (other - best_score) / max(other, 1e-9))
    yaw = (yaw + math.pi / 2) % math.pi - math.pi / 2
    n = _normal(yaw, roll)
    if float(n @ _normal(float(yaws[iy]), float(rolls[ir]))) < 0:  # wrapped: same plane, n -> -n
        roll = -roll
        n = _normal(yaw, roll)
    return yaw, roll, float(n @ center) + shift, best_score, margin


def detect_target(
    points,
    *,
    origins,
    near,
    radius,
    seabed_threshold,
    seabed_iterations,
    min_height,
    cluster_voxel,
    cluster_min_hits,
    margin,
    max_roll_deg,
    mirror_cap,
    mirror_sample,
    min_symmetry_margin,
    max_view_gap_deg,
    unseen_half,
    censor_band,
    censor_share,
    censored_height_ratio,
    footprint_height_quantile,
    line_bin,
    heading_axes,
    plane_ridge=False,
    plane_twin=False,
    plane_fin=False,
    plane_mirror=0.0,
    plane_fin_elevation=0.0,
    plane_fin_heading=False,
    ridge_yaw=False,
    flank_yaw=0.0,
    flank_outer=0.0,
    censored_flat_ratio=0.0,
    span_cell=0.0,
    length_cell=0.0,
    length_quantile=0.5,
    heading=None,
    roll=None,
) -> Detection:
    """The target in world `points` (N, 3), settings `DetectConfig`'s (`Detector`). One-sided
    view: `heading` (rad) the axis instead of the footprint's first (the prior's choice among
    `axes_deg`, `nose_tail`), `roll` (rad) the box's roll (else 0 or the near wing's)."""
    roll_given = roll  # `roll` is the mirror search's below
    points = np.asarray(points, float)
    if len(points) < 10:
        raise InputError(f"only {len(points)} measured points: too few to find a target in")
    n, d, inl = fit_seabed(points, threshold=seabed_threshold, iterations=seabed_iterations)
    above, cut = above_plane(points, n, d, min_height=min_height, fallback=seabed_threshold)
    if above.sum() < 10:
        raise InputError(
            f"no target above the seabed: {int(above.sum())} of {len(points)} points are more "
            f"than {cut:.2f} m above it"
        )
    up = points[above]
    mask = largest_cluster(
        up, voxel=cluster_voxel, near=near, radius=radius, min_hits=cluster_min_hits
    )
    if mask.sum() < 10:
        where = f" within {radius} m of {tuple(near)}" if near is not None else ""
        raise InputError(f"no cluster of points above the seabed{where}")
    cl = up[mask]
    # the footprint of the upper part: low wings and the scatter at the seabed skew the
    # rectangle of a one-sided view, the fuselage and hull along the heading stand higher
    h_cl = cl @ n + d
    upper = cl[h_cl >= np.percentile(h_cl, footprint_height_quantile)]
    xy_fp = (upper if len(upper) >= 10 else cl)[:, :2]
    yaw_fp, aspect = min_area_rect_yaw(xy_fp)
    axes = [yaw_fp]
    if line_bin > 0:  # the footprint's arms (fuselage, wing) rather than its rectangle
        from hfrecon.target_detect.heading import line_axes

        axes = line_axes(xy_fp, bin_m=line_bin, top=heading_axes) or axes
    c0 = cl.mean(axis=0)
    yaw, roll, offset, best, sym_margin = find_symmetry(
        cl, c0, max_roll_deg=max_roll_deg, cap=mirror_cap, sample=mirror_sample
    )
    gap = 0.0
    if origins is not None:
        # seen from one side only (a side pass): the unseen half may mirror the seen half
        # across any of several planes (a fuselage's front and back look alike), so mirror
        # consistency cannot pick the plane of symmetry
        org = np.asarray(origins, float)[above][mask]
        gap = azimuth_gap_deg(org[:, :2] - c0[:2])
    symmetric = sym_margin >= min_symmetry_margin and gap <= max_view_gap_deg
    one_sided = not symmetric
    if not symmetric:
        # no plane maps the seen surface onto itself clearly (one side seen, or no symmetry):
        # the footprint's long axis is the heading, the plane through the cluster's middle
        yaw = axes[0] if heading is None else float(heading)
        roll = 0.0 if roll_given is None else float(roll_given)
        if ridge_yaw and origins is not None:  # the heading along the ridge's line
            from hfrecon.target_detect.unseen import along_ridge

            graze = plane_fin_elevation if plane_fin_heading else 0.0  # the body's line
            org_w = np.asarray(origins, float)
            yaw = along_ridge(cl, c0, yaw, roll, org_w, graze, flank_yaw, flank_outer)
        offset = float(_normal(yaw, roll) @ c0)
    R = _rot(yaw, roll)
    local = (cl - c0) @ R  # target-frame coordinates about c0
    nrm = R[:, 1]
    off_local = offset - float(nrm @ c0)  # mirror plane at local y = off_local
    if not symmetric and unseen_half and origins is not None:
        # one side seen: the plane from free space, the box holds the mirrored unseen half
        from hfrecon.target_detect.unseen import plane_offset

        org = np.asarray(origins, float)
        off_local = plane_offset(
            local, (points - c0) @ R, (org - c0) @ R, voxel=0.5 * cluster_voxel,
            ridge=plane_ridge, twin=plane_twin, fin=plane_fin, mirror=plane_mirror,
            fin_elevation=plane_fin_elevation, up=R[2], body_line=plane_fin_heading,
        )  # fmt: skip
        offset = off_local + float(nrm @ c0)
        symmetric = True  # the box is symmetric about that plane; its confidence stays 0
    q = np.percentile(local, [0.5, 99.5], axis=0)  # single stray hits do not stretch the box
    q[:, 0] = np.percentile(local[:, 0], [length_quantile, 100.0 - length_quantile])
    half_y = float(max(abs(q[0, 1] - off_local), abs(q[1, 1] - off_local)))
    lo = np.array([q[0, 0], off_local - half_y, q[0, 2]])
    hi = np.array([q[1, 0], off_local + half_y, q[1, 2]])
    if not symmetric:
        lo[1], hi[1] = q[0, 1], q[1, 1]
    elif span_cell > 0:  # a low wing under the seabed-noise cut (span.py)
        from hfrecon.target_detect.span import widen

        org = np.asarray(origins, float) if one_sided and origins is not None else None
        lo, hi = widen(points, n, d, c0, R, lo, hi, off_local, cell=span_cell, origins=org)
    z = R[:, 2]  # the cluster starts `cut` above the seabed: the box goes down to the seabed
    lo[2] = min(lo[2], -(float(n @ c0) + d) / float(n @ z))
    censored = False
    if origins is not None and censored_height_ratio > 0:
        from hfrecon.target_detect.height import censored_height, censored_ratio, top_censored

        org_all = np.asarray(origins, float)
        censored = top_censored(
            cl, org_all[above][mask], points, org_all, band=censor_band, share=censor_share
        )
        if censored:  # the top was not seen: the height from the length (a flat top's own)
            ratio = censored_ratio(local, censored_height_ratio, censored_flat_ratio)
            hi[2] = lo[2] + censored_height(hi[2] - lo[2], hi[0] - lo[0], ratio=ratio)
    if length_cell > 0 and (ext := slice_extent(local, length_cell)) is not None:
        lo[0], hi[0] = min(lo[0], ext[0]), max(hi[0], ext[1])  # tapering ends (span.py)
    center = c0 + R @ ((lo + hi) / 2)
    size = hi - lo + 2 * margin
    conf = {
        "seabed": min(1.0, float(inl.mean() / max(1e-9, 1.0 - above.mean()))),
        "cluster": float(mask.mean()),
        "footprint_heading": float(1.0 - aspect),
        "symmetry": float(sym_margin) if symmetric and not one_sided else 0.0,
        "nose_tail": 0.0,
        "view_coverage": float(1.0 - gap / 360.0),
        "top_seen": 0.0 if censored else 1.0,
    }
    step = max(1, int(inl.sum()) // 4000)
    return Detection(
        center=_t3(center),
        rpy_deg=_t3((math.degrees(roll), 0.0, math.degrees(yaw))),
        size=_t3(size),
        seabed_normal=_t3(n),
        seabed_offset=float(d),
        symmetry_normal_world=_t3(nrm),
        confidence=conf,
        counts={
            "points": len(points),
            "seabed": int(inl.sum()),
            "above_seabed": int(above.sum()),
            "cluster": int(mask.sum()),
        },
        footprint_yaw_deg=math.degrees(yaw_fp),
        points=cl,
        seabed_points=points[inl][::step],
        axes_deg=tuple(round(math.degrees(a), 2) for a in axes) if one_sided else (),
        scene=(points, np.asarray(origins, float)) if origins is not None else None,
    )


def _t3(v) -> tuple[float, float, float]:
    return (round(float(v[0]), 4), round(float(v[1]), 4), round(float(v[2]), 4))
