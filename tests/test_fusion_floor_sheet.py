"""fusion.count_floor_sheet (issue 17, floor-22): where the gate leaves the prior out (weight 0),
the cells without a hit on the hits' thin sheet (on both sides) take that count floor; the rest
of the grid, and every other weight, keep their bits (hfrecon/fusion_floor.py)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.ndimage import binary_dilation

from hfrecon.config import FusionConfig, load_config
from hfrecon.expert_calibration import inner
from hfrecon.fusion import SpatialRule, fuse, rule_from_config
from hfrecon.fusion_floor import sheet_cells
from hfrecon.fusion_mirror import hit_sheet, unseen_cells

NAMES = ["hilbert", "prior", "mirror", "counts"]
SHAPE = (16, 16, 16)


def _plane(seen: bool = True, noisy: bool = False, seed: int = 3) -> dict[str, np.ndarray]:
    """Hits on the plane x = 8 in every other column (a sparsely hit face; `noisy`: scattered
    1.5 cells either way), the Hilbert map and the mirror calling a slab around it occupied;
    `seen` false: the Hilbert map unknown (the never-seen side, the mirror's slab)."""
    rng = np.random.default_rng(seed)
    g = {"prior": np.full(SHAPE, 0.5, np.float32)}
    g["hilbert"] = np.full(SHAPE, 0.3, np.float32)
    g["hilbert"][6:11] = 0.62
    if not seen:
        g["hilbert"][:] = 0.5
    g["mirror"] = np.full(SHAPE, 0.3, np.float32)
    g["mirror"][6:11] = 0.66
    g["counts"] = np.zeros(SHAPE, np.float32)
    j, k = np.indices(SHAPE[1:])
    x = np.full(SHAPE[1:], 8)
    if noisy:
        x = np.clip(np.rint(8 + rng.normal(0, 1.5, SHAPE[1:])), 5, 11).astype(int)
    keep = (j + k) % 2 == 0  # every other column hit
    g["counts"][x[keep], j[keep], k[keep]] = 0.49
    return g


def _rule(*overrides: str):
    return rule_from_config(load_config(overrides=list(overrides)).fusion)


def _free(seed: int = 1) -> np.ndarray:
    return np.random.default_rng(seed).uniform(0.3, 1.0, SHAPE).astype(np.float32)


def test_off_by_default():
    assert FusionConfig().count_floor_sheet is None
    assert load_config().fusion.count_floor_sheet is None
    assert getattr(inner(_rule()), "sheet_floor", None) is None


def test_the_holes_of_a_thin_sheet_on_both_sides_and_not_beside_it():
    mask = np.ones(SHAPE, bool)
    for seen in (True, False):
        g = _plane(seen=seen)
        s = sheet_cells(g, mask)
        holes = g["counts"][8] == 0  # the plane's cells without a hit, its rim left out
        assert s[8][1:-1, 1:-1][holes[1:-1, 1:-1]].all()
        assert not s[:8].any() and not s[9:].any()  # a cell beside the sheet is not in it
        assert not s[g["counts"] > 0].any()
    g = _plane(seen=True)
    assert not hit_sheet(g, mask).any()  # the mirror's sheet: the never-seen side only
    noisy = _plane(noisy=True)  # a thick band of hits: a few of the cells beside them, by chance
    hit = noisy["counts"] > 0
    beside = np.asarray(binary_dilation(hit, np.ones((3, 3, 3), bool)), bool) & ~hit
    assert sheet_cells(noisy, mask).sum() < 0.3 * beside.sum()


@pytest.mark.parametrize("seen", [True, False])
def test_fused_at_weight_zero_the_sheet_takes_the_floor_the_rest_its_bits(seen):
    g, mask, free = _plane(seen=seen), np.ones(SHAPE, bool), _free()
    on, off = _rule("fusion.count_floor_sheet=0.5"), _rule()
    assert isinstance(inner(on), SpatialRule) and inner(on).sheet_floor == 0.5
    a = fuse(g, mask, on, NAMES, prior_weight=0.0, free=free)
    b = fuse(g, mask, off, NAMES, prior_weight=0.0, free=free)
    s = sheet_cells(g, mask)
    assert s.any()
    np.testing.assert_array_equal(a[~s], b[~s])
    assert (a[s] > b[s]).all()
    # in the sheet cells: the rule with the count floor 0.5 everywhere (the mirror weighted as
    # without the floor: a cell without a hit), up to the float32 of the lifted P_c
    c = fuse(g, mask, _rule("fusion.count_floor_prior_out=0.5"), NAMES, prior_weight=0.0,
             free=free)  # fmt: skip
    np.testing.assert_allclose(a[s], c[s], rtol=2e-6, atol=2e-7)
    for w in (1.0, 0.61, 1e-6):  # the prior in, even in part: the default's bits
        np.testing.assert_array_equal(
            fuse(g, mask, on, NAMES, prior_weight=w, free=free),
            fuse(g, mask, off, NAMES, prior_weight=w, free=free),
        )


def test_the_floor_falls_with_the_passes():
    g, mask = _plane(), np.ones(SHAPE, bool)
    on, off = _rule("fusion.count_floor_sheet=0.5"), _rule()
    crossed = np.full(SHAPE, 1e-6, np.float32)  # many rays through every cell: the free floor
    a = fuse(g, mask, on, NAMES, prior_weight=0.0, free=crossed)
    b = fuse(g, mask, off, NAMES, prior_weight=0.0, free=crossed)
    s = sheet_cells(g, mask)
    np.testing.assert_allclose(a[s], b[s], rtol=1e-5)
    assert not unseen_cells(g)[s].any()  # the seen side here


def test_not_without_the_weighted_floor():
    cfg = load_config(overrides=["fusion.count_floor_sheet=0.5"]).fusion
    cfg.rule = "poe"
    assert getattr(inner(rule_from_config(cfg)), "sheet_floor", None) is None
