"""The prior's applicability gate (hfrecon.prior.gate): the score, the calibrated range, the
decision per prior run, its wiring into the pipeline and the shipped weights' calibration."""

import numpy as np
import pytest
from pipeline_fakes import FakeHilbert, FakePrior, side_pass
from tiny_scene import TINY_SCENE

from hfrecon.config import load_config
from hfrecon.errors import CheckpointError
from hfrecon.geometry import TargetFrame
from hfrecon.pipeline import ReconPipeline
from hfrecon.prior.calibration import OccupancyCalibration
from hfrecon.prior.gate import (
    GATE_FORMAT,
    QUANTILES,
    GateRange,
    PriorGate,
    decision_line,
    gate_range,
    trimmed_mean,
)

SMALL = [
    *TINY_SCENE,
    "meshing.min_component_faces=0",
    'fusion.experts=["hilbert", "prior"]',
    "fusion.rule=poe_x_prior",
    "meshing.ridge=false",  # the fused grid itself is compared below, not its ridge
    # the fake card's range: weight 0 at its 0.01 quantile (0.5), weight 1 at its 0.05 (1.0)
    "prior.gate_full_quantile=0.05",
    "prior.gate_zero_margin=0.0",
    # the fake map is untempered: the fusion reads it as written (the default reads the Hilbert
    # map at weight hilbert.temperature = 4, tests/test_expert_calibration.py)
    "fusion.hilbert_weight=1",
]


def _card(full=1.0, zero=0.5) -> dict:
    qs = {f"{q:g}": zero + (full - zero) * i / 4 for i, q in enumerate(QUANTILES)}
    qs["0.01"], qs["0.05"] = zero, full
    return {"gate": {"format": GATE_FORMAT, "quantiles": qs, "views": 40}}


def test_trimmed_mean_ignores_the_tails():
    v = np.r_[np.zeros(18), -1000.0, 1000.0]
    assert trimmed_mean(v, 0.1) == 0.0
    assert trimmed_mean(v, 0.0) == pytest.approx(0.0)
    assert trimmed_mean(np.r_[1.0, 2.0, 3.0, -50.0], 0.25) == 1.5


def test_range_weight_is_one_above_zero_below_linear_between():
    r = GateRange(zero=-1.0, full=1.0, quantiles={}, views=10)
    assert r.weight(1.5) == 1.0 and r.weight(1.0) == 1.0
    assert r.weight(-1.0) == 0.0 and r.weight(-7.0) == 0.0
    assert r.weight(0.0) == pytest.approx(0.5)
    assert r.weight(0.5) == pytest.approx(0.75)


def test_range_from_the_card_and_bad_cards():
    r = gate_range(_card()["gate"], full_quantile=0.05, zero_quantile=0.01, zero_margin=0.25)
    assert (r.zero, r.full, r.views) == (0.25, 1.0, 40)
    with pytest.raises(CheckpointError, match="unusable"):
        gate_range({"format": "x"}, full_quantile=0.05, zero_quantile=0.01, zero_margin=1.0)
    with pytest.raises(CheckpointError, match="unusable"):
        gate_range(_card()["gate"], full_quantile=0.07, zero_quantile=0.01, zero_margin=1.0)
    with pytest.raises(CheckpointError, match="empty"):
        gate_range(_card(0.5, 1.0)["gate"], full_quantile=0.05, zero_quantile=0.01, zero_margin=0)


class GatedPrior(FakePrior):
    """FakePrior with the exact-density part of the ShapePrior contract: every point's model
    log-density is `value` nats above the calibration level (0.0)."""

    def __init__(self, values, card=None):
        super().__init__()
        self.values = list(values)  # one per encode (per prior run)
        self.card = _card() if card is None else card
        self.scored = []

    def log_density(self, latent, points, target):
        self.scored.append(len(points))
        v = self.values[min(self.encodes, len(self.values)) - 1]
        return np.full(len(points), v) - self.log_scale(target)

    def log_scale(self, target):
        return 3.0 * np.log(float(target.size[0]) * 0.2)

    def calibration(self, latent):
        return OccupancyCalibration(level=0.0, width=1.0, mass=0.9), np.zeros((16, 3))


def _run(prior, *extra):
    cfg = load_config(overrides=SMALL + list(extra))
    pipe = ReconPipeline.from_config(cfg, hilbert=FakeHilbert(), prior=prior)
    for f in side_pass(8):
        pipe.step(f)
    return pipe, pipe.finish()


@pytest.mark.parametrize(
    "value, decision, weight",
    [(2.0, "used", 1.0), (0.75, "down-weighted", 0.5), (-3.0, "left out", 0.0)],
)
def test_gate_decides_the_prior_weight_per_run(value, decision, weight):
    prior = GatedPrior([value])
    pipe, final = _run(prior)
    assert pipe.prior_state is not None
    assert pipe.prior_state.weight == pytest.approx(weight)
    last = pipe.gate_runs[-1]
    assert last["decision"] == decision and last["score"] == pytest.approx(value)
    assert last["range"] == [0.5, 1.0]
    assert max(prior.scored) <= 256  # prior.gate_points
    assert final.prior_gate is not None and decision in final.prior_gate
    g = final.grids
    assert g is not None and final.grid is not None
    mask = pipe.workspace.target_mask(final.grid)
    if weight == 0.0:  # left out: the fused map is the one without the prior
        _, alone = _run(FakePrior(), 'fusion.experts=["hilbert"]')
        assert alone.grids is not None
        np.testing.assert_array_equal(g["fused"], alone.grids["fused"])
    elif weight == 1.0:
        np.testing.assert_allclose(
            g["fused"][mask], g["hilbert"][mask] * g["prior"][mask], rtol=1e-6
        )
    else:  # tempered: P_g ** w
        want = g["hilbert"][mask] * g["prior"][mask] ** weight
        np.testing.assert_allclose(g["fused"][mask], want, rtol=1e-5)


def test_a_prior_that_stops_explaining_the_cloud_drops_out():
    pipe, _ = _run(GatedPrior([2.0, 2.0, -5.0]), "prior.regrow_fraction=0.5", "output.every=1")
    weights = [r["weight"] for r in pipe.gate_runs]
    assert len(weights) >= 3 and weights[0] == 1.0 and weights[-1] == 0.0
    assert pipe.prior_state is not None and pipe.prior_state.weight == 0.0


def test_gate_off_and_uncalibrated_keep_the_prior():
    pipe, _ = _run(GatedPrior([-9.0]), "prior.gate=false")
    assert pipe.prior_state is not None and pipe.prior_state.weight == 1.0
    assert pipe.gate_runs[-1]["decision"] == "off"
    pipe, _ = _run(GatedPrior([-9.0], card={}))
    assert pipe.prior_state is not None and pipe.prior_state.weight == 1.0
    assert pipe.gate_runs[-1]["decision"] == "uncalibrated"
    pipe, _ = _run(FakePrior())  # no density at all (a prior without log_density)
    assert pipe.gate_runs[-1]["decision"] == "uncalibrated"


def test_decision_line_names_the_number_and_the_range():
    gate = PriorGate(enabled=True, points=16, trim=0.1, encoder_points=64, range_=None)
    assert gate.decide(-2.0, 16).weight == 1.0  # no calibrated range: the prior is kept
    assert gate.decide(-2.0, 16).decision == "uncalibrated"
    line = decision_line(
        {"decision": "left out", "weight": 0.0, "score": -1.5, "range": [0.2, 1.1],
         "train_median": 1.6}
    )  # fmt: skip
    assert "left out" in line and "-1.50" in line and "0.20" in line and "1.10" in line


def test_shipped_weights_carry_a_calibration_of_these_weights():
    import hashlib

    from hfrecon.prior.checkpoint import DEFAULT_WEIGHTS, load_prior_weights

    w = load_prior_weights(DEFAULT_WEIGHTS)
    gate = w["card"]["gate"]
    assert gate["format"] == GATE_FORMAT and gate["views"] >= 100
    q = [gate["quantiles"][f"{v:g}"] for v in QUANTILES]
    assert q == sorted(q)
    sd = w["model"].state_dict()
    h = hashlib.sha256()
    for k in sorted(sd):
        h.update(k.encode())
        h.update(sd[k].detach().cpu().contiguous().numpy().tobytes())
    assert gate["state_sha256"] == h.hexdigest()  # calibrated for exactly these weights
    cfg = load_config()
    r = gate_range(
        gate,
        full_quantile=cfg.prior.gate_full_quantile,
        zero_quantile=cfg.prior.gate_zero_quantile,
        zero_margin=cfg.prior.gate_zero_margin,
    )
    assert r.zero < r.full <= gate["quantiles"]["0.5"]


class DrawPrior:
    """Each encoder draw's points score `values[draw]` nats over the calibration level."""

    def __init__(self, values):
        self.values, self.encodes = list(values), 0

    def encode(self, points, target):
        self.encodes += 1
        return np.zeros(4)

    def log_density(self, latent, points, target):
        return np.full(len(points), self.values[self.encodes - 1])

    def log_scale(self, target):
        return 0.0

    def calibration(self, latent):
        return OccupancyCalibration(level=0.0, width=1.0, mass=0.9), np.zeros((16, 3))


@pytest.mark.parametrize(
    "values, margin, draws, weight",
    [
        ([2.0, 0.2, 0.2], 0.2, 1, 1.0),  # settled above at once: the later draws never run
        ([2.0, 0.2, 0.2], 0.0, 3, 0.6),  # margin 0 (off): the mean of all draws (0.8), as before
        ([1.1, 0.6, 0.6], 0.2, 3, 0.8 / 3 / 0.5),  # within the margin of the range: every draw
        ([1.1, 1.5, 0.0], 0.2, 2, 1.0),  # the mean of two (1.3) is beyond 1.0 + 0.2
        ([-1.0, 5.0, 5.0], 0.2, 1, 0.0),  # settled below (0.5 - 0.2)
        ([0.45, 0.6, 0.6], 0.2, 3, 0.1),  # below the range but within the margin: goes on
    ],
)
def test_gate_draws_stop_once_the_running_mean_is_settled(values, margin, draws, weight):
    rng_ = GateRange(zero=0.5, full=1.0, quantiles={}, views=10)
    gate = PriorGate(enabled=True, points=256, trim=0.0, encoder_points=16, range_=rng_,
                     draws=3, stop_margin=margin)  # fmt: skip
    prior = DrawPrior(values)
    pts = np.random.default_rng(0).normal(size=(100, 3))
    box = TargetFrame(np.eye(4), np.ones(3))
    d = gate(prior, pts, box, np.random.default_rng(1))
    assert d.draws == draws and prior.encodes == draws
    assert d.score == pytest.approx(np.mean(values[:draws]))
    assert d.weight == pytest.approx(weight)
    # the score that other callers compare (the detection's nose/tail) never stops early
    assert gate.mean_score(DrawPrior(values), pts, box, np.random.default_rng(1)) == (
        pytest.approx(np.mean(values))
    )


def test_gate_solver_scores_with_its_own_solver_and_cache():
    """`prior.gate_solver`: the gate's likelihoods and their completion level on that solver,
    on a copy of the prior (the caller's prior, its solvers and its P_g cache untouched); ''
    scores with the prior itself."""
    import copy

    from hfrecon.prior.shape_prior import ShapePrior

    cfg = load_config(overrides=["prior.calibration_samples=64", "prior.gate_points=64"])
    prior = ShapePrior.from_config(cfg.prior)
    rng_ = GateRange(zero=-5.0, full=5.0, quantiles={}, views=10)

    def gate_of(solver: str = "") -> PriorGate:
        return PriorGate(enabled=True, points=64, trim=0.1, encoder_points=64, range_=rng_,
                         draws=2, solver=solver)  # fmt: skip

    box = TargetFrame(np.eye(4), np.array([10.0, 10.0, 3.0]))
    pts = np.random.default_rng(0).normal(size=(300, 3)) * [3.0, 0.5, 0.3]
    assert gate_of().flow(prior) is prior
    fast = gate_of("midpoint:1")
    d = fast(prior, pts, box, np.random.default_rng(1))
    assert prior.solver == cfg.prior.solver and prior.occupancy_solver == cfg.prior.occupancy_solver
    assert len(prior._cal_cache) == 0  # the gate's levels never land in the P_g cache
    same = copy.copy(prior)
    same.solver = same.occupancy_solver = "midpoint:1"
    same._cal_cache = type(prior._cal_cache)()
    ref = gate_of()(same, pts, box, np.random.default_rng(1))
    assert d.score == ref.score and d.draws == ref.draws == 2
    full = gate_of()(prior, pts, box, np.random.default_rng(1))
    assert full.score != d.score  # another solver: another (nearby) score


def _screen_gate():
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "scripts" / "screen_gate.py"
    spec = importlib.util.spec_from_file_location("screen_gate", path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_screen_gate_box_changes_move_the_box_as_named():
    """scripts/screen_gate.py `boxes`: the perturbed boxes of the gate's robustness table."""
    sg = _screen_gate()
    t = TargetFrame.from_pose((1.0, 2.0, 3.0), (0.0, 0.0, 90.0), (10.0, 4.0, 2.0))
    assert sg.perturbed(t, "true") is t
    up = sg.perturbed(t, "top0.6")  # the top 0.6 m higher, the bottom where it was
    bottom = lambda f: f.to_world(np.array([[0.0, 0.0, -f.size[2] / 2]]))[0]  # noqa: E731
    top = lambda f: f.to_world(np.array([[0.0, 0.0, f.size[2] / 2]]))[0]  # noqa: E731
    np.testing.assert_allclose(bottom(up), bottom(t), atol=1e-12)
    np.testing.assert_allclose(top(up) - top(t), [0.0, 0.0, 0.6], atol=1e-12)
    # the box's own y is the world's -x at heading 90 degrees
    moved = sg.perturbed(t, "cy0.3").T_world_target[:3, 3] - t.T_world_target[:3, 3]
    np.testing.assert_allclose(moved, [-0.3, 0.0, 0.0], atol=1e-12)
    moved = sg.perturbed(t, "cx-0.3").T_world_target[:3, 3] - t.T_world_target[:3, 3]
    np.testing.assert_allclose(moved, [0.0, -0.3, 0.0], atol=1e-12)
    turned = sg.perturbed(t, "yaw2")  # about the box's own centre: the centre stays
    np.testing.assert_allclose(turned.T_world_target[:3, 3], t.T_world_target[:3, 3])
    nose = turned.to_world(np.array([[1.0, 0.0, 0.0]]))[0] - turned.T_world_target[:3, 3]
    assert np.degrees(np.arctan2(nose[1], nose[0])) == pytest.approx(92.0)
    with pytest.raises(ValueError):
        sg.perturbed(t, "roll3")
