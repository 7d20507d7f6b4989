"""A flat-topped one-sided view's heading along its flank (`detect.flank_yaw`, `flank_outer`)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_target_more import _scene

from hfrecon.config import DetectConfig, load_config
from hfrecon.target_detect.detector import Detector
from hfrecon.target_detect.flank import flank_slope, outer_flank_slope
from hfrecon.target_detect.unseen import along_ridge


def _hull(slope: float, taper: bool, n: int = 6000, seed: int = 0) -> np.ndarray:
    """Points of a hull's side facing +y (M, 3): a wall along y = slope x over x in [-10, 10]
    whose ends (|x| > 6) taper inward by 0.3 m a metre when `taper`, with points inside too."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(-10, 10, n)
    wall = 1.5 + slope * x - (0.3 * np.maximum(np.abs(x) - 6.0, 0.0) if taper else 0.0)
    y = wall - rng.exponential(0.6, n)  # the deck and the flank below the edge
    return np.c_[x, y + rng.normal(0, 0.02, n), rng.uniform(0, 3, n)]


def test_flank_slope_reads_the_wall_in_the_middle_of_the_length():
    for slope in (-0.035, 0.0, 0.05):
        pts = _hull(slope, taper=True)
        got = flank_slope(pts, 1.0, 0.4)
        assert got == pytest.approx(slope, abs=0.006), (slope, got)
        # the wall is the sensor's side: read from -y it is the scatter's edge, not the wall
        assert flank_slope(pts * np.array([1.0, -1.0, 1.0]), -1.0, 0.4) == pytest.approx(
            -slope, abs=0.006
        )
    assert flank_slope(_hull(0.0, taper=True), 1.0, 0.0) is None  # off
    assert flank_slope(_hull(0.0, taper=True)[:100], 1.0, 0.4) is None  # too few strips


def test_a_flat_top_seen_from_one_side_is_turned_onto_its_flank():
    # a flat-topped box (no ridge) seen from the port side: its heading, 3 deg off, is kept
    # without the flank and turned onto the wall facing the track with it
    pts, org = _scene([((0, 0, 1.0), (12, 3, 2))])
    top = pts[pts[:, 2] > 0.3]
    c0 = top.mean(axis=0)
    for off in (-3.0, 3.0):
        kept = along_ridge(top, c0, math.radians(off), 0.0, org)
        assert kept == pytest.approx(math.radians(off))
        yaw = along_ridge(top, c0, math.radians(off), 0.0, org, flank=0.4)
        assert abs(math.degrees(yaw)) < 0.5, (off, math.degrees(yaw))


def test_flank_yaw_reaches_the_detector():
    cfg = load_config(overrides=["detect.flank_yaw=0.4"])
    assert Detector.from_config(cfg.detect).flank_yaw == 0.4
    assert Detector.from_config(DetectConfig()).flank_yaw == 0.0


def _bow_hull(slope: float, n: int = 8000, seed: int = 1) -> np.ndarray:
    """As `_hull`, facing +y, but straight from the stern (x = -10) to x = 2 and tapering
    inward by 0.12 m a metre from there to the bow (x = 10): the parallel body is not the
    middle of the length (ship-port's)."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(-10, 10, n)
    wall = 1.5 + slope * x - 0.12 * np.maximum(x - 2.0, 0.0)
    y = wall - rng.exponential(0.6, n)
    return np.c_[x, y + rng.normal(0, 0.02, n), rng.uniform(0, 3, n)]


def test_outer_flank_slope_reads_the_parallel_body_not_the_taper():
    for slope in (-0.035, 0.0, 0.05):
        pts = _bow_hull(slope)
        got = outer_flank_slope(pts, 1.0, 0.08)
        middle = flank_slope(pts, 1.0, 0.4)
        assert got is not None and middle is not None
        assert got == pytest.approx(slope, abs=0.004), (slope, got)
        # the middle share reads part of the bow's taper
        assert abs(middle - slope) > 2 * abs(got - slope) + 0.004
        flip = pts * np.array([1.0, -1.0, 1.0])  # seen from -y
        assert outer_flank_slope(flip, -1.0, 0.08) == pytest.approx(-slope, abs=0.004)
    assert outer_flank_slope(_bow_hull(0.0), 1.0, 0.0) is None  # off
    assert outer_flank_slope(_bow_hull(0.0)[:100], 1.0, 0.08) is None  # too few strips


def test_the_outer_flank_turns_a_flat_top_and_reaches_the_detector():
    pts, org = _scene([((0, 0, 1.0), (12, 3, 2))])
    top = pts[pts[:, 2] > 0.3]
    c0 = top.mean(axis=0)
    for off in (-3.0, 3.0):
        yaw = along_ridge(top, c0, math.radians(off), 0.0, org, outer=0.08)
        assert abs(math.degrees(yaw)) < 0.5, (off, math.degrees(yaw))
    cfg = load_config(overrides=["detect.flank_outer=0.08"])
    assert Detector.from_config(cfg.detect).flank_outer == 0.08
    assert Detector.from_config(DetectConfig()).flank_outer == 0.0
