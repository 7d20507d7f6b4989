"""A censored top's height on a flat top (`detect.censored_flat_ratio`)."""

from __future__ import annotations

import numpy as np
from test_target_more import _below_top_beam, _scene

from hfrecon.config import DetectConfig
from hfrecon.target_detect.detector import Detector
from hfrecon.target_detect.height import censored_ratio


def _cloud(rng, parts):
    """Points (M, 3) uniform in boxes (centre, extents) of the box frame."""
    out = [rng.uniform(np.subtract(c, np.divide(e, 2)), np.add(c, np.divide(e, 2)), (n, 3))
           for c, e, n in parts]  # fmt: skip
    return np.concatenate(out)


def test_censored_ratio_takes_the_flat_ratio_on_a_flat_top_only():
    rng = np.random.default_rng(0)
    deck = _cloud(rng, [((0, 0, 1.0), (12, 3, 2.0), 6000)])  # a hull: the top spreads across
    body = ((0, 0, 0.3), (12, 6, 0.6), 4000)
    spine = _cloud(rng, [body, ((0, 0.2, 1.2), (12, 0.2, 1.2), 3000)])  # a ridge: the spine
    assert censored_ratio(deck, 0.33, 0.27) == 0.27
    assert censored_ratio(spine, 0.33, 0.27) == 0.33
    assert censored_ratio(deck, 0.33, 0.0) == 0.33  # 0: off, one ratio for all


def test_a_censored_flat_top_takes_its_own_ratio():
    # a 12 m long, 2 m high hull seen from 2.5 m up, beams no higher than -2 deg: its deck is
    # seen (a flat top) up to the highest beam's reach, so the top counts as censored
    pts, org = _below_top_beam(*_scene([((0, 0, 1.0), (12, 3, 2.0))], altitude=2.5), -2.0)
    one = Detector.from_config(DetectConfig())(pts, origins=org)
    flat = Detector.from_config(DetectConfig(censored_flat_ratio=0.25))(pts, origins=org)
    assert one.confidence["top_seen"] == 0.0 and flat.confidence["top_seen"] == 0.0
    length = flat.size[0] - 2 * DetectConfig().margin
    height = flat.size[2] - 2 * DetectConfig().margin
    assert abs(height - 0.25 * length) < 0.05, flat  # 0.25 x length, not 0.33 x
    assert one.size[2] > flat.size[2] + 0.6
    assert one.size[:2] == flat.size[:2]  # the footprint is the same box's
