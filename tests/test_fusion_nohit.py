"""fusion.mirror_weight_unseen_nohit_unexplained (issue 17, heldout-19): where the gate leaves
the prior out, the unseen mirror weight in the cells without a (mirrored) hit."""

from __future__ import annotations

from functools import partial
from types import SimpleNamespace

import numpy as np
import pytest
from pydantic import ValidationError

from hfrecon import fusion
from hfrecon.config import FusionConfig
from hfrecon.fusion import (
    PriorWeightedFloor,
    counts_x_fused_floor,
    counts_x_fused_nohit,
    fuse,
    make_rule,
    rule_from_config,
    unseen_mirror,
)

NAMES = ["hilbert", "prior", "mirror", "counts"]


def _grids(seed: int = 5, shape=(8, 7, 6)) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    g = {k: rng.random(shape).astype(np.float32) for k in NAMES}
    g["hilbert"][rng.random(shape) < 0.5] = 0.5  # never seen
    g["counts"][g["counts"] < 0.6] = 0.0  # no hits
    return g


def _cfg(**kw) -> SimpleNamespace:
    base = dict(rule="counts_x_fused", count_floor=0.5, count_floor_unexplained=0.35,
                mirror_weight_unseen=8.0, mirror_weight_unseen_unexplained=4.0)  # fmt: skip
    return SimpleNamespace(**(base | kw))


def test_unseen_mirror_takes_the_nohit_weight_only_where_there_is_no_hit():
    g = _grids()
    out = unseen_mirror(g, 4.0, 1.0)
    unseen = (g["hilbert"] == 0.5) & (g["mirror"] > 0.5)
    hit = g["counts"] > 0
    assert (unseen & hit).any() and (unseen & ~hit).any()
    np.testing.assert_array_equal(out["mirror"][~unseen | ~hit], g["mirror"][~unseen | ~hit])
    np.testing.assert_array_equal(
        out["mirror"][unseen & hit], unseen_mirror(g, 4.0)["mirror"][unseen & hit]
    )
    assert not np.array_equal(out["mirror"], unseen_mirror(g, 4.0)["mirror"])
    np.testing.assert_array_equal(
        unseen_mirror(g, 4.0, None)["mirror"], unseen_mirror(g, 4.0)["mirror"]
    )
    # no count expert: the one weight everywhere; both weights 1: the same arrays
    no_counts = {k: v for k, v in g.items() if k != "counts"}
    np.testing.assert_array_equal(
        unseen_mirror(no_counts, 4.0, 1.0)["mirror"], unseen_mirror(no_counts, 4.0)["mirror"]
    )
    assert unseen_mirror(g, 1.0, 1.0) is g
    assert unseen_mirror(g, 1.0, 3.0) is not g


def test_the_fused_cell_is_the_floor_rule_at_its_own_weight():
    g = _grids()
    rule = make_rule("counts_x_fused", count_floor=0.35, mirror_weight=4.0, mirror_weight_nohit=1.0)
    assert isinstance(rule, partial) and rule.func is counts_x_fused_nohit
    out = rule(g)
    hit = g["counts"] > 0
    at4 = counts_x_fused_floor(g, count_floor=0.35, mirror_weight=4.0)
    at1 = counts_x_fused_floor(g, count_floor=0.35, mirror_weight=1.0)
    np.testing.assert_array_equal(out[hit], at4[hit])
    np.testing.assert_array_equal(out[~hit], at1[~hit])
    # equal weights: the floor rule itself (the fusion kernel's)
    same = make_rule("counts_x_fused", count_floor=0.35, mirror_weight=4.0, mirror_weight_nohit=4.0)
    assert same.func is counts_x_fused_floor  # pyright: ignore[reportAttributeAccessIssue]


def test_unset_the_rule_is_the_one_before():
    for kw in ({}, {"mirror_weight_unseen_nohit_unexplained": None}):
        rule = rule_from_config(_cfg(**kw))
        assert isinstance(rule, PriorWeightedFloor) and rule.nohit_without is None
        r0 = rule.for_prior_weight(0.0)
        assert r0.func is counts_x_fused_floor  # pyright: ignore[reportAttributeAccessIssue]
    assert FusionConfig().mirror_weight_unseen_nohit_unexplained == 1.0  # the default since 19
    with pytest.raises(ValidationError):
        FusionConfig(mirror_weight_unseen_nohit_unexplained=0.0)


def test_it_follows_the_gate_and_leaves_a_prior_at_weight_one_alone():
    rule = rule_from_config(_cfg(mirror_weight_unseen_nohit_unexplained=1.0))
    assert isinstance(rule, PriorWeightedFloor) and rule.nohit_without == 1.0
    g = _grids()
    mask = np.ones(g["hilbert"].shape, bool)
    before = rule_from_config(_cfg())
    np.testing.assert_array_equal(
        fuse(g, mask, rule, NAMES, prior_weight=1.0), fuse(g, mask, before, NAMES, prior_weight=1.0)
    )
    assert rule.for_prior_weight(1.0).func is counts_x_fused_floor  # pyright: ignore[reportAttributeAccessIssue]
    for w in (0.0, 0.5):
        r = rule.for_prior_weight(w)
        assert r.func is counts_x_fused_nohit  # pyright: ignore[reportAttributeAccessIssue]
        assert r.keywords["mirror_weight_nohit"] == pytest.approx(1.0 + w * 7.0)  # pyright: ignore[reportAttributeAccessIssue]
        assert r.keywords["mirror_weight"] == pytest.approx(4.0 + w * 4.0)  # pyright: ignore[reportAttributeAccessIssue]
        a = fuse(g, mask, rule, NAMES, prior_weight=w)
        b = fuse(g, mask, before, NAMES, prior_weight=w)
        assert not np.array_equal(a, b)
        differ = a != b
        unseen_nohit = (g["hilbert"] == 0.5) & (g["mirror"] > 0.5) & (g["counts"] == 0)
        assert not (differ & ~unseen_nohit).any()  # only there
        assert np.all(a[differ] <= b[differ])  # a weaker claim of occupancy there


def test_the_memo_gives_the_fresh_values():
    rule = rule_from_config(_cfg(mirror_weight_unseen_nohit_unexplained=1.0))
    g = _grids()
    mask = np.ones(g["hilbert"].shape, bool)
    first = fuse(g, mask, rule, NAMES, prior_weight=0.0)
    g2 = {k: v.copy() for k, v in g.items()}
    g2["counts"][g2["counts"] > 0] = 0.0  # every hit gone: every unseen cell at the nohit weight
    again = fuse(g2, mask, rule, NAMES, prior_weight=0.0)
    fresh = rule.for_prior_weight(0.0)(
        {k: g2[k][mask] for k in NAMES if k != "prior"} | {"hilbert": g2["hilbert"][mask]}
    )
    assert not np.array_equal(first, again)
    assert fusion.takes_free(rule.for_prior_weight(0.0))
    np.testing.assert_array_equal(again[mask], np.clip(fresh, 0.0, 1.0).astype(np.float32))
