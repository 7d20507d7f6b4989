"""`prior.gate_seabed_band` (issue 17, shiftcap-20): the gate's seabed fitted on the points near
the box's bottom face only, so a hull's flank that outnumbers a strip of seabed cannot win it."""

from __future__ import annotations

import numpy as np

from hfrecon.config import load_config
from hfrecon.geometry import TargetFrame
from hfrecon.prior.gate import PriorGate
from hfrecon.prior.gate_seabed import BandSeabed
from hfrecon.target_detect.detector import Detector

# a 20 x 4 x 5 m box standing on z = 0
BOX = TargetFrame.from_pose((0.0, 0.0, 2.5), (0.0, 0.0, 0.0), (20.0, 4.0, 5.0))


def _scene(rng):
    """Noisy seabed at z = 0 in the crop's margin beside the box and beyond its two ends (a
    one-sided view shows no more) and a flank rising at 27 degrees from 0.2 m above it (below
    that the bilge turns under the hull, out of view), with four times the seabed's points."""
    x = rng.uniform(-10.5, 10.5, 1500)
    y = np.where(np.abs(x) > 10, rng.uniform(-2.5, 2.5, 1500), rng.uniform(-2.5, -2.0, 1500))
    strip = np.c_[x, y, rng.normal(0, 0.1, 1500)]
    u = rng.uniform(0.2 / np.sin(np.radians(27)), 4.4, 6000)
    flank = np.c_[rng.uniform(-10, 10, len(u)), -2.0 + u * np.cos(np.radians(27)),
                  u * np.sin(np.radians(27))]  # fmt: skip
    return strip, flank


def _band(band=0.3, tilt=10.0):
    return BandSeabed(threshold=0.15, iterations=400, max_tilt=tilt, cut=None, min_height=0.3,
                      band=band)  # fmt: skip


def test_band_fit_takes_the_seabed_strip_where_the_crops_fit_takes_the_flank():
    strip, flank = _scene(np.random.default_rng(0))
    pts = np.concatenate([strip, flank])
    high = pts[:, 2] > 0.6
    up = _band().above_seabed_in(pts, BOX)
    assert up is not None
    assert not up[: len(strip)].any()  # the seabed is not scored
    assert up[high].mean() > 0.9  # the flank is (the plane may lean a few degrees with it)
    # the whole crop's fit (the detector's) takes the flank for the seabed and cuts most of it
    det = Detector.from_config(load_config([]).detect)
    assert det.above_seabed(pts)[high].mean() < 0.5


def test_band_fit_finds_nothing_when_no_point_is_near_the_box_bottom():
    strip, flank = _scene(np.random.default_rng(1))
    sunk = TargetFrame.from_pose((0.0, 0.0, -9.0), (0.0, 0.0, 0.0), (20.0, 4.0, 5.0))
    assert _band().above_seabed_in(np.concatenate([strip, flank]), sunk) is None


def test_band_alone_does_not_fix_a_strips_roll():
    # within 30 degrees a plane through the strip's middle and the flank's foot outscores the
    # level one: the band's fit needs the level limit (prior.gate_seabed_tilt)
    strip, flank = _scene(np.random.default_rng(0))
    up = _band(tilt=30.0).above_seabed_in(np.concatenate([strip, flank]), BOX)
    assert up is not None and up[: len(strip)].any()


def test_gate_uses_the_band_with_the_box_and_the_crops_fit_without():
    strip, flank = _scene(np.random.default_rng(2))
    pts = np.concatenate([strip, flank])
    sets = ["prior.gate_seabed_band=0.3", "prior.gate_seabed_tilt=10"]
    cfg = load_config([], overrides=sets)
    gate = PriorGate.from_config(cfg.prior, {}, cfg.detect)
    band = gate.seabed_band
    assert isinstance(band, BandSeabed) and (band.band, band.max_tilt) == (0.3, 10.0)
    up = band.above_seabed_in(pts, BOX)
    assert up is not None
    np.testing.assert_array_equal(gate.target_points(pts, BOX), pts[up])
    assert gate.seabed is not None
    np.testing.assert_array_equal(gate.target_points(pts), pts[gate.seabed.above_seabed(pts)])
    # no point near the box's bottom: the crop's fit
    sunk = TargetFrame.from_pose((0.0, 0.0, -9.0), (0.0, 0.0, 0.0), (20.0, 4.0, 5.0))
    np.testing.assert_array_equal(gate.target_points(pts, sunk), gate.target_points(pts))


def test_gate_seabed_band_is_off_by_default():
    cfg = load_config([])
    assert cfg.prior.gate_seabed_band is None
    assert PriorGate.from_config(cfg.prior, {}, cfg.detect).seabed_band is None
