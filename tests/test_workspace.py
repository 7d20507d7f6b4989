"""hfrecon.workspace: the accumulated voxel cloud."""

import numpy as np

from hfrecon.workspace import VoxelCloud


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
