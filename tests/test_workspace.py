"""hfrecon.workspace helpers whose speed-ups (issue 18) must not change a bit of the output."""

import numpy as np
import pytest
from scipy.ndimage import map_coordinates

from hfrecon.types import GridSpec
from hfrecon.workspace import VoxelCloud, coarse_spec, upsample


def _reference_upsample(grid, coarse, fine):
    """What `upsample` computed before issue 18: one spline evaluation per fine cell."""
    axes = [
        (fine.origin[a] - coarse.origin[a] + fine.resolution * np.arange(fine.shape[a]))
        / coarse.resolution
        for a in range(3)
    ]
    coords = np.meshgrid(*axes, indexing="ij")
    out = map_coordinates(np.asarray(grid, np.float32), coords, order=1, mode="nearest")
    return out.astype(np.float32)


@pytest.mark.parametrize("seed", range(12))
def test_upsample_is_bit_identical_to_map_coordinates(seed):
    rng = np.random.default_rng(seed)
    res = float(rng.choice([0.05, 0.1, 0.2]))
    fine = GridSpec(rng.normal(0, 10, 3), res, tuple(int(n) for n in rng.integers(1, 40, 3)))
    coarse = coarse_spec(fine, float(rng.choice([0.3, 0.77, 1.0, 2.5])))
    grid = rng.random(coarse.shape).astype(np.float32)
    grid[grid < 0.4] = 0.0  # the sparse grid's zeros
    got = upsample(grid, coarse, fine)
    assert got.dtype == np.float32 and got.shape == fine.shape
    np.testing.assert_array_equal(got, _reference_upsample(grid, coarse, fine))


def test_voxel_cloud_keeps_the_first_point_per_voxel_in_arrival_order():
    rng = np.random.default_rng(0)
    cloud = VoxelCloud(0.5)
    seen: dict[tuple, np.ndarray] = {}
    order = []
    for _ in range(20):
        pts = rng.normal(0, 2, (200, 3))
        fresh = cloud.add(pts)
        want = []
        for p in pts:
            key = tuple(np.floor(p / 0.5).astype(int))
            if key not in seen:
                seen[key] = p
                want.append(p)
        np.testing.assert_array_equal(fresh, np.array(want).reshape(-1, 3))
        order += want
    assert len(cloud) == len(seen)
    np.testing.assert_array_equal(cloud.points(), np.array(order))
