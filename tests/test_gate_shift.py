"""`prior.gate_shift` (issue 17, boxgate): the gate's score as the minimum over the given box and
the box moved +-shift m along its own y; off (0) the decision is the given box's."""

import numpy as np
import pytest

from hfrecon.config import load_config
from hfrecon.geometry import TargetFrame, make_T, rpy_matrix
from hfrecon.prior.calibration import OccupancyCalibration
from hfrecon.prior.gate import GateRange, PriorGate, lateral


class OffsetPrior:
    """Scores the points by where the box's centre lies along the box's own y: `values[k]` for
    a centre k (rounded to 0.1 m) off the reference box's, 0 nats elsewhere."""

    def __init__(self, reference: TargetFrame, values: dict[float, float]):
        self.reference, self.values, self.frames = reference, values, []

    def _offset(self, target: TargetFrame) -> float:
        T0, T = self.reference.T_world_target, target.T_world_target
        return round(float((T[:3, 3] - T0[:3, 3]) @ T0[:3, 1]), 1)

    def encode(self, points, target):
        self.frames.append(self._offset(target))
        return np.zeros(4)

    def log_density(self, latent, points, target):
        return np.full(len(points), self.values.get(self._offset(target), 0.0))

    def log_scale(self, target):
        return 0.0

    def calibration(self, latent):
        return OccupancyCalibration(level=0.0, width=1.0, mass=0.9), np.zeros((16, 3))


BOX = TargetFrame(make_T(rpy_matrix((0.0, 0.0, 30.0)), (5.0, -2.0, 1.0)), np.array([10.0, 2, 2]))
RANGE = GateRange(zero=0.5, full=1.0, quantiles={}, views=10)
PTS = np.random.default_rng(0).normal(size=(100, 3))


def _gate(shift: float) -> PriorGate:
    return PriorGate(enabled=True, points=256, trim=0.0, encoder_points=200, range_=RANGE,
                     draws=1, shift=shift)  # fmt: skip


def test_lateral_moves_the_centre_along_the_box_y_only():
    t = lateral(BOX, 0.3)
    R = BOX.T_world_target[:3, :3]
    np.testing.assert_allclose(t.T_world_target[:3, :3], R)
    np.testing.assert_allclose(t.T_world_target[:3, 3] - BOX.T_world_target[:3, 3], 0.3 * R[:, 1])
    np.testing.assert_array_equal(t.size, BOX.size)


@pytest.mark.parametrize(
    "values, score, frames",
    [
        ({0.0: 2.0, 0.3: 1.5, -0.3: 0.7}, 0.7, [0.0, 0.3, -0.3]),  # the lowest frame decides
        ({0.0: 0.7, 0.3: 2.0, -0.3: 2.0}, 0.7, [0.0, 0.3, -0.3]),  # the given box is the lowest
        ({0.0: 0.2, 0.3: 2.0, -0.3: 2.0}, 0.2, [0.0]),  # weight 0 at the given box: no shifts run
    ],
)
def test_shift_takes_the_lowest_score_of_the_box_and_its_lateral_moves(values, score, frames):
    prior = OffsetPrior(BOX, values)
    d = _gate(0.3)(prior, PTS, BOX, np.random.default_rng(1))
    assert prior.frames == frames
    assert d.score == pytest.approx(score)
    assert d.weight == pytest.approx(RANGE.weight(score))
    if len(frames) > 1:
        assert d.box_scores == pytest.approx({"0": values[0.0], "+0.3": values[0.3],
                                              "-0.3": values[-0.3]})  # fmt: skip
        assert d.as_dict()["box_scores"] == d.box_scores
    else:
        assert d.box_scores is None and "box_scores" not in d.as_dict()


def test_shift_off_is_the_given_box_alone():
    prior = OffsetPrior(BOX, {0.0: 2.0, -0.3: 0.0})
    d = _gate(0.0)(prior, PTS, BOX, np.random.default_rng(1))
    assert prior.frames == [0.0] and d.weight == 1.0 and d.box_scores is None
    assert "box_scores" not in d.as_dict()


def test_gate_shift_comes_from_the_config_and_is_off_by_default():
    assert load_config().prior.gate_shift == 0.0
    cfg = load_config(overrides=["prior.gate_shift=0.3"])
    assert PriorGate.from_config(cfg.prior, None).shift == 0.3


@pytest.mark.parametrize("share, moved", [(0.02, 0.2), (0.05, 0.3)])  # BOX is 10 m long
def test_shift_share_caps_the_shift_at_a_share_of_the_box_length(share, moved):
    prior = OffsetPrior(BOX, {0.0: 2.0, 0.2: 1.8, -0.2: 0.9, 0.3: 0.6, -0.3: 0.6})
    g = PriorGate(enabled=True, points=256, trim=0.0, encoder_points=200, range_=RANGE,
                  draws=1, shift=0.3, shift_share=share)  # fmt: skip
    d = g(prior, PTS, BOX, np.random.default_rng(1))
    assert prior.frames == [0.0, moved, -moved]
    assert d.score == pytest.approx(0.9 if moved == 0.2 else 0.6)
    assert set(d.box_scores or {}) == {"0", f"{moved:+g}", f"{-moved:+g}"}


def test_gate_shift_share_comes_from_the_config_and_is_off_by_default():
    assert load_config().prior.gate_shift_share is None
    cfg = load_config(overrides=["prior.gate_shift=0.3", "prior.gate_shift_share=0.025"])
    g = PriorGate.from_config(cfg.prior, None)
    assert g.shift_share == 0.025 and g.shift_for(BOX) == pytest.approx(0.25)
