"""Target detection: a side pass at the sensor's altitude never sees the target's top (the
highest beam stops below it); the box's height then comes from the length, not the seen top."""

import numpy as np

from hfrecon.config import DetectConfig
from hfrecon.target_detect.detector import Detector
from hfrecon.target_detect.height import censored_height, top_censored
from tests.test_target_more import _scene


def _below_top_beam(pts, org, top_beam_deg):
    """Only what a sonar whose highest beam points `top_beam_deg` (below level) sees."""
    v = pts - org
    el = np.degrees(np.arctan2(v[:, 2], np.hypot(v[:, 0], v[:, 1])))
    keep = el <= top_beam_deg
    return pts[keep], org[keep]


def test_a_top_above_the_highest_beam_takes_its_height_from_the_length():
    # a 12 m long, 4 m high hull seen from 2.5 m up with the beams no higher than -2 deg:
    # nothing above ~2.2 m is seen
    pts, org = _below_top_beam(*_scene([((0, 0, 2.0), (12, 3, 4.0))], altitude=2.5), -2.0)
    seen = pts[pts[:, 2] > 0.3]
    assert seen[:, 2].max() < 2.6
    det = Detector.from_config(DetectConfig())(pts, origins=org)
    assert det.confidence["top_seen"] == 0.0
    assert 3.3 < det.size[2] < 4.6, det  # 0.33 x ~12 m, not the seen ~2.3 m
    off = Detector.from_config(DetectConfig(censored_height_ratio=0.0))(pts, origins=org)
    assert off.size[2] < 2.8 and off.confidence["top_seen"] == 1.0  # the seen top, as before
    assert det.center[2] > off.center[2] + 0.5  # the box grows upwards from the seabed


def test_a_top_below_the_highest_beam_keeps_its_seen_height():
    # a low 1.2 m box seen from 4 m up with beams up to level: its top is seen
    pts, org = _below_top_beam(*_scene([((0, 0, 0.6), (10, 3, 1.2))], altitude=4.0), 0.0)
    det = Detector.from_config(DetectConfig())(pts, origins=org)
    assert det.confidence["top_seen"] == 1.0
    assert 1.0 < det.size[2] < 1.6, det


def test_censoring_helpers():
    org = np.zeros((4, 3))
    all_pts = np.array([[10.0, 0, 0], [20.0, 0, 0], [10.0, 0, -1], [5.0, 0, -2]])
    near_ceiling = np.array([[10.0, 0, -0.1], [10.0, 0, -3]])
    assert top_censored(near_ceiling, org[:2], all_pts, org, band=0.3, share=0.5)
    assert not top_censored(near_ceiling, org[:2], all_pts, org, band=0.3, share=0.6)
    assert censored_height(2.0, 12.0, ratio=0.33) == 0.33 * 12.0
    assert censored_height(5.0, 12.0, ratio=0.33) == 5.0
