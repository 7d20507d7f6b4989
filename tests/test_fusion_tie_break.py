"""fusion.tie_break_cells: an order for the cells no expert has information on (issue 16)."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError
from scipy.ndimage import distance_transform_edt

from hfrecon.config import FusionConfig
from hfrecon.fusion import (
    TIE_EPS,
    TIE_KEEP,
    PriorWeightedFloor,
    SpatialRule,
    fuse,
    local_unseen_mirror,
    make_rule,
    order_ties,
    rule_from_config,
    tie_break,
    unseen_mirror,
)


def _grids(shape=(26, 10, 9)) -> tuple[dict[str, np.ndarray], np.ndarray]:
    rng = np.random.default_rng(5)
    g = {
        "hilbert": np.full(shape, 0.5, np.float32),  # nothing seen: every cell ties
        "mirror": np.full(shape, 0.5, np.float32),
        "prior": rng.random(shape).astype(np.float32),
        "counts": np.zeros(shape, np.float32),
    }
    g["counts"][3, 4, 4] = 0.9  # one counted cell
    g["hilbert"][3, 4, 4] = 0.9
    mask = np.zeros(shape, bool)
    mask[1:25, 1:9, 1:8] = True
    return g, mask


def test_far_cells_below_half_fall_with_the_distance_to_the_hits_by_less_than_eps():
    g, mask = _grids()
    rule = make_rule("counts_x_fused", count_floor=0.35)
    names = ["hilbert", "mirror", "counts"]
    plain = fuse(g, mask, rule, names, prior_weight=0.0)
    spatial = SpatialRule(rule, tie=3.0)
    assert np.array_equal(fuse(g, mask, spatial, names, prior_weight=0.0), plain)
    broken = order_ties(spatial, plain, g, mask)  # after the ridge, in process
    diff = broken.astype(np.float64) - plain
    assert np.all(diff <= 0) and np.all(-diff <= TIE_EPS * plain * 1.001)
    assert np.array_equal(broken[~mask], plain[~mask])  # outside the box: the Hilbert map
    # within one cell of a cell above 0.5 nothing changes (the corners of crossed cubes)
    near = np.zeros_like(mask)
    k = TIE_KEEP
    near[3 - k : 3 + k + 1, 4 - k : 4 + k + 1, 4 - k : 4 + k + 1] = True
    assert np.array_equal(broken[near], plain[near])
    # the tied far cells (all 0.35 before) now fall off by the formula: away from the counted
    # cell and towards the box's faces
    tied = mask & ~near & (np.abs(plain - plain[20, 5, 5]) < 1e-7)
    assert tied.sum() > 100 and np.all(diff[tied] < 0)
    hit = np.zeros_like(mask)
    hit[3, 4, 4] = True
    d_hit = np.asarray(distance_transform_edt(~hit), np.float64)
    d_box = np.asarray(distance_transform_edt(mask), np.float64)
    s = 0.5 * (np.exp(-d_hit / 3.0) + 1 - np.exp(-d_box / 3.0))
    np.testing.assert_allclose(broken[tied], plain[tied] * (1 - TIE_EPS * (1 - s[tied])), atol=3e-8)
    assert broken[20, 5, 4] > broken[24, 5, 4]  # deeper in the box
    assert broken[12, 5, 4] > broken[20, 5, 4]  # nearer the hit, same depth
    assert broken[tied].max() < plain[near & mask & (plain < 0.5)].min() + 1e-9


def test_no_hit_or_zero_length_changes_nothing():
    g, mask = _grids()
    fused = fuse(g, mask, make_rule("counts_x_fused", count_floor=0.5), list(g), prior_weight=1.0)
    assert tie_break(fused, np.zeros_like(g["counts"]), mask, 3.0) is fused
    assert tie_break(fused, g["counts"], mask, 0.0) is fused
    assert tie_break(fused, g["counts"], np.zeros_like(mask), 3.0) is fused


def test_rule_from_config_wraps_only_when_asked_and_keeps_the_prior_weighted_floor():
    def unit(tie: float) -> FusionConfig:  # the hit sheet off: it wraps the rule too
        return FusionConfig(tie_break_cells=tie, hilbert_weight=1.0, mirror_weight=1.0,
                            mirror_nohit_sheet=False)  # fmt: skip

    plain = rule_from_config(unit(0.0))
    assert isinstance(plain, PriorWeightedFloor)
    tb = rule_from_config(unit(4.0))
    assert isinstance(tb, SpatialRule) and isinstance(tb.rule, PriorWeightedFloor)
    assert tb.tie == 4.0 and tb.mirror_reach == 0
    g, mask = _grids()
    a = fuse(g, mask, plain, list(g), prior_weight=0.6)
    assert np.array_equal(fuse(g, mask, tb, list(g), prior_weight=0.6), a)
    assert order_ties(plain, a, g, mask) is a
    b = order_ties(tb, a, g, mask)
    assert np.array_equal(a >= 0.5, b >= 0.5) and not np.array_equal(a, b)
    with pytest.raises(ValidationError):
        FusionConfig(tie_break_cells=-1.0)
    assert not isinstance(
        rule_from_config(FusionConfig(rule="poe_x_prior", hilbert_weight=1.0, mirror_weight=1.0)),
        SpatialRule,
    )


def test_local_unseen_mirror_weights_only_where_the_mirror_knows_more():
    shape = (20, 8, 8)
    h = np.full(shape, 0.3, np.float32)  # the seen half (x < 10) seen free...
    h[10:] = 0.5  # ...the far half never seen
    h[5, 4, 4] = 0.5  # one occluded cell on the seen side
    m = np.full(shape, 0.5, np.float32)
    m[10:] = 0.8  # the mirror image of the seen half
    m[5, 4, 4] = 0.8  # and a mirrored surface in the occluded cell
    mask = np.ones(shape, bool)
    grids = {"hilbert": h, "mirror": m}
    assert local_unseen_mirror(grids, mask, 1.0, 5) is m
    out = local_unseen_mirror(grids, mask, 3.0, 5)
    sharp = unseen_mirror(grids, 3.0)["mirror"]
    assert np.array_equal(out[12:], sharp[12:]) and out[15, 4, 4] > 0.98  # the far side: boosted
    assert out[5, 4, 4] == m[5, 4, 4]  # the seen side's shadow: as it is
    assert np.array_equal(out[:10][h[:10] != 0.5], m[:10][h[:10] != 0.5])  # seen cells: as they are
    cfg = FusionConfig(
        mirror_weight_unseen=3.0, mirror_weight_reach=5, hilbert_weight=1.0, mirror_weight=1.0
    )
    rule = rule_from_config(cfg)
    assert isinstance(rule, SpatialRule) and rule.mirror_weight == 3.0
    assert isinstance(rule.rule, PriorWeightedFloor) and rule.rule.mirror_weight == 1.0
    g = grids | {"counts": np.zeros(shape, np.float32), "prior": np.full(shape, 0.9, np.float32)}
    a = fuse(g, mask, rule, list(g), prior_weight=1.0)
    plain = rule_from_config(
        FusionConfig(mirror_weight_unseen=1.0, hilbert_weight=1.0, mirror_weight=1.0)
    )
    b = fuse(g | {"mirror": out}, mask, plain, list(g), prior_weight=1.0)
    assert np.array_equal(a, b)  # fuse applies the local weight, then the rule with weight 1
