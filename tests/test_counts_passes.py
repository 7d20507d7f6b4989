"""Issue 16, fourth pass: the pass tally (rays through a cell without a return there) and the
count floor it lowers in `counts_x_fused` (`fusion.free_pass_cells`)."""

from functools import partial

import numpy as np
import pytest
from test_counts import _run

from hfrecon.config import load_config
from hfrecon.counts import PassTally, trace_passes
from hfrecon.expert_calibration import inner
from hfrecon.fusion import (
    PriorWeightedFloor,
    counts_x_fused_floor,
    fuse,
    poe,
    rule_from_config,
    takes_free,
)
from hfrecon.types import GridSpec


def _lattice(n=(10, 3, 3)):
    return np.zeros(n, np.float32)


def test_a_ray_passes_every_cell_up_to_stop_short_of_its_hit_once():
    out = _lattice()
    # cells of 0.1 m from (0, 0, 0); the ray along x at y = z = 0.15 from x = -1 to a hit at 0.75
    trace_passes(np.array([-1.0, 0.15, 0.15]), np.array([[0.75, 0.15, 0.15]]), np.zeros(3), 0.1,
                 0.3, out)  # fmt: skip
    want = _lattice()
    want[:5, 1, 1] = 1.0  # x < 0.45: cells 0..4 (the hit's cell 7 and the two before it: not)
    np.testing.assert_array_equal(out, want)
    trace_passes(np.array([-1.0, 0.15, 0.15]), np.array([[0.75, 0.15, 0.15]]), np.zeros(3), 0.1,
                 0.0, out)  # fmt: skip
    want[:8, 1, 1] += 1.0  # no stop: up to the hit's own cell
    np.testing.assert_array_equal(out, want)


def test_rays_shorter_than_stop_or_outside_the_lattice_pass_nothing():
    out = _lattice()
    o = np.array([0.05, 0.15, 0.15])
    trace_passes(o, np.array([[0.25, 0.15, 0.15], [0.05, 5.0, 0.15]]) - [0, 0, 0], np.zeros(3),
                 0.1, 0.3, out)  # fmt: skip
    # the first is 0.2 m long (< stop); the second leaves the lattice at y = 0.3: cells (0, 1..2)
    want = _lattice()
    want[0, 1:3, 1] = 1.0
    np.testing.assert_array_equal(out, want)
    trace_passes(o, np.zeros((0, 3)), np.zeros(3), 0.1, 0.3, out)  # no hits: nothing
    np.testing.assert_array_equal(out, want)


def test_the_tally_does_not_depend_on_the_region_it_is_kept_on():
    rng = np.random.default_rng(3)
    hits = rng.uniform([0.0, 0.0, 0.0], [2.0, 1.0, 1.0], (200, 3))
    origin = np.array([-3.0, 0.4, 2.0])
    big = np.zeros((20, 10, 10), np.float32)
    trace_passes(origin, hits, np.zeros(3), 0.1, 0.2, big)
    small = np.zeros((8, 5, 4), np.float32)  # cells (6..13, 3..7, 2..5) of the big lattice
    trace_passes(origin, hits, np.array([0.6, 0.3, 0.2]), 0.1, 0.2, small)
    np.testing.assert_array_equal(small, big[6:14, 3:8, 2:6])
    assert big.sum() > 500


def test_pass_tally_adds_the_mirror_image_and_its_free_evidence():
    region = GridSpec(np.array([0.05, -0.25, 0.05]), 0.1, (10, 6, 3))  # y in [-0.3, 0.3)
    M = np.diag([1.0, -1.0, 1.0, 1.0])  # across y = 0
    t = PassTally(region, 0.0, M, cells=2.0)
    t.add(np.array([-1.0, 0.15, 0.15]), np.array([[0.35, 0.15, 0.15]]))
    p = t.passes(region)
    assert p[0, 4, 1] == 1.0 and p[0, 1, 1] == 1.0  # the ray's cell (y 0.1..0.2) and its image
    assert p[:4, 4, 1].tolist() == [1.0] * 4 and p[4:, 4, 1].sum() == 0
    assert p.sum() == 8.0
    np.testing.assert_allclose(t.free(region), np.exp(-p / 2.0), rtol=1e-6)
    plain = PassTally(region, 0.0, None, cells=2.0)
    plain.add(np.array([-1.0, 0.15, 0.15]), np.array([[0.35, 0.15, 0.15]]))
    assert plain.passes(region).sum() == 4.0
    with pytest.raises(ValueError):
        PassTally(region, 0.0, None, cells=0.0)


def _experts(n=64, seed=0):
    rng = np.random.default_rng(seed)
    e = {k: rng.uniform(0.0, 1.0, n).astype(np.float32) for k in ("hilbert", "prior", "mirror")}
    hits = rng.integers(0, 4, n)
    e["counts"] = (1 - np.exp(-hits / 1.5)).astype(np.float32)
    return e


def test_free_evidence_lowers_the_count_floor_towards_free_floor():
    e = _experts()
    base = counts_x_fused_floor(e, count_floor=0.5)
    same = counts_x_fused_floor(e | {"free": np.ones(64, np.float32)}, count_floor=0.5,
                                free_floor=0.05)  # fmt: skip
    np.testing.assert_array_equal(same, base)  # no pass: the rule as it was, bit for bit
    low = counts_x_fused_floor(e | {"free": np.zeros(64, np.float32)}, count_floor=0.5,
                               free_floor=0.05)  # fmt: skip
    np.testing.assert_array_equal(low, counts_x_fused_floor(e, count_floor=0.05))
    assert (low <= base + 1e-12).all() and (low < base - 1e-3).any()
    # a floor at or below free_floor is left alone
    np.testing.assert_array_equal(
        counts_x_fused_floor(
            e | {"free": np.zeros(64, np.float32)}, count_floor=0.05, free_floor=0.05
        ),  # fmt: skip
        counts_x_fused_floor(e, count_floor=0.05),
    )


def test_fuse_hands_free_evidence_to_counts_rules_only():
    grids = {k: v.reshape(4, 4, 4) for k, v in _experts().items()}
    mask = np.ones((4, 4, 4), bool)
    free = np.zeros((4, 4, 4), np.float32)
    rule = partial(counts_x_fused_floor, count_floor=0.5, free_floor=0.05)
    names = ["hilbert", "prior", "mirror", "counts"]
    with_free = fuse(grids, mask, rule, names, prior_weight=1.0, free=free)
    without = fuse(grids, mask, rule, names, prior_weight=1.0)
    assert (with_free < without - 1e-3).any()
    assert takes_free(rule) and not takes_free(poe)
    np.testing.assert_array_equal(
        fuse(grids, mask, poe, names, prior_weight=1.0, free=free),
        fuse(grids, mask, poe, names, prior_weight=1.0),
    )


def test_config_on_by_default_off_at_zero_and_the_rule_takes_the_floor():
    cfg = load_config()
    assert cfg.fusion.free_pass_cells == 30.0  # the default since the lead's suite run
    rule = inner(rule_from_config(cfg.fusion)).rule  # the default's SpatialRule (tie-break)
    assert isinstance(rule, PriorWeightedFloor) and rule.free_floor == 0.05
    off = load_config(overrides=["fusion.free_pass_cells=0"])
    rule = inner(rule_from_config(off.fusion)).rule
    assert isinstance(rule, PriorWeightedFloor) and rule.free_floor == 0.0
    on = load_config(overrides=["fusion.free_pass_cells=30", "fusion.free_pass_floor=0.1"])
    rule = inner(rule_from_config(on.fusion)).rule
    assert isinstance(rule, PriorWeightedFloor) and rule.free_floor == 0.1


def test_pipeline_tallies_passes_only_when_asked_and_the_other_grids_are_unchanged():
    common = (
        'fusion.experts=["hilbert", "prior", "mirror", "counts"]',
        "meshing.ridge=false",
        "fusion.free_pass_temper=1",
    )  # the floor alone (the temper: test_fusion_free_temper)
    plain, g0, spec, _ = _run(*common, "fusion.free_pass_cells=0")
    assert plain.hit_counts is not None and plain.hit_counts.passes is None
    pipe, g1, _, _ = _run(*common, "fusion.free_pass_cells=5", "fusion.free_pass_stop=0.2")
    tally = pipe.hit_counts.passes if pipe.hit_counts is not None else None
    assert tally is not None and tally.passes(spec).sum() > 100
    mask = pipe.workspace.target_mask(spec)
    for k in ("hilbert", "prior", "mirror", "counts"):
        np.testing.assert_array_equal(g1[k], g0[k])  # only the fused grid changes
    assert (g1["fused"][mask] <= g0["fused"][mask] + 1e-6).all()
    assert (g1["fused"][mask] < g0["fused"][mask] - 1e-3).any()
    np.testing.assert_array_equal(g1["fused"][~mask], g0["fused"][~mask])


def test_passes_over_a_bigger_grid_are_the_regions_inside_it_and_zero_around():
    region = GridSpec(np.array([0.05, -0.25, 0.05]), 0.1, (10, 6, 3))
    t = PassTally(region, 0.0, np.diag([1.0, -1.0, 1.0, 1.0]), cells=2.0)
    t.add(np.array([-1.0, 0.15, 0.15]), np.array([[0.35, 0.15, 0.15], [0.95, -0.05, 0.25]]))
    big = GridSpec(region.origin - 0.2, 0.1, (14, 10, 7))  # 2 cells more on every side
    p = t.passes(big)
    np.testing.assert_array_equal(p[2:12, 2:8, 2:5], t.passes(region))
    inner = np.zeros(big.shape, bool)
    inner[2:12, 2:8, 2:5] = True
    assert p[~inner].sum() == 0 and p.sum() > 0
    part = GridSpec(region.origin + [0.3, 0.2, 0.0], 0.1, (3, 3, 3))  # inside the region
    np.testing.assert_array_equal(t.passes(part), t.passes(region)[3:6, 2:5, 0:3])
