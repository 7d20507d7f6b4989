"""A one-sided view's plane of symmetry at the fin, not at the seen top of a wide fuselage."""

from __future__ import annotations

import numpy as np

from hfrecon.target_detect.fin import at_fin, fin_points
from hfrecon.target_detect.unseen import ridge_slope, ridge_y


def _side_view(rng, fins=(0.0,), n=20_000):
    """A fuselage (radius 1.1 m, 16 m long, axis at y = 0, z = 1.5) seen from +y below its top
    (the arc from the bottom to 75 deg above the horizontal), with fins over x -8 .. -6 up to
    z 3.5 (each fin's near face, 0.08 m from its plane), in the box's frame."""
    a = np.radians(rng.uniform(-90.0, 75.0, n))
    body = np.column_stack([rng.uniform(-8, 8, n), 1.1 * np.cos(a), 1.5 + 1.1 * np.sin(a)])
    parts = [body]
    for y in fins:
        m = n // 10
        parts.append(
            np.column_stack(
                [rng.uniform(-8, -6, m), np.full(m, y + 0.08), rng.uniform(2.4, 3.5, m)]
            )
        )
    return np.concatenate(parts) + rng.normal(0, 0.03, (sum(len(p) for p in parts), 3))


def test_the_fin_puts_the_plane_where_the_ridge_misses_it():
    rng = np.random.default_rng(1)
    local = _side_view(rng)
    ridge = ridge_y(local, -1.0)  # the far side is -y
    assert ridge is not None and ridge > 0.15  # the seen top: on the near flank
    fin = fin_points(local)
    assert fin is not None and abs(float(np.median(local[fin, 1])) - 0.08) < 0.05
    assert abs(at_fin(local, ridge, ridge_slope(local, -1.0)) - 0.08) < 0.05


def test_a_twin_fin_off_the_plane_keeps_the_ridge():
    rng = np.random.default_rng(2)
    local = _side_view(rng, fins=(1.3,))  # the near one of two fins
    ridge = ridge_y(local, -1.0)
    assert ridge is not None
    assert at_fin(local, ridge, ridge_slope(local, -1.0)) == ridge


def test_no_fin_no_plane():
    rng = np.random.default_rng(3)
    local = _side_view(rng, fins=())
    assert fin_points(local) is None


def test_the_fin_is_carried_to_the_middle_along_the_ridge_line():
    rng = np.random.default_rng(4)
    a = np.radians(4.0)  # the heading 4 deg off the body's axis
    rot = np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])
    local = _side_view(rng) @ rot.T
    fin = fin_points(local)
    assert fin is not None and float(np.median(local[fin, 1])) < -0.3  # the fin 7 m behind
    ridge = ridge_y(local, -1.0)
    assert ridge is not None
    assert abs(at_fin(local, ridge, ridge_slope(local, -1.0)) - 0.08) < 0.06


def _origins(n, y, z):
    return np.tile([0.0, y, z], (n, 1))


def test_the_view_elevation_over_the_bodys_top():
    from hfrecon.target_detect.fin import view_elevation

    rng = np.random.default_rng(5)
    local = _side_view(rng, fins=())  # the body's top at z 1.5 + 1.1 (its 95th percentile)
    low = view_elevation(local, _origins(len(local), 14.0, 3.0), 0.2)
    high = view_elevation(local, _origins(len(local), 14.0, 6.0), 0.2)
    assert 0.5 < low < 3.0  # atan(0.4 / 13.8): 1.7 deg
    assert 11.0 < high < 16.0  # atan(3.4 / 13.8): 13.8 deg
    assert view_elevation(local, _origins(len(local), 14.0, 1.0), 0.2) < 0  # from below the top


def test_the_fin_takes_the_plane_only_where_the_view_grazes_the_top():
    from hfrecon.target_detect.unseen import plane_offset

    rng = np.random.default_rng(6)
    local = _side_view(rng)
    ridge = ridge_y(local, -1.0)
    assert ridge is not None and ridge > 0.15
    for z, fin_taken in ((3.0, True), (6.0, False)):
        org = _origins(len(local), 14.0, z)
        y = plane_offset(local, local, org, voxel=0.2, ridge=True, fin_elevation=5.0)
        assert (abs(y - 0.08) < 0.05) if fin_taken else (abs(y - ridge) < 1e-9)
        off = plane_offset(local, local, org, voxel=0.2, ridge=True)  # off: the ridge
        assert abs(off - ridge) < 1e-9


def test_where_the_view_grazes_the_top_the_body_line_leaves_the_fin_out():
    import math

    from hfrecon.target_detect.unseen import along_ridge, grazing, plane_offset

    rng = np.random.default_rng(7)
    local = _side_view(rng)  # the body's seen top on the near flank, the fin on the plane
    m = 6000  # and a fin (with its dorsal part) over a quarter of the length, as b737's
    fin = np.column_stack([rng.uniform(-8, -4, m), np.full(m, 0.08), rng.uniform(2.4, 3.5, m)])
    local = np.concatenate([local, fin + rng.normal(0, 0.03, fin.shape)])
    skewed = ridge_slope(local, -1.0)
    body = ridge_slope(local, -1.0, body_only=True)
    assert skewed is not None and body is not None
    assert abs(math.degrees(math.atan(skewed))) > 0.5  # the line through the fin and the top
    assert abs(math.degrees(math.atan(body))) < 0.2  # the body's top alone runs along x
    low, high = _origins(len(local), 14.0, 3.0), _origins(len(local), 14.0, 6.0)
    assert grazing(local, low, -1.0, 5.0) and not grazing(local, high, -1.0, 5.0)
    assert not grazing(local, low, -1.0, 0.0)  # off
    c0 = np.zeros(3)
    yaw = along_ridge(local, c0, 0.0, 0.0, low, fin_elevation=5.0)
    assert abs(math.degrees(yaw)) < 0.2  # the heading stays on the body's axis
    assert abs(math.degrees(along_ridge(local, c0, 0.0, 0.0, low))) > 0.5  # without: turned
    assert along_ridge(local, c0, 0.0, 0.0, high, fin_elevation=5.0) == along_ridge(
        local, c0, 0.0, 0.0, high
    )  # seen from higher: the line as before
    assert ridge_slope(_side_view(rng, fins=()), -1.0, body_only=True) is not None  # no fin
    turned = along_ridge(local, c0, 0.0, 0.0, low)  # the old line's heading: the fin carried
    a = np.array([[np.cos(turned), np.sin(turned), 0.0], [-np.sin(turned), np.cos(turned), 0.0]])
    rot = np.vstack([a, [0.0, 0.0, 1.0]])  # the points in the turned frame
    kw = {"voxel": 0.2, "ridge": True, "fin_elevation": 5.0}
    body = plane_offset(local @ rot.T, local @ rot.T, low, **kw, body_line=True)
    skew = plane_offset(local @ rot.T, local @ rot.T, low, **kw)
    assert abs(body - skew) > 0.05  # the fin carried along the body's line, not the skewed one
