"""A one-sided view that sees both sides: the plane and the heading axis by the mirror's support."""

from __future__ import annotations

import numpy as np

from hfrecon.target_detect.fit import Detection
from hfrecon.target_detect.mirror_plane import (
    axis_support,
    best_plane,
    mirror_offset,
    refine_yaw,
    support,
)
from hfrecon.target_detect.nose_tail import _axis
from hfrecon.target_detect.unseen import plane_offset, ridge_y


def _twin_boom(rng, n=30_000):
    """A twin boom seen from high above (both sides seen), plane at y = 0, x along the heading:
    two booms (radius 0.3 m, tops at z 2.0) at y = +-1.4, a lower pod (top 1.7) at y = 0 and a
    wing (z 1.2) across y -6 .. 6; the near boom seen on its flank only, the far one's top
    whole (the ridge: on the far boom, as on c337-port-far-high)."""

    def boom(y, m, top):
        a = rng.uniform(0, top, m)
        return np.column_stack([rng.uniform(-4, 3, m), y + 0.3 * np.cos(a), 1.7 + 0.3 * np.sin(a)])

    pod = np.column_stack(
        [rng.uniform(-1, 3, n // 6), rng.uniform(-0.5, 0.5, n // 6), rng.uniform(1.2, 1.7, n // 6)]
    )
    wing = np.column_stack(
        [rng.uniform(0, 2.0, n // 2), rng.uniform(-6, 6, n // 2), np.full(n // 2, 1.2)]
    )
    parts = [boom(-1.4, n // 8, np.pi), boom(1.4, n // 20, 0.8), pod, wing]
    pts = np.concatenate(parts)
    return pts + rng.normal(0, 0.02, pts.shape)


def _half_fuselage(rng, n=20_000):
    """A fuselage (radius 1.1 m, axis y = 0) seen from +y only: its near flank."""
    a = np.radians(rng.uniform(-90.0, 75.0, n))
    return np.column_stack([rng.uniform(-8, 8, n), 1.1 * np.cos(a), 1.5 + 1.1 * np.sin(a)])


def test_support_peaks_at_the_plane_of_a_target_seen_on_both_sides():
    rng = np.random.default_rng(0)
    local = _twin_boom(rng)
    offs = np.arange(-2.0, 2.01, 0.1)
    s = support(local, offs)
    assert abs(float(offs[int(np.argmax(s))])) < 0.15
    assert s.max() > 0.9


def test_the_ridge_on_a_boom_is_replaced_by_the_mirrors_plane():
    rng = np.random.default_rng(1)
    local = _twin_boom(rng)
    scene = local.copy()
    origins = np.tile([0.0, 20.0, 8.0], (len(local), 1))  # the sensor on +y, high up
    old = plane_offset(local, scene, origins, voxel=0.2, ridge=True)
    assert abs(old) > 1.0  # the ridge: the far boom's top (the old code)
    new = plane_offset(local, scene, origins, voxel=0.2, ridge=True, mirror=0.9)
    assert abs(new) < 0.15


def test_a_side_view_keeps_the_ridge():
    rng = np.random.default_rng(2)
    local = _half_fuselage(rng)
    assert mirror_offset(local, -1.1, 0.3, 0.9) == 0.3  # too little support: the ridge stays
    assert mirror_offset(local, -1.1, 0.3, 0.0) == 0.3  # off


def test_the_plane_needs_the_support():
    rng = np.random.default_rng(4)
    local = _twin_boom(rng)
    best = best_plane(local, -6.0)
    assert best is not None
    s = best[1]
    assert abs(mirror_offset(local, -6.0, 1.4, 0.9)) < 0.15  # the far boom's ridge: moved
    assert mirror_offset(local, -6.0, 1.4, s + 0.01) == 1.4  # support under the threshold: kept


def _det(points, yaw_deg, origins):
    return Detection(
        center=(0.0, 0.0, 1.0), rpy_deg=(0.0, 0.0, yaw_deg), size=(10.0, 12.0, 2.0),
        seabed_normal=(0.0, 0.0, 1.0), seabed_offset=0.0, symmetry_normal_world=(0.0, 1.0, 0.0),
        confidence={}, counts={}, points=points, scene=(points, origins),
    )  # fmt: skip


def test_the_fuselage_axis_has_more_support_than_the_wing_axis():
    rng = np.random.default_rng(3)
    pts = _twin_boom(rng)  # the heading along x: the plane y = 0
    org = np.tile([0.0, 20.0, 8.0], (len(pts), 1))
    along, across = axis_support(_det(pts, 0.0, org)), axis_support(_det(pts, 90.0, org))
    assert along > 0.9 and along - across > 0.1


def test_the_mirror_overrides_the_priors_axis_only_by_its_margin_and_with_the_prior_in():
    best_of, cues = [1.23, 0.90], [0.0, 0.13]
    weights = [[0.13, 1.0], [0.5, 0.4]]
    assert _axis(best_of, weights, cues, 0.2, 0.05) == (0, "the footprint's")  # the old choice
    assert _axis(best_of, weights, cues, 0.2, 0.05, (0.70, 0.90), 0.1)[0] == 1
    assert _axis(best_of, weights, cues, 0.2, 0.05, (0.70, 0.75), 0.1)[0] == 0  # under margin
    assert _axis(best_of, [[0.1, 1.0], [0.0, 0.0]], cues, 0.2, 0.05, (0.7, 0.9), 0.1)[0] == 0


def test_the_heading_by_the_mirror_where_it_placed_the_plane():
    rng = np.random.default_rng(5)
    a = np.radians(3.0)  # the target turned 3 deg from the box's heading
    rot = np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])
    pts = _twin_boom(rng) @ rot.T + np.array([0.0, 1.4, 0.0])  # the box's centre on a boom
    org = np.tile([0.0, 20.0, 8.0], (len(pts), 1))
    det = _det(pts, 0.0, org)
    yaw = refine_yaw(det, org, 0.9, ridge_y)
    assert yaw is not None and abs(np.degrees(yaw) - 3.0) <= 1.0
    assert refine_yaw(det, org, 0.0, ridge_y) is None  # off


def test_no_heading_from_the_mirror_on_a_side_view():
    rng = np.random.default_rng(6)
    pts = _half_fuselage(rng)
    org = np.tile([0.0, 20.0, 1.0], (len(pts), 1))
    assert refine_yaw(_det(pts, 0.0, org), org, 0.9, ridge_y) is None


def test_the_threshold_leaves_out_the_points_near_the_plane():
    from hfrecon.target_detect.mirror_plane import BAND, both_sides

    rng = np.random.default_rng(7)
    side = _half_fuselage(rng)  # one flank: a plane inside it maps the points near it on themselves
    best = best_plane(side, -1.1)
    assert best is not None
    assert both_sides(side, best[0]) < best[1] - 0.2
    boom = _twin_boom(rng)  # both sides seen: the far side's points land on the near side's
    assert both_sides(boom, 0.0) > 0.9
    s = support(boom, [0.0], band=BAND)[0]
    assert s == both_sides(boom, 0.0)
    assert support(side, [5.0], band=20.0)[0] == 0.0  # no point outside the band
