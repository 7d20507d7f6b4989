"""fusion.mirror_nohit_sheet (issue 17, hmfloor-20): where the gate leaves the prior out, the
never-seen side's cells without a hit on the thin sheet of the mirrored hits take the hit
cells' unseen mirror weight (hfrecon/fusion_mirror.py `hit_sheet`)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
from scipy.ndimage import binary_dilation

from hfrecon.config import FusionConfig
from hfrecon.fusion import SpatialRule, fuse, rule_from_config, unseen_mirror
from hfrecon.fusion_mirror import hit_sheet, sheet_mirror

NAMES = ["hilbert", "prior", "mirror", "counts"]
SHAPE = (16, 16, 16)


def _plane(thick: int = 1, hole=(8, 8, 8), seed: int = 3) -> dict[str, np.ndarray]:
    """A never-seen side (P_h = 0.5) whose mirror calls a slab around x = 8 occupied, hits on
    the slab `thick` cells thick (thick 1: the plane x = 8 with one hole at `hole`)."""
    rng = np.random.default_rng(seed)
    g = {k: np.full(SHAPE, 0.5, np.float32) for k in ("hilbert", "prior")}
    g["mirror"] = np.full(SHAPE, 0.2, np.float32)
    g["mirror"][5:12] = 0.7
    g["counts"] = np.zeros(SHAPE, np.float32)
    if thick == 1:
        g["counts"][8] = 0.6
        g["counts"][hole] = 0.0
    else:  # a noisy surface: per column, hits scattered across x = 8 (sd `thick` / 2 cells)
        for _ in range(3):
            x = np.clip(np.rint(8 + rng.normal(0, thick / 2, SHAPE[1:])), 5, 11).astype(int)
            j, k = np.indices(SHAPE[1:])
            g["counts"][x, j, k] = 0.6
    return g


def _cfg(**kw) -> SimpleNamespace:
    base = dict(rule="counts_x_fused", count_floor=0.5, count_floor_unexplained=0.35,
                mirror_weight_unseen=8.0, mirror_weight_unseen_unexplained=4.0,
                mirror_weight_unseen_nohit_unexplained=1.0)  # fmt: skip
    return SimpleNamespace(**(base | kw))


def test_a_hole_in_a_thin_sheet_is_on_it_and_a_thick_band_is_not():
    g = _plane()
    mask = np.ones(SHAPE, bool)
    sheet = hit_sheet(g, mask)
    assert sheet[8, 8, 8]  # the hole
    assert not sheet[g["counts"] > 0].any()  # hit cells are not "without a hit"
    assert not sheet[:6].any() and not sheet[11:].any()  # nowhere away from the hits
    for seed in (3, 4):  # a noisy surface (hits 1.5 cells either way): a few cells, by chance
        noisy = _plane(thick=3, seed=seed)
        hit = noisy["counts"] > 0
        near = np.asarray(binary_dilation(hit, np.ones((3, 3, 3), bool)), bool)
        beside = near & ~hit & (noisy["mirror"] > 0.5)
        assert hit_sheet(noisy, mask).sum() < 0.3 * beside.sum()
    near = np.asarray(binary_dilation(g["counts"] > 0, np.ones((3, 3, 3), bool)), bool)
    beside = near & (g["counts"] == 0)
    assert np.array_equal(sheet, beside)  # the thin plane: its hole and the cells beside it
    seen = dict(g, hilbert=np.where(g["hilbert"] == 0.5, 0.6, 0.5).astype(np.float32))
    assert not hit_sheet(seen, mask)[8, 8, 8]  # the Hilbert map saw it: not the unseen side
    low = dict(g, mirror=np.where(g["mirror"] > 0.5, 0.4, 0.2).astype(np.float32))
    assert not hit_sheet(low, mask).any()  # the mirror calls it free: nothing to sharpen
    out = np.ones(SHAPE, bool)
    out[8, 8, 8] = False
    assert not hit_sheet(g, out)[8, 8, 8]  # outside the target mask
    assert not hit_sheet({k: v for k, v in g.items() if k != "counts"}, mask).any()


def test_sheet_mirror_scales_the_sheet_cells_log_odds_only():
    g = _plane()
    mask = np.ones(SHAPE, bool)
    sheet = hit_sheet(g, mask)
    m = sheet_mirror(g, mask, 4.0)
    np.testing.assert_array_equal(m[~sheet], g["mirror"][~sheet])
    p = 0.7
    want = 1.0 / (1.0 + np.exp(-4.0 * np.log(p / (1 - p))))
    np.testing.assert_allclose(m[sheet], want, rtol=1e-6)
    assert sheet_mirror(g, mask, 1.0) is g["mirror"]


def test_fused_the_hole_reads_as_the_hit_cells_and_the_rest_as_before():
    g = _plane()
    mask = np.ones(SHAPE, bool)
    on = rule_from_config(_cfg(mirror_nohit_sheet=True))
    off = rule_from_config(_cfg())
    assert isinstance(on, SpatialRule) and on.sheet
    a = fuse(g, mask, on, NAMES, prior_weight=0.0)
    b = fuse(g, mask, off, NAMES, prior_weight=0.0)
    sheet = hit_sheet(g, mask)
    assert a[8, 8, 8] > b[8, 8, 8]
    np.testing.assert_array_equal(a[~sheet], b[~sheet])
    # the hole's mirror at the hit cells' weight (4), its count floor as before (no hit)
    sharp = unseen_mirror(g, 4.0)["mirror"][8, 8, 8]
    lo = np.log(0.35 / 0.65) + np.log(sharp / (1.0 - sharp))
    np.testing.assert_allclose(a[8, 8, 8], 1.0 / (1.0 + np.exp(-lo)), rtol=1e-5)
    # the prior in, at weight 1 (both weights 8) or in part: as without the sheet (the same bits)
    for w in (1.0, 0.5):
        np.testing.assert_array_equal(
            fuse(g, mask, on, NAMES, prior_weight=w), fuse(g, mask, off, NAMES, prior_weight=w)
        )


def test_on_by_default_and_only_with_the_nohit_weight():
    assert FusionConfig().mirror_nohit_sheet is True
    rule = rule_from_config(_cfg(mirror_nohit_sheet=True, count_floor_unexplained=0.5,
                                 mirror_weight_unseen_unexplained=None,
                                 mirror_weight_unseen_nohit_unexplained=None))  # fmt: skip
    assert not isinstance(rule, SpatialRule)  # no PriorWeightedFloor: nothing to sheet
    cfg = FusionConfig(mirror_nohit_sheet=True)
    assert rule_from_config(cfg) is not None
