"""A low wing under the seabed-noise cut: the box widened to the raised seabed cells."""

from __future__ import annotations

import math

import numpy as np

from hfrecon.config import DetectConfig
from hfrecon.target_detect.detector import Detector
from hfrecon.target_detect.span import raised_half_span, slice_extent

NOISE = 0.4  # m: the seabed's spread; the cut (3 sigma) is ~1.2 m, above the wing


def _scene(rng, *, wing: bool, half_span=5.0, n=150_000):
    """Noisy seabed (z = 0) with a fuselage 8 x 1.6 x 2.5 m (a fin at its stern) and, when
    `wing`, a low wing 1.5 m chord, 2 half_span wide, its top 0.7 m up; seen from above
    (the seabed under the wing is hidden)."""
    xy = rng.uniform(-20, 20, (n, 2))
    under = np.abs(xy[:, 1]) < 0.8
    if wing:
        under |= (np.abs(xy[:, 1]) < half_span) & (xy[:, 0] > -1.0) & (xy[:, 0] < 0.5)
    xy = xy[~under]
    seabed = np.column_stack([xy, rng.normal(0, NOISE, len(xy))])
    m = 12_000
    body = np.column_stack(
        [rng.uniform(-4, 4, m), rng.uniform(-0.8, 0.8, m), rng.uniform(0, 2.5, m)]
    )
    face = rng.integers(0, 3, m)
    body[face == 0, 1], body[face == 1, 1], body[face == 2, 2] = -0.8, 0.8, 2.5
    fin = np.column_stack(
        [rng.uniform(2.5, 3.8, 2000), rng.uniform(-0.1, 0.1, 2000), rng.uniform(2.5, 3.8, 2000)]
    )
    parts = [seabed, body, fin]
    if wing:
        k = int(75 * 1.5 * 2 * half_span)  # the seabed's density
        parts.append(
            np.column_stack(
                [rng.uniform(-1.0, 0.5, k), rng.uniform(-half_span, half_span, k), np.full(k, 0.7)]
            )
        )
    return np.concatenate(parts) + rng.normal(0, 0.03, (sum(len(p) for p in parts), 3))


def test_seen_from_around_the_low_wing_widens_the_box():
    rng = np.random.default_rng(3)
    pts = _scene(rng, wing=True)
    off = Detector.from_config(DetectConfig(span_cell=0.0))(pts)
    on = Detector.from_config(DetectConfig())(pts)
    assert abs((on.rpy_deg[2] + 90) % 180 - 90) < 3.0  # the fuselage's axis
    assert off.size[1] < 3.0  # the wing is under the cut: the fuselage's width
    assert abs(on.size[1] - 10.0) < 1.2  # the wing's span
    assert (on.size[0], on.size[2]) == (off.size[0], off.size[2])  # the length, height kept


def test_without_a_wing_the_box_keeps_its_width():
    rng = np.random.default_rng(4)
    pts = _scene(rng, wing=False)
    off = Detector.from_config(DetectConfig(span_cell=0.0))(pts)
    on = Detector.from_config(DetectConfig())(pts)
    assert on.size == off.size


def test_raised_half_span_one_side_and_mirrored():
    """In the box's frame: a wing seen on the +y side only counts one-sided (side +1), not
    mirrored (its mirror cells are not raised), and not on the -y side."""
    rng = np.random.default_rng(5)
    n = 80_000
    local = np.column_stack([rng.uniform(-15, 15, n), rng.uniform(-15, 15, n), np.zeros(n)])
    height = rng.normal(0, NOISE, n)
    wing = (local[:, 1] > 0) & (local[:, 1] < 6.0) & (np.abs(local[:, 0]) < 1.0)
    height[wing] = 0.8 + rng.normal(0, 0.05, int(wing.sum()))
    body = np.abs(local[:, 1]) < 1.0
    body &= np.abs(local[:, 0]) < 4.0
    height[body] = 2.0
    lo, hi = np.array([-4.0, -1.0, 0.0]), np.array([4.0, 1.0, 2.0])
    one = raised_half_span(local, height, lo, hi, 0.0, cell=0.5, side=1.0)
    assert one is not None and abs(one - 6.0) <= 0.5
    assert (raised_half_span(local, height, lo, hi, 0.0, cell=0.5, side=-1.0) or 0.0) < 1.6
    assert (raised_half_span(local, height, lo, hi, 0.0, cell=0.5) or 0.0) < 1.6
    assert math.isfinite(one)


def test_slice_extent_reaches_a_tapering_nose_not_a_stray_hit():
    """A fuselage 10 m long whose last 3 m taper to a point at each end: the points'
    percentiles cut its ends, the slices holding 2 cells reach them; a lone stray hit 2 m
    beyond the nose does not stretch it."""
    rng = np.random.default_rng(6)
    x = rng.uniform(-5, 5, 40_000)
    r = 1.0 * np.clip((5.0 - np.abs(x)) / 3.0, 0.0, 1.0)  # radius: 1 m, tapering to 0
    a = rng.uniform(0, 2 * math.pi, len(x))
    local = np.column_stack([x, r * np.cos(a), r * np.sin(a)])
    local = np.vstack([local, [[7.0, 0.0, 0.0]]])
    q = np.percentile(local[:, 0], [0.5, 99.5])
    ext = slice_extent(local, 0.2)
    assert ext is not None
    assert q[1] - q[0] < 9.95  # the percentiles
    assert abs(ext[0] + 5.0) < 0.45 and abs(ext[1] - 5.0) < 0.45
    assert slice_extent(np.zeros((0, 3)), 0.2) is None


def test_length_quantile_reaches_a_thin_end():
    """The box's length from the cluster's 0.1-99.9 percentiles along the heading reaches
    further into a thin tail than the 0.5-99.5 ones; width and height are kept."""
    rng = np.random.default_rng(6)
    pts = _scene(rng, wing=False)
    tail = np.column_stack(
        [rng.uniform(-6.0, -4.0, 150), rng.uniform(-0.2, 0.2, 150), rng.uniform(1.5, 2.0, 150)]
    )
    pts = np.concatenate([pts, tail])
    wide = Detector.from_config(DetectConfig(length_quantile=0.5))(pts)
    far = Detector.from_config(DetectConfig(length_quantile=0.1))(pts)
    assert far.size[0] > wide.size[0] + 0.3
    assert (far.size[1], far.size[2]) == (wide.size[1], wide.size[2])
