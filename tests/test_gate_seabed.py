"""The gate's own seabed fit (prior.gate_seabed_tilt / gate_seabed_cut, issue 17 seabed-17)."""

from __future__ import annotations

import numpy as np

from hfrecon.config import load_config
from hfrecon.prior.gate import PriorGate
from hfrecon.prior.gate_seabed import GateSeabed, level_plane
from hfrecon.target_detect.detector import Detector


def _scene(rng):
    """A level seabed at z = 0.2 (noise 0.03 m), a steep 27 degree slab that outnumbers it and
    a block standing 1..2 m above the seabed."""
    xy = rng.uniform(-10, 10, (3000, 2))
    seabed = np.c_[xy, 0.2 + rng.normal(0, 0.03, len(xy))]
    u = rng.uniform(0, 4, 6000)
    slope = np.c_[rng.uniform(-8, 8, len(u)), u * np.cos(np.radians(27)),
                  0.5 + u * np.sin(np.radians(27))]  # fmt: skip
    block = np.c_[rng.uniform(-2, 2, (1000, 2)), rng.uniform(1.2, 2.2, 1000)]
    return seabed, slope, block


def test_level_plane_takes_the_level_seabed_not_a_steeper_slab():
    seabed, slope, block = _scene(np.random.default_rng(0))
    pts = np.concatenate([seabed, slope, block])
    n, d = level_plane(pts, threshold=0.15, iterations=400, max_tilt=10.0)  # pyright: ignore[reportGeneralTypeIssues]
    assert np.degrees(np.arccos(n[2])) < 2.0
    assert abs(-d / n[2] - 0.2) < 0.05  # the plane's height at x = y = 0
    # with a 30 degree limit the slab (more points than the seabed) wins
    n30, _ = level_plane(pts, threshold=0.15, iterations=400, max_tilt=30.0)  # pyright: ignore[reportGeneralTypeIssues]
    assert np.degrees(np.arccos(n30[2])) > 20.0


def test_gate_seabed_cut_scores_the_points_above_it_only():
    seabed, slope, block = _scene(np.random.default_rng(1))
    sb = GateSeabed(threshold=0.15, iterations=400, max_tilt=10.0, cut=0.5, min_height=0.3)
    up = sb.above_seabed(np.concatenate([seabed, block]))
    assert not up[: len(seabed)].any() and up[len(seabed) :].all()
    # no level plane among the points: every point is scored
    assert level_plane(slope, threshold=0.15, iterations=200, max_tilt=10.0) is None
    assert sb.above_seabed(slope).all()


def test_default_gate_keeps_the_detectors_fit():
    cfg = load_config([])
    assert isinstance(PriorGate.from_config(cfg.prior, {}, cfg.detect).seabed, Detector)
    cfg = load_config([], overrides=["prior.gate_seabed_tilt=10", "prior.gate_seabed_cut=0.5"])
    sb = PriorGate.from_config(cfg.prior, {}, cfg.detect).seabed
    assert isinstance(sb, GateSeabed) and sb.max_tilt == 10.0 and sb.cut == 0.5
