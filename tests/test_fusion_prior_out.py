"""Issue 17, floor-21: two rules where the gate leaves the prior out entirely (prior weight 0
only): `fusion.count_floor_prior_out` (the count floor there) and
`fusion.free_pass_unseen_unexplained` (false: no mirrored passes on the never-seen side).
Elsewhere, and unset, the rule keeps its bits."""

from __future__ import annotations

import numpy as np
import pytest

from hfrecon.config import load_config
from hfrecon.expert_calibration import inner
from hfrecon.fusion import PriorWeightedFloor, fuse, rule_from_config

NAMES = ["hilbert", "prior", "mirror", "counts"]
SHAPE = (12, 12, 12)


def _grids(seed: int = 5) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    g = {k: rng.uniform(0.05, 0.95, SHAPE).astype(np.float32) for k in NAMES}
    g["hilbert"][:, :4] = 0.5  # a never-seen side
    g["counts"] = (1 - np.exp(-rng.integers(0, 4, SHAPE) / 1.5)).astype(np.float32)
    free = rng.uniform(0.0, 1.0, SHAPE).astype(np.float32)  # e of the pass tally
    mask = np.zeros(SHAPE, bool)
    mask[1:-1, 1:-1, 1:-1] = True
    return g, mask, free


def _rule(*overrides: str):
    cfg = load_config(overrides=list(overrides)).fusion
    return rule_from_config(cfg), cfg


def _floor(rule) -> PriorWeightedFloor:
    r = inner(rule)
    r = getattr(r, "rule", r)  # the default's SpatialRule (tie-break, sheet)
    assert isinstance(r, PriorWeightedFloor)
    return r


def test_off_by_default_and_the_floor_follows_the_weight_as_before():
    rule, cfg = _rule()
    assert cfg.count_floor_prior_out is None
    floor = _floor(rule)
    assert floor.floor_zero is None
    for w, want in ((0.0, 0.35), (0.5, 0.425), (1.0, 0.5)):
        got = floor.for_prior_weight(w).keywords["count_floor"]  # pyright: ignore
        assert abs(got - want) < 1e-12


@pytest.mark.parametrize("f", [0.4, 0.5])
def test_the_setting_moves_the_floor_at_prior_weight_zero_only(f):
    floor = _floor(_rule(f"fusion.count_floor_prior_out={f}")[0])
    assert floor.for_prior_weight(0.0).keywords["count_floor"] == f  # pyright: ignore
    base = _floor(_rule()[0])
    for w in (1e-6, 0.61, 1.0):  # the prior in, even in part: the floor as it was
        assert (
            floor.for_prior_weight(w).keywords["count_floor"]  # pyright: ignore
            == base.for_prior_weight(w).keywords["count_floor"]  # pyright: ignore
        )


@pytest.mark.parametrize("f", [0.4, 0.5])
def test_fused_at_weight_zero_is_the_floor_set_and_elsewhere_the_same_bits(f):
    g, mask, free = _grids()
    base, _ = _rule()
    new, _ = _rule(f"fusion.count_floor_prior_out={f}")
    plain, _ = _rule(f"fusion.count_floor_unexplained={f}")
    out0 = fuse(g, mask, new, NAMES, prior_weight=0.0, free=free)
    np.testing.assert_array_equal(out0, fuse(g, mask, plain, NAMES, prior_weight=0.0, free=free))
    assert not np.array_equal(out0, fuse(g, mask, base, NAMES, prior_weight=0.0, free=free))
    for w in (0.5, 1.0):
        np.testing.assert_array_equal(
            fuse(g, mask, new, NAMES, prior_weight=w, free=free),
            fuse(g, mask, base, NAMES, prior_weight=w, free=free),
        )


def test_unseen_passes_off_at_weight_zero_is_no_pass_on_the_never_seen_side():
    """fusion.free_pass_unseen_unexplained false: at prior weight 0 the never-seen side's cells
    (P_h = 0.5) read e = 1 (the count floor and the temper as without passes); elsewhere, at
    weight > 0, and by default (true), the fused grid keeps its bits."""
    g, mask, free = _grids()
    base, cfg = _rule()
    assert cfg.free_pass_unseen_unexplained is True
    new, _ = _rule("fusion.free_pass_unseen_unexplained=false")
    unknown = g["hilbert"] == np.float32(0.5)
    ones = np.where(unknown, np.float32(1.0), free).astype(np.float32)
    out0 = fuse(g, mask, new, NAMES, prior_weight=0.0, free=free)
    np.testing.assert_array_equal(out0, fuse(g, mask, base, NAMES, prior_weight=0.0, free=ones))
    old0 = fuse(g, mask, base, NAMES, prior_weight=0.0, free=free)
    np.testing.assert_array_equal(out0[~unknown], old0[~unknown])  # the seen side: the same
    assert not np.array_equal(out0[unknown & mask], old0[unknown & mask])
    for w in (0.5, 1.0):
        np.testing.assert_array_equal(
            fuse(g, mask, new, NAMES, prior_weight=w, free=free),
            fuse(g, mask, base, NAMES, prior_weight=w, free=free),
        )
    off = _rule("fusion.free_pass_unseen_unexplained=false", "fusion.free_pass_cells=0")[0]
    assert not getattr(inner(off), "unpassed", False)  # no pass tally: nothing to remove
