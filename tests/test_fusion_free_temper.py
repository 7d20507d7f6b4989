"""Issue 16, sixth pass: the other experts' log-odds tempered by the pass tally in
`counts_x_fused` (`fusion.free_pass_temper`)."""

import numpy as np
import pytest

from hfrecon.config import load_config
from hfrecon.errors import ConfigError
from hfrecon.expert_calibration import inner
from hfrecon.fusion import PriorWeightedFloor, counts_x_fused_floor, poe_x_prior, rule_from_config


def _experts(n=64, seed=3):
    rng = np.random.default_rng(seed)
    e = {k: rng.uniform(0.05, 0.95, n).astype(np.float32) for k in ("hilbert", "prior", "mirror")}
    e["counts"] = (1 - np.exp(-rng.integers(0, 4, n) / 1.5)).astype(np.float32)
    return e


def _logit(p):
    p = np.clip(np.asarray(p, np.float64), 1e-3, 1 - 1e-3)
    return np.log(p / (1 - p))


def test_temper_one_or_no_pass_is_the_rule_bit_for_bit():
    e = _experts()
    free = np.random.default_rng(0).uniform(0, 1, 64).astype(np.float32)
    base = counts_x_fused_floor(e | {"free": free}, count_floor=0.5, free_floor=0.05)
    same = counts_x_fused_floor(e | {"free": free}, count_floor=0.5, free_floor=0.05,
                                free_temper=1.0)  # fmt: skip
    np.testing.assert_array_equal(same, base)
    ones = e | {"free": np.ones(64, np.float32)}
    np.testing.assert_array_equal(  # no ray crossed a cell: e = 1, nothing tempered
        counts_x_fused_floor(ones, count_floor=0.5, free_floor=0.05, free_temper=0.25),
        counts_x_fused_floor(ones, count_floor=0.5, free_floor=0.05),
    )
    # without a free grid the temper does nothing either
    np.testing.assert_array_equal(
        counts_x_fused_floor(e, count_floor=0.5, free_temper=0.25),
        counts_x_fused_floor(e, count_floor=0.5),
    )


@pytest.mark.parametrize(("t", "power"), [(0.0, 1.0), (0.25, 1.0), (0.6, 1.0), (0.25, 3.0)])
def test_the_others_log_odds_scale_by_t_plus_one_minus_t_e(t, power):
    e = _experts()
    free = np.random.default_rng(1).uniform(0, 1, 64).astype(np.float32)
    out = counts_x_fused_floor(e | {"free": free}, count_floor=0.5, free_floor=0.05,
                               free_temper=t, free_temper_power=power)  # fmt: skip
    floor = np.maximum(0.05 + 0.45 * free.astype(np.float64), 1e-3)
    c = np.clip(np.maximum(e["counts"], floor), 1e-3, 1 - 1e-3)
    others = {k: e[k] for k in ("hilbert", "prior", "mirror")}
    a = t + (1 - t) * free.astype(np.float64) ** power  # the count floor keeps e itself
    z = _logit(c) + a * _logit(poe_x_prior(others))
    np.testing.assert_allclose(out, 1 / (1 + np.exp(-z)), rtol=1e-12, atol=1e-12)
    if t == 0.0:  # many passes, t = 0: the counts alone
        zero = counts_x_fused_floor(e | {"free": np.zeros(64, np.float32)}, count_floor=0.5,
                                    free_floor=0.05, free_temper=0.0)  # fmt: skip
        np.testing.assert_allclose(zero, np.clip(e["counts"], 0.05, 1 - 1e-3), rtol=1e-6)


def test_config_passes_the_temper_to_the_rule_and_needs_the_tally():
    d = load_config().fusion  # the default since the sixth pass: occupied cells only; the
    # unseen mirror weight 8 with the prior, 4 without it since the twelfth (4 and 4 before)
    assert (d.free_pass_temper, d.free_pass_temper_cells, d.mirror_weight_unseen) == (0.25, 10, 8)
    assert d.mirror_weight_unseen_unexplained == 4
    assert d.free_pass_temper_occupied
    assert inner(rule_from_config(d)).rule.free_temper_occupied  # pyright: ignore
    on = load_config(overrides=["fusion.free_pass_temper=0.25"])
    rule = inner(rule_from_config(on.fusion)).rule  # the default's SpatialRule (tie-break)
    assert isinstance(rule, PriorWeightedFloor) and rule.free_temper == 0.25
    assert rule.free_temper_power == 3.0  # e over 10 passes from the tally's e over 30
    same = load_config(
        overrides=["fusion.free_pass_temper=0.25", "fusion.free_pass_temper_cells=0"]
    )
    assert inner(rule_from_config(same.fusion)).rule.free_temper_power == 1.0  # pyright: ignore
    assert rule.for_prior_weight(1.0).keywords["free_temper"] == 0.25  # pyright: ignore
    off = load_config(overrides=["fusion.free_pass_temper=0.25", "fusion.free_pass_cells=0"])
    assert inner(rule_from_config(off.fusion)).rule.free_temper == 1.0  # pyright: ignore
    with pytest.raises(ConfigError, match="free_pass_temper"):
        load_config(overrides=["fusion.free_pass_temper=1.5"])


def test_pipeline_tempers_only_the_fused_grid_and_as_the_rule_says():
    from test_counts import _run

    from hfrecon.fusion import fuse, order_ties

    common = ('fusion.experts=["hilbert", "prior", "mirror", "counts"]', "meshing.ridge=false",
              "fusion.free_pass_cells=5", "fusion.free_pass_stop=0.2")  # fmt: skip
    _, g0, spec, _ = _run(*common)
    pipe, g1, _, _ = _run(
        *common, "fusion.free_pass_temper=0.25", "fusion.free_pass_temper_cells=2"
    )
    mask = pipe.workspace.target_mask(spec)
    for k in ("hilbert", "prior", "mirror", "counts"):
        np.testing.assert_array_equal(g1[k], g0[k])  # only the fused grid changes
    assert np.abs(g1["fused"][mask] - g0["fused"][mask]).max() > 1e-3
    np.testing.assert_array_equal(g1["fused"][~mask], g0["fused"][~mask])
    assert pipe.hit_counts is not None
    free = pipe.hit_counts.free(spec)
    names = [n for n in pipe.experts if n in g1]
    weight = float(getattr(pipe.prior_state, "weight", 1.0))
    again = fuse(g1, mask, pipe.rule, names, prior_weight=weight, free=free)
    again = order_ties(pipe.rule, again, g1, mask)  # the final grid's tie order (no ridge here)
    np.testing.assert_allclose(g1["fused"], again, atol=2e-7)


def test_occupied_only_tempers_the_others_claims_of_occupancy_and_leaves_free_space():
    e = _experts()
    free = np.random.default_rng(2).uniform(0, 1, 64).astype(np.float32)
    both = counts_x_fused_floor(e | {"free": free}, count_floor=0.5, free_floor=0.05,
                                free_temper=0.25, free_temper_power=3.0)  # fmt: skip
    occ = counts_x_fused_floor(e | {"free": free}, count_floor=0.5, free_floor=0.05,
                               free_temper=0.25, free_temper_power=3.0,
                               free_temper_occupied=True)  # fmt: skip
    plain = counts_x_fused_floor(e | {"free": free}, count_floor=0.5, free_floor=0.05)
    lo = _logit(poe_x_prior({k: e[k] for k in ("hilbert", "prior", "mirror")}))
    np.testing.assert_array_equal(occ[lo <= 0], plain[lo <= 0])  # "free" is not tempered
    np.testing.assert_array_equal(occ[lo > 0], both[lo > 0])
    assert (lo > 0).any() and (lo <= 0).any()
    cfg = load_config(
        overrides=["fusion.free_pass_temper=0.25", "fusion.free_pass_temper_occupied=true"]
    )
    rule = inner(rule_from_config(cfg.fusion)).rule
    assert rule.free_temper_occupied  # pyright: ignore
    assert rule.for_prior_weight(0.0).keywords["free_temper_occupied"]  # pyright: ignore
    off = load_config(overrides=["fusion.free_pass_temper_occupied=false"])
    assert not inner(rule_from_config(off.fusion)).rule.free_temper_occupied  # pyright: ignore
