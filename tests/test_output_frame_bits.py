"""Issue 18, eighth session: the output frames' shortcuts give the bits of the plain formulas
(the distance transform, the second differences, the per-cell calibration, the count expert,
the pass tally's free grid and the fusion memo)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.ndimage import distance_transform_edt as _scipy_edt

from hfrecon import expert_calibration, fusion, fusion_memo
from hfrecon.counts import PassTally
from hfrecon.distance import distance_to_zero
from hfrecon.meshing import _diff, ridge_field, ridge_thin
from hfrecon.types import GridSpec


def distance_transform_edt(grid) -> np.ndarray:
    return np.asarray(_scipy_edt(grid), np.float64)


@pytest.mark.parametrize("seed", range(6))
def test_distance_to_zero_is_scipys_bit_for_bit(seed):
    rng = np.random.default_rng(seed)
    shape = tuple(int(n) for n in rng.integers(1, 24, 3))
    grid = rng.random(shape) > [0.5, 0.9, 0.99, 0.999, 0.3, 0.95][seed]
    grid.flat[rng.integers(grid.size)] = False  # at least one zero
    assert np.array_equal(distance_to_zero(grid), distance_transform_edt(grid))


def test_distance_to_zero_without_a_zero_is_scipys():
    grid = np.ones((4, 5, 6), bool)
    assert np.array_equal(distance_to_zero(grid), distance_transform_edt(grid))
    float_grid = np.where(np.arange(60).reshape(3, 4, 5) % 7 == 0, 0.0, 0.3)
    assert np.array_equal(distance_to_zero(float_grid), distance_transform_edt(float_grid))


def test_diff_is_np_gradient_at_points_edges_included():
    rng = np.random.default_rng(1)
    f = rng.normal(size=(2, 5, 7))
    at = np.argwhere(np.ones(f.shape, bool))
    for axis in range(3):
        want = np.gradient(f, axis=axis)[tuple(at.T)]
        assert np.array_equal(_diff(f, at, axis), want)


def test_ridge_thin_field_on_its_box_is_the_whole_grids():
    rng = np.random.default_rng(2)
    grid = np.full((30, 26, 20), 0.3, np.float32)
    grid[8:20, 6:18, 5:12] = rng.uniform(0.45, 0.99, (12, 12, 7)).astype(np.float32)
    region = np.zeros(grid.shape, bool)
    region[5:25, 4:22, 3:16] = True
    whole = ridge_thin(grid, 0.6, 1.2, region, ridge_field(grid, "logit"))
    assert np.array_equal(ridge_thin(grid, 0.6, 1.2, region, space="logit"), whole)
    assert np.array_equal(
        ridge_thin(grid, 0.6, 1.2, region), ridge_thin(grid, 0.6, 1.2, region, grid)
    )


def test_calibration_of_the_known_cells_is_the_formula():
    rng = np.random.default_rng(3)
    p = rng.uniform(0, 1, (20, 20, 20)).astype(np.float32)
    p[rng.random(p.shape) < 0.6] = 0.5
    p[0, 0, :3] = [0.0, 1.0, np.nan]
    q = np.clip(p.astype(np.float64), 1e-7, 1 - 1e-7)
    want = (1.0 / (1.0 + np.exp(-4.0 * np.log(q / (1.0 - q))))).astype(np.float32)
    want[p == 0.5] = 0.5
    got = expert_calibration.calibrate(p, 4.0, 0.0, np.ones(p.shape, bool))
    assert got.dtype == np.float32 and np.array_equal(got, want, equal_nan=True)


def test_count_expert_is_the_formula():
    hits = np.zeros((10, 10, 10))
    hits[2:5, 3:7, 1] = [1.0, 2.5, 7.0, 0.25]
    want = (1.0 - np.exp(-hits / 1.5)).astype(np.float32)
    assert np.array_equal(fusion.count_expert(hits, 1.5), want)


def test_free_grid_is_exp_of_the_passes_everywhere():
    region = GridSpec(np.array([0.05, 0.05, 0.05]), 0.1, (8, 6, 5))
    R = np.diag([1.0, -1.0, 1.0, 1.0])
    R[1, 3] = 0.6  # the mirror plane y = 0.3: the region onto itself
    tally = PassTally(region, 0.3, R, cells=10.0)
    tally._passes[...] = np.random.default_rng(4).integers(0, 40, region.shape)
    spec = GridSpec(np.array([-0.25, -0.15, -0.05]), 0.1, (14, 11, 9))
    want = np.exp(-tally.passes(spec) / 10.0).astype(np.float32)
    assert np.array_equal(tally.free(spec), want)
    assert tally.passes(spec)[3:11, 2:8, 1:6].sum() == 2 * tally._passes.sum()


def _experts(rng, n):
    return {
        "hilbert": rng.choice([0.5, 0.2, 0.8], n).astype(np.float32) * rng.uniform(0.9, 1.1, n),
        "mirror": rng.uniform(0, 1, n).astype(np.float32),
        "prior": rng.uniform(0, 1, n).astype(np.float32),
        "counts": np.where(rng.random(n) < 0.2, rng.uniform(0, 1, n), 0).astype(np.float32),
        "free": rng.uniform(0, 1, n).astype(np.float32),
    }


def test_fusion_memo_gives_a_fresh_evaluations_bits():
    rng = np.random.default_rng(5)
    rule = fusion.PriorWeightedFloor(with_prior=0.5, without_prior=0.35, mirror_weight=4.0,
                                     free_floor=0.05, free_temper=0.25, free_temper_power=3.0,
                                     free_temper_occupied=True).for_prior_weight(1.0)  # fmt: skip
    owner = np.ones(3, bool)
    present = _experts(rng, 5000)
    first = fusion_memo.apply(rule, present, owner, fusion._PER_CELL)
    assert np.array_equal(first, rule(present))
    for name in ("hilbert", "counts", "prior"):
        present = dict(present)
        present[name] = present[name].copy()
        present[name][rng.random(5000) < 0.1] *= np.float32(0.7)
        got = fusion_memo.apply(rule, present, owner, fusion._PER_CELL)
        assert np.array_equal(got, rule(present))
    other = fusion.make_rule("counts_x_fused", count_floor=0.35, mirror_weight=4.0)
    assert np.array_equal(fusion_memo.apply(other, present, owner, fusion._PER_CELL),
                          other(present))  # fmt: skip


def test_fusion_memo_leaves_unknown_rules_alone():
    calls = []

    def rule(experts):
        calls.append(1)
        return experts["hilbert"].astype(np.float64)

    assert fusion_memo.rule_key(rule, fusion._PER_CELL) is None
    present = {"hilbert": np.full(4, 0.25, np.float32)}
    owner = np.ones(1, bool)
    fusion_memo.apply(rule, present, owner, fusion._PER_CELL)
    fusion_memo.apply(rule, present, owner, fusion._PER_CELL)
    assert len(calls) == 2


def test_fusion_memo_goes_with_its_mask():
    rule = fusion.poe
    owner = np.ones(7, bool)
    fusion_memo.apply(rule, {"hilbert": np.full(3, 0.7, np.float32)}, owner, fusion._PER_CELL)
    key = id(owner)
    assert key in fusion_memo._MEMOS
    del owner
    assert key not in fusion_memo._MEMOS


def test_voxel_cloud_keeps_the_first_point_of_each_voxel_as_a_set_would():
    from hfrecon.workspace import VoxelCloud

    rng = np.random.default_rng(6)
    cloud, seen, kept = VoxelCloud(0.1), set(), []
    for step in range(40):  # the table grows from 4096 slots several times
        pts = rng.normal(size=(int(rng.integers(0, 900)), 3)) * 2 + [0.05 * step, 0, 0]
        fresh = cloud.add(pts)
        want = []
        for p in pts:
            key = tuple(np.floor(p / 0.1).astype(np.int64))
            if key not in seen:
                seen.add(key)
                want.append(p)
        kept += want
        assert np.array_equal(fresh, np.asarray(want).reshape(-1, 3))
    assert len(cloud) == len(seen) and np.array_equal(cloud.points(), np.asarray(kept))
