"""Heading axes of a one-sided view (the footprint's arms) and the prior's choice among them:
the box fitted on each axis, both headings scored, another axis only when the prior is surer;
the better heading kept when the nose/tail stays ambiguous but the prior applies."""

import math

import numpy as np
import pytest
from pipeline_fakes import fake_gate
from target_fakes import shaped_detection

from hfrecon.config import DetectConfig
from hfrecon.prior.calibration import OccupancyCalibration
from hfrecon.target_detect.detector import Detector
from hfrecon.target_detect.fit import min_area_rect_yaw
from hfrecon.target_detect.frame import search, shifted
from hfrecon.target_detect.heading import axis_gap_deg, line_axes
from hfrecon.target_detect.nose_tail import resolve


def _planform(yaw_deg, seed=0):
    """xy points of a high-wing aircraft's planform seen from above: a short fuselage (8 x 1 m)
    along `yaw_deg`, a long straight wing (11 x 1.5 m) across it, a tailplane (3.5 x 1 m)."""
    rng = np.random.default_rng(seed)
    arms = [((0.0, 0.0), (8.0, 1.0), 4000), ((0.8, 0.0), (1.5, 11.0), 5000),
            ((-3.4, 0.0), (1.0, 3.5), 1200)]  # fmt: skip
    pts = np.concatenate([rng.uniform(np.subtract(c, np.divide(e, 2)), np.add(c, np.divide(e, 2)),
                                      (n, 2)) for c, e, n in arms])  # fmt: skip
    a = math.radians(yaw_deg)
    R = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    return pts @ R.T


def test_line_axes_find_fuselage_and_wing_where_the_rectangle_turns_diagonal():
    xy = _planform(20.0)
    axes = line_axes(xy, bin_m=0.25, top=2)
    assert len(axes) == 2
    gaps = sorted(min(axis_gap_deg(a, math.radians(t)) for a in axes) for t in (20.0, 110.0))
    assert gaps[1] < 3.0, [math.degrees(a) for a in axes]  # both arms, within 3 deg
    rect, _ = min_area_rect_yaw(xy)  # the old heading: off both arms on this planform
    assert min(axis_gap_deg(rect, math.radians(t)) for t in (20.0, 110.0)) > 10.0
    one = line_axes(np.c_[np.linspace(0, 12, 500), np.zeros(500)], bin_m=0.25, top=2)
    assert len(one) >= 1 and axis_gap_deg(one[0], 0.0) < 1.0  # a single line: its direction


class AxisPrior:
    """Explains the points `good` nats/point above its level when the frame's x axis points along
    +x world (within 10 deg), `mid` when it lies along -x world, `bad` otherwise."""

    def __init__(self, good, mid, bad):
        self.good, self.mid, self.bad = good, mid, bad

    def encode(self, points, target):
        return np.array([float(target.T_world_target[0, 0])])

    def calibration(self, latent):
        return OccupancyCalibration(level=0.0, width=1.0, mass=0.9), np.zeros((16, 3))

    def log_scale(self, target):
        return 0.0

    def log_density(self, latent, points, target):
        c = latent[0]
        v = self.good if c > 0.98 else self.mid if c < -0.98 else self.bad
        return np.full(len(points), v)


def test_the_prior_chooses_the_heading_axis_only_when_surer():
    wing_first = shaped_detection(90.0)  # the footprint's first axis is the wing
    fuselage = shaped_detection(180.0)  # the second: the fuselage, nose at -x
    nt = resolve(wing_first, AxisPrior(1.6, 1.5, 0.3), fake_gate(), margin=0.2, others=[fuselage])
    assert nt.axis == 1 and nt.flipped and nt.axis_scores[1] > nt.axis_scores[0] + 1.0
    # the other axis no better by the margin: the first axis stays
    nt = resolve(wing_first, AxisPrior(0.5, 0.45, 0.4), fake_gate(), margin=0.2, others=[fuselage])
    assert nt.axis == 0
    # the prior explains neither: first axis, heading as found
    nt = resolve(wing_first, AxisPrior(1.6, 1.5, 0.3), fake_gate(2.0, 3.0), margin=0.2,
                 others=[fuselage])  # fmt: skip
    assert nt.axis == 0 and not nt.flipped and nt.verdict == "ambiguous"


def test_the_taper_chooses_the_axis_when_the_prior_cannot():
    wing_first = shaped_detection(90.0)  # the wing: no taper along it
    fuselage = shaped_detection(180.0, "-x")  # the fin at its -x end: nose at world -x
    prior = AxisPrior(1.5, 1.45, 1.4)  # the axes' best scores 1.4 / 1.5: within the margin
    nt = resolve(wing_first, prior, fake_gate(), margin=0.2, others=[fuselage])
    assert nt.axis == 1 and "taper's (the prior cannot choose) axis" in nt.reason
    # the likelihood gain (0.05) is below the margin, the weights equal: the taper's heading
    assert nt.verdict == "ambiguous" and not nt.flipped and nt.axis_cues[1] > 0.05
    # a clearly better first axis by the prior: kept, whatever the taper
    nt = resolve(wing_first, AxisPrior(1.0, 0.9, 1.5), fake_gate(), margin=0.2, others=[fuselage])
    assert nt.axis == 0


def test_resolved_needs_the_taper_to_single_out_the_axis_too():
    # both axes taper alike (fins at one end of each), the prior takes the second by far and its
    # nose agrees with that axis's taper: still ambiguous, the taper does not back the axis
    wing_first = shaped_detection(90.0, "-x")
    fuselage = shaped_detection(180.0, "+x")  # the fin at world -x: nose at world +x (turned)
    nt = resolve(wing_first, AxisPrior(1.6, 1.0, 0.3), fake_gate(), margin=0.2, others=[fuselage])
    assert nt.axis == 1 and nt.flipped and nt.verdict == "ambiguous"
    assert "agree, but not on the axis" in nt.reason
    # the first axis without a taper: the second's taper singles it out, resolved
    nt = resolve(shaped_detection(90.0), AxisPrior(1.6, 1.0, 0.3), fake_gate(), margin=0.2,
                 others=[fuselage])  # fmt: skip
    assert nt.axis == 1 and nt.flipped and nt.verdict == "resolved"


def test_ambiguous_nose_keeps_the_heading_the_prior_explains_better():
    nt = resolve(shaped_detection(170.0), AxisPrior(1.5, 1.4, 0.0), fake_gate(), margin=0.2)
    assert nt.verdict == "ambiguous" and nt.flipped and "kept the turned" in nt.reason
    nt = resolve(shaped_detection(10.0), AxisPrior(1.5, 1.4, 0.0), fake_gate(), margin=0.2)
    assert nt.verdict == "ambiguous" and not nt.flipped


def test_one_sided_detection_uses_a_given_heading_axis():
    # a box seen from one side (y > 0 only), long along x: the footprint gives x; heading=
    # forces another axis, and the box is fitted along it
    rng = np.random.default_rng(1)
    bed = np.c_[rng.uniform(-15, 15, (20000, 2)), rng.normal(0, 0.02, 20000)]
    top = np.c_[rng.uniform(-5, 5, 6000), rng.uniform(-1, 1, 6000), np.full(6000, 2.0)]
    side = np.c_[rng.uniform(-5, 5, 6000), np.full(6000, 1.0), rng.uniform(0.3, 2.0, 6000)]
    pts = np.concatenate([bed, top, side])
    org = np.tile([0.0, 12.0, 4.0], (len(pts), 1))
    fit = Detector.from_config(DetectConfig())
    det = fit(pts, origins=org)
    assert det.axes_deg and axis_gap_deg(math.radians(det.axes_deg[0]), 0.0) < 2.0
    assert axis_gap_deg(math.radians(det.rpy_deg[2]), 0.0) < 2.0 and det.size[0] > 9.0
    turned = fit(pts, origins=org, heading=math.radians(90.0))
    assert axis_gap_deg(math.radians(turned.rpy_deg[2]), math.radians(90.0)) < 1e-6
    assert turned.size[1] > 9.0  # the long side is now across the heading


def test_the_frame_moves_only_when_the_gate_score_rises_by_the_margin():
    det = shaped_detection(0.0)  # a 10 m box; its cluster spans y -1..1, z 0.3..2
    moved = shifted(det, 0.5, -0.2, 0.05)
    assert moved.center[1] == pytest.approx(0.5, abs=1e-6) and moved.size[0] == det.size[0]
    # the width holds the cluster and its mirror image about the moved plane (y = 0.5)
    assert moved.size[1] == pytest.approx(2 * (1.5 + 0.05), abs=0.05)
    assert moved.center[2] - moved.size[2] / 2 == pytest.approx(-0.7, abs=1e-6)  # buried
    up = shifted(det, 0.0, 2.0, 0.05)  # slid up: its bottom still holds the cluster's
    assert up.center[2] - up.size[2] / 2 <= 0.3 + 1e-3

    def score(d):  # the prior explains the box best with its plane at y = +1 m
        return 1.0 - abs(d.center[1] - 1.0) - 0.01 * abs(d.center[2] - det.center[2])

    best, fs = search(det, score, step=0.05, margin=0.1, fit_margin=0.05, start=score(det))
    assert fs.dy == pytest.approx(1.0) and fs.dz == 0.0 and best.center[1] == pytest.approx(1.0)
    assert fs.tried == 6 and "plane +1.00 m" in fs.note()
    # a gain below the margin: the frame stays
    best, fs = search(det, score, step=0.05, margin=2.0, fit_margin=0.05, start=score(det))
    assert best is det and fs.dy == 0.0 and "frame kept" in fs.note()
