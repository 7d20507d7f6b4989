"""fusion.mirror_weight_unseen: the mirror expert's log-odds scaled where the Hilbert map is
unknown (issue 16, the never-seen side)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from pydantic import ValidationError

from hfrecon.config import FusionConfig
from hfrecon.fusion import (
    PriorWeightedFloor,
    counts_x_fused_floor,
    fuse,
    make_rule,
    rule_from_config,
    unseen_mirror,
)


def _grids(seed: int = 3, shape=(7, 6, 5)) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    g = {k: rng.random(shape).astype(np.float32) for k in ("hilbert", "prior", "mirror", "counts")}
    g["hilbert"][rng.random(shape) < 0.4] = 0.5  # never seen
    g["counts"][g["counts"] < 0.7] = 0.0  # no hits
    return g


def test_weight_one_leaves_the_experts_as_they_are():
    g = _grids()
    assert unseen_mirror(g, 1.0) is g
    no_hilbert = {k: v for k, v in g.items() if k != "hilbert"}
    assert unseen_mirror(no_hilbert, 3.0) is no_hilbert


def test_only_unseen_cells_the_mirror_calls_occupied_change_by_the_tempered_log_odds():
    g = _grids()
    g["mirror"].flat[:5] = 0.5  # no information in the mirror either
    out = unseen_mirror(g, 3.0)
    change = (g["hilbert"] == 0.5) & (g["mirror"] > 0.5)
    assert change.any() and ((g["hilbert"] == 0.5) & (g["mirror"] < 0.5)).any()
    np.testing.assert_array_equal(out["mirror"][~change], g["mirror"][~change])
    p = g["mirror"][change].astype(np.float64)
    want = 1.0 / (1.0 + np.exp(-3.0 * np.log(p / (1.0 - p))))
    np.testing.assert_allclose(out["mirror"][change], want, rtol=1e-6)
    assert np.all(out["mirror"][change] >= p - 1e-7)  # sharper: farther above 0.5
    for k in ("hilbert", "prior", "counts"):
        assert out[k] is g[k]


def test_the_rules_apply_it_and_keep_every_other_cell():
    g = _grids()
    mask = np.ones(g["hilbert"].shape, bool)
    names = ["hilbert", "prior", "mirror", "counts"]
    plain = make_rule("counts_x_fused", count_floor=0.5)
    sharp = make_rule("counts_x_fused", count_floor=0.5, mirror_weight=3.0)
    a = fuse(g, mask, plain, names, prior_weight=1.0)
    b = fuse(g, mask, sharp, names, prior_weight=1.0)
    seen = g["hilbert"] != 0.5
    np.testing.assert_array_equal(a[seen], b[seen])
    assert not np.array_equal(a[~seen], b[~seen])
    flat = {k: v[mask] for k, v in g.items()}
    want = counts_x_fused_floor(unseen_mirror(flat, 3.0), count_floor=0.5)
    np.testing.assert_allclose(b[mask], np.clip(want, 0, 1).astype(np.float32), rtol=1e-6)
    # a stronger mirror raises the unseen cells it calls occupied, leaves those it calls free
    up = ~seen & (g["mirror"] > 0.5)
    down = ~seen & (g["mirror"] < 0.5)
    assert np.all(b[up] >= a[up] - 1e-6) and np.any(b[up] > a[up] + 1e-3)
    np.testing.assert_array_equal(b[down], a[down])


def test_the_config_builds_it_with_the_prior_weighted_floor():
    cfg = SimpleNamespace(
        rule="counts_x_fused", count_floor=0.5, count_floor_unexplained=0.35,
        mirror_weight_unseen=3.0,
    )  # fmt: skip
    rule = rule_from_config(cfg)
    assert isinstance(rule, PriorWeightedFloor) and rule.mirror_weight == 3.0
    g = _grids()
    mask = np.ones(g["hilbert"].shape, bool)
    names = ["hilbert", "prior", "mirror", "counts"]
    for w, floor in ((1.0, 0.5), (0.0, 0.35)):
        want = make_rule("counts_x_fused", count_floor=floor, mirror_weight=3.0)
        np.testing.assert_array_equal(
            fuse(g, mask, rule, names, prior_weight=w), fuse(g, mask, want, names, prior_weight=w)
        )
    # without the field (an older config object): weight 1, the rule as before
    old = SimpleNamespace(rule="counts_x_fused", count_floor=0.5, count_floor_unexplained=0.5)
    np.testing.assert_array_equal(
        fuse(g, mask, rule_from_config(old), names, prior_weight=1.0),
        fuse(g, mask, make_rule("counts_x_fused", count_floor=0.5), names, prior_weight=1.0),
    )


def test_the_weight_must_be_positive():
    with pytest.raises(ValidationError):
        FusionConfig(mirror_weight_unseen=0.0)
    assert FusionConfig(mirror_weight_unseen=2.0).mirror_weight_unseen == 2.0


def test_the_weight_where_the_prior_is_out_follows_the_gate():
    """mirror_weight_unseen_unexplained: the unseen mirror weight interpolates by the prior's
    weight as the count floor does; unset, the rule is the one of a single weight, bit for bit."""
    base = dict(rule="counts_x_fused", count_floor=0.5, count_floor_unexplained=0.35)
    rule = rule_from_config(SimpleNamespace(**base, mirror_weight_unseen=6.0,
                                            mirror_weight_unseen_unexplained=4.0))  # fmt: skip
    assert isinstance(rule, PriorWeightedFloor) and rule.mirror_without == 4.0
    g = _grids()
    mask = np.ones(g["hilbert"].shape, bool)
    names = ["hilbert", "prior", "mirror", "counts"]
    for w, floor, weight in ((1.0, 0.5, 6.0), (0.0, 0.35, 4.0), (0.5, 0.425, 5.0)):
        want = make_rule("counts_x_fused", count_floor=floor, mirror_weight=weight)
        np.testing.assert_array_equal(
            fuse(g, mask, rule, names, prior_weight=w), fuse(g, mask, want, names, prior_weight=w)
        )
    assert not np.array_equal(
        fuse(g, mask, rule, names, prior_weight=0.0),
        fuse(g, mask, make_rule("counts_x_fused", count_floor=0.35, mirror_weight=6.0), names,
             prior_weight=0.0),
    )  # fmt: skip
    single = rule_from_config(SimpleNamespace(**base, mirror_weight_unseen=6.0,
                                              mirror_weight_unseen_unexplained=None))  # fmt: skip
    assert single.mirror_without == single.mirror_weight == 6.0
    # the same weight on both sides and equal floors: no prior-weighted rule at all
    same = dict(base, count_floor_unexplained=0.5)
    flat = rule_from_config(SimpleNamespace(**same, mirror_weight_unseen=6.0,
                                            mirror_weight_unseen_unexplained=6.0))  # fmt: skip
    assert not isinstance(flat, PriorWeightedFloor)
    with pytest.raises(ValidationError):
        FusionConfig(mirror_weight_unseen_unexplained=0.0)
