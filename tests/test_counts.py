"""The count expert (issue 16): hit counts per lattice cell, their mirror images, P_c, the
counts_x_fused rule and the pipeline wiring."""

import dataclasses
import json
from typing import Any

import numpy as np
import pytest
from pipeline_fakes import FakeHilbert, FakePrior, side_pass
from tiny_scene import TINY_SCENE

from hfrecon.config import load_config
from hfrecon.counts import HitCountGrid
from hfrecon.errors import ConfigError
from hfrecon.fusion import count_expert, counts_x_fused, fuse, poe_x_prior
from hfrecon.pipeline import ReconPipeline
from hfrecon.types import GridSpec


def _grid(reflection=None):
    # cells of 0.1 m from (0, 0, 0): cell (i, j, k) spans [0.1 i, 0.1 (i + 1))
    return HitCountGrid(lower=np.zeros(3), resolution=0.1, shape=(4, 3, 2), reflection=reflection)


def test_hits_land_in_known_cells_and_outside_ones_are_dropped():
    g = _grid()
    g.add(np.array([[0.01, 0.02, 0.03], [0.05, 0.09, 0.0], [0.35, 0.25, 0.15]]))
    g.add(np.array([[0.31, 0.21, 0.11], [-0.01, 0.0, 0.0], [0.4, 0.0, 0.0], [0.0, 0.0, 0.2]]))
    g.add(np.zeros((0, 3)))
    want = np.zeros((4, 3, 2))
    want[0, 0, 0] = 2
    want[3, 2, 1] = 2
    spec = GridSpec(np.full(3, 0.05), 0.1, (4, 3, 2))  # the whole lattice (origin = 1st centre)
    np.testing.assert_array_equal(g.counts(spec), want)
    assert g.total == 4


def test_counts_over_a_sub_grid_and_a_grid_reaching_past_the_lattice():
    g = _grid()
    g.add(np.array([[0.15, 0.15, 0.05], [0.25, 0.05, 0.15], [0.25, 0.05, 0.15]]))
    sub = g.counts(GridSpec(np.array([0.15, 0.05, 0.05]), 0.1, (2, 2, 2)))  # cells 1..2, 0..1
    want = np.zeros((2, 2, 2))
    want[0, 1, 0] = 1  # cell (1, 1, 0)
    want[1, 0, 1] = 2  # cell (2, 0, 1)
    np.testing.assert_array_equal(sub, want)
    # one cell below the lattice on every axis: everything shifts by one, the rim is 0
    big = g.counts(GridSpec(np.full(3, -0.05), 0.1, (6, 5, 4)))
    assert big[2, 2, 1] == 1 and big[3, 1, 2] == 2 and big.sum() == 3


def test_mirrored_hits_are_counted_at_their_reflection():
    # reflection across the plane x = 0.2: x -> 0.4 - x
    R = np.eye(4)
    R[0, 0], R[0, 3] = -1.0, 0.4
    g = _grid(R)
    g.add(np.array([[0.05, 0.15, 0.05]]))  # cell (0, 1, 0), mirror image x = 0.35: cell (3, 1, 0)
    c = g.counts(GridSpec(np.full(3, 0.05), 0.1, (4, 3, 2)))
    assert c[0, 1, 0] == 1 and c[3, 1, 0] == 1 and c.sum() == 2


def test_count_expert_values():
    p = count_expert(np.array([0.0, 3.0, 6.0]), 3.0)
    np.testing.assert_allclose(p, [0.0, 1 - np.exp(-1), 1 - np.exp(-2)], rtol=1e-6)
    assert p.dtype == np.float32
    np.testing.assert_allclose(count_expert(np.array([2.0]), 2.0), [1 - np.exp(-1)], rtol=1e-6)
    for bad in (0.0, -1.0):
        with pytest.raises(ConfigError, match="count_scale"):
            count_expert(np.ones(2), bad)


def test_counts_x_fused_is_poe_x_prior_without_counts_and_adds_log_odds_with():
    h = np.array([0.9, 0.6, 0.3, 0.8])
    m = np.array([0.5, 0.7, 0.5, 0.5])
    g = np.array([0.9, 0.8, 0.5, 0.2])
    base = {"hilbert": h, "mirror": m, "prior": g}
    np.testing.assert_array_equal(counts_x_fused(base), poe_x_prior(base))
    # a count expert at 0.5 carries no information
    np.testing.assert_allclose(
        counts_x_fused(base | {"counts": np.full(4, 0.5)}), poe_x_prior(base)
    )
    # known values: hilbert 0.8 with P_c 0.9 -> odds 4 * 9 = 36 -> 36 / 37
    one = counts_x_fused({"hilbert": np.array([0.8]), "counts": np.array([0.9])})
    np.testing.assert_allclose(one, [36 / 37], rtol=1e-9)
    c = count_expert(np.array([6.0, 0.0, 0.0, 1.0]), 3.0)
    out = counts_x_fused(base | {"counts": c})
    f = poe_x_prior(base)
    assert out[0] > f[0] and out[3] < f[3]  # many hits raise, one hit in three lowers
    # no hit: P_c is clipped at 1e-3 (odds 1/999), and the fused map's order survives
    np.testing.assert_allclose(out[1:3], 1 / (1 + 999 * (1 - f[1:3]) / f[1:3]), rtol=1e-9)
    assert out[1] > out[2] and out[1] < 0.5
    np.testing.assert_allclose(counts_x_fused({"counts": np.array([0.4])}), [0.4])


def test_fuse_with_counts_keeps_the_hilbert_map_outside_the_box():
    shape = (3, 1, 1)
    grids = {"hilbert": np.full(shape, 0.7, np.float32), "counts": np.full(shape, 0.9, np.float32)}
    mask = np.array([True, False, True]).reshape(shape)
    out = fuse(grids, mask, counts_x_fused, ["hilbert", "counts"], prior_weight=1.0)
    assert out[1, 0, 0] == pytest.approx(0.7)
    assert out[0, 0, 0] == pytest.approx(1 / (1 + (0.3 / 0.7) * (0.1 / 0.9)), rel=1e-6)


SMALL = [
    *TINY_SCENE,
    "meshing.min_component_faces=0",
    # the fused grid checked against the rule on the grids as written: the seed's readout and
    # the fusion's weights 1 (the default reads at T = 4 and weights 4, test_expert_calibration)
    "hilbert.temperature=1",
    "fusion.hilbert_weight=1",
    "fusion.mirror_weight=1",
]


def _run(*extra, frames=4):
    cfg = load_config(overrides=SMALL + list(extra))
    hilbert: Any = FakeHilbert()  # a stand-in, not the OccupancyMap protocol's exact names
    pipe = ReconPipeline.from_config(cfg, hilbert=hilbert, prior=FakePrior())
    data = side_pass(frames)
    for f in data:
        pipe.step(f)
    final = pipe.finish()
    assert final.grids is not None and final.grid is not None
    return pipe, final.grids, final.grid, data


def test_pipeline_with_counts_listed_counts_the_cropped_hits_and_their_mirror_images():
    pipe, grids, spec, data = _run(
        'fusion.experts=["hilbert", "prior", "counts"]',
        "fusion.count_scale=2.0",
        "fusion.rule=poe_x_prior",
        "meshing.ridge=false",
    )
    # the same hits counted independently: cropped like the pipeline, mirrored across y = 0
    pts = np.concatenate([f.points_world() for f in data])
    r = np.linalg.norm(np.concatenate([f.points for f in data]), axis=1)
    pts = pts[(r >= 0.5) & (r <= 40.0)]
    pts = pts[pipe.workspace.inside(pts)]
    both = np.concatenate([pts, pts * [1.0, -1.0, 1.0]])
    idx = np.floor((both - spec.lower) / spec.resolution).astype(int)
    ok = np.all((idx >= 0) & (idx < spec.shape), axis=1)
    want = np.zeros(spec.shape)
    np.add.at(want, tuple(idx[ok].T), 1)
    assert want.sum() > 1000
    np.testing.assert_allclose(grids["counts"], 1 - np.exp(-want / 2.0), rtol=1e-6)
    mask = pipe.workspace.target_mask(spec)
    # the default rule takes the counts as one more observation expert (PoE, then x P_g)
    g = {k: grids[k][mask] for k in ("hilbert", "prior", "counts")}
    np.testing.assert_allclose(grids["fused"][mask], poe_x_prior(g), rtol=1e-5, atol=1e-7)


def test_counts_x_fused_in_the_pipeline_and_counts_only_when_listed():
    pipe, g, spec, _ = _run(
        'fusion.experts=["hilbert", "prior", "mirror", "counts"]',
        "fusion.rule=counts_x_fused",
        "fusion.count_floor=0",
        "meshing.ridge=false",
        "fusion.tie_break_cells=0",  # the rule's own numbers (the tie-break: test_fusion_tie_break)
        "fusion.mirror_weight_unseen=1",  # ...at the plain mirror weight (counts_x_fused's own)
        "fusion.free_pass_temper=1",  # ...and the others untempered (test_fusion_free_temper)
    )
    mask = pipe.workspace.target_mask(spec)
    others = {k: g[k][mask] for k in ("hilbert", "prior", "mirror")}
    want = counts_x_fused(others | {"counts": g["counts"][mask]})
    np.testing.assert_allclose(g["fused"][mask], want, rtol=1e-5)
    plain, plain_grids, _, _ = _run('fusion.experts=["hilbert", "prior", "mirror"]')
    assert "counts" not in plain_grids and plain.hit_counts is None and pipe.hit_counts is not None


def test_memory_estimate_counts_the_count_grids_only_when_listed():
    import math

    from hfrecon.geometry import TargetFrame
    from hfrecon.workspace import COUNT_CELL_BYTES, Workspace, check_memory

    cfg = load_config(overrides=SMALL + ['fusion.experts=["hilbert", "prior", "mirror"]'])
    ws = Workspace.from_config(
        TargetFrame.from_pose((0, 0, 0), (0, 0, 0), (2, 2, 2)), cfg.workspace
    )
    plain = check_memory(ws, cfg.fusion, 4.0)
    cfg.fusion.experts = ["hilbert", "counts"]
    more = check_memory(ws, cfg.fusion, 4.0)
    assert more - plain == pytest.approx(math.prod(ws.largest_shape()) * COUNT_CELL_BYTES / 1e9)


def test_evaluate_scores_a_runs_counts_grid(tmp_path):
    from synthetic_truth import band_grid, grid_spec, solid_grid, write_run

    from hfrecon import evaluation as E

    spec = grid_spec()
    grids = {"hilbert": band_grid(spec), "fused": band_grid(spec), "counts": solid_grid(spec)}
    report = E.evaluate_run(write_run(tmp_path / "run", grids)).report
    counts = report["methods"]["counts"]
    assert counts["label"] == "count expert"
    assert counts["surface"]["fscore"] > 0.99  # the solid box is the truth's surface
    assert list(report["methods"])[:3] == ["hilbert", "counts", "fused"]


def test_count_floor_bounds_what_a_cell_without_hits_costs():
    from hfrecon.fusion import counts_x_fused, counts_x_fused_floor, make_rule

    c = np.array([0.0, 0.0, 0.28, 0.9])
    f = np.array([0.8, 0.3, 0.8, 0.8])
    experts = {"counts": c, "hilbert": f}
    logit = lambda p: np.log(p / (1 - p))  # noqa: E731
    want = 1 / (1 + np.exp(-(logit(np.maximum(c, 0.35)) + logit(f))))
    np.testing.assert_allclose(counts_x_fused_floor(experts, count_floor=0.35), want)
    # 0.5: the counts only add, so a cell without hits keeps the other experts' value
    np.testing.assert_allclose(counts_x_fused_floor(experts, count_floor=0.5)[:2], f[:2])
    # no floor: the registry's rule, and make_rule hands that very function back
    np.testing.assert_array_equal(
        counts_x_fused_floor(experts, count_floor=0.0), counts_x_fused(experts)
    )
    assert make_rule("counts_x_fused", count_floor=0.0) is counts_x_fused
    np.testing.assert_allclose(make_rule("counts_x_fused", count_floor=0.35)(experts), want)


def test_count_floor_is_configured_and_checked():
    from hfrecon.errors import ConfigError

    assert load_config(overrides=["fusion.count_floor=0.35"]).fusion.count_floor == 0.35
    with pytest.raises(ConfigError, match="count_floor"):
        load_config(overrides=["fusion.count_floor=0.6"])


def test_the_pipeline_fuses_the_prior_with_the_prior_states_weight():
    pipe, grids, spec, _ = _run(
        'fusion.experts=["hilbert", "prior", "mirror"]', "meshing.ridge=false"
    )
    assert pipe.prior_state is not None and pipe.prior_state.weight == 1.0  # the gate's
    mask = pipe.workspace.target_mask(spec)
    names = ["hilbert", "prior", "mirror"]
    full = fuse(grids, mask, pipe.rule, names, prior_weight=1.0)
    np.testing.assert_array_equal(grids["fused"], full)
    # what issue 17's gate sets on a target the prior does not fit
    pipe.prior_state = dataclasses.replace(pipe.prior_state, weight=0.0)
    pipe._outputs = None
    out = pipe.finish().grids
    assert out is not None
    # at the gate's weight 0: the prior left out, and the rule's values without it (the unseen
    # mirror weight `fusion.mirror_weight_unseen_unexplained`, the count floor's)
    without = fuse(grids, mask, pipe.rule, ["hilbert", "mirror"], prior_weight=0.0)
    np.testing.assert_array_equal(out["fused"], without)
    assert not np.array_equal(without, full)


def test_the_count_floor_follows_the_prior_weight_where_the_gate_leaves_the_prior_out():
    from types import SimpleNamespace

    from hfrecon.fusion import PriorWeightedFloor, counts_x_fused_floor, make_rule, rule_from_config

    rng = np.random.default_rng(5)
    grids = {k: rng.random((6, 5, 4)).astype(np.float32) for k in ("hilbert", "prior", "counts")}
    grids["counts"][grids["counts"] < 0.6] = 0.0  # cells without hits
    mask = np.ones((6, 5, 4), bool)
    names = ["hilbert", "prior", "counts"]
    cfg = SimpleNamespace(rule="counts_x_fused", count_floor=0.5, count_floor_unexplained=0.35)
    rule = rule_from_config(cfg)
    assert isinstance(rule, PriorWeightedFloor)
    plain = make_rule("counts_x_fused", count_floor=0.5)
    # a trusted prior: exactly the single-floor rule
    np.testing.assert_array_equal(
        fuse(grids, mask, rule, names, prior_weight=1.0),
        fuse(grids, mask, plain, names, prior_weight=1.0),
    )
    # the prior left out: the unexplained floor, and the prior not fused
    without = {k: v[mask] for k, v in grids.items() if k != "prior"}
    np.testing.assert_allclose(
        fuse(grids, mask, rule, names, prior_weight=0.0)[mask],
        np.clip(counts_x_fused_floor(without, count_floor=0.35), 0, 1).astype(np.float32),
        rtol=1e-6,
    )
    # in between: the floor interpolated by the weight (0.5 -> 0.425)
    np.testing.assert_array_equal(
        fuse(grids, mask, rule, names, prior_weight=0.5),
        fuse(grids, mask, make_rule("counts_x_fused", count_floor=0.425), names, prior_weight=0.5),
    )
    # equal floors: the plain rule, as before
    same = SimpleNamespace(rule="counts_x_fused", count_floor=0.5, count_floor_unexplained=0.5)
    assert not isinstance(rule_from_config(same), PriorWeightedFloor)


def test_experts_without_the_prior_fuse_as_the_gate_leaves_it_out():
    """`fusion.experts` without "prior" (the README's way to leave an aircraft prior out of a
    target known not to be one) fuses as the gate's weight 0 does: the rule's "unexplained" count
    floor and unseen mirror weight (`fusion.*_unexplained`), not the aircraft's."""
    names = ["hilbert", "mirror", "counts"]
    pipe, grids, spec, _ = _run(
        f"fusion.experts={json.dumps(names)}", "meshing.ridge=false", "fusion.tie_break_cells=0"
    )
    mask = pipe.workspace.target_mask(spec)
    free = pipe.hit_counts.free(spec) if pipe.hit_counts is not None else None
    left_out = fuse(grids, mask, pipe.rule, names, prior_weight=0.0, free=free)
    np.testing.assert_array_equal(grids["fused"], left_out)
    aircraft = fuse(grids, mask, pipe.rule, names, prior_weight=1.0, free=free)
    assert not np.array_equal(left_out, aircraft)
