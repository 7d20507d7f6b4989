"""The numba trilinear interpolation (hfrecon.out_kernels) gives scipy's map_coordinates(order=1,
mode="nearest") bits inside the grid, and its callers send everything else to scipy."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.ndimage import map_coordinates

from hfrecon import out_kernels
from hfrecon.meshing import _trilinear
from hfrecon.types import GridSpec
from hfrecon.workspace import upsample


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_lattice_and_points_are_scipys_bits(dtype):
    rng = np.random.default_rng(3)
    for _ in range(40):
        shape = tuple(int(n) for n in rng.integers(2, 9, 3))
        v = (rng.normal(size=shape) * 10.0 ** rng.integers(-3, 3)).astype(dtype)
        axes = [  # random, every node, both ends and a hair below the last
            np.concatenate([rng.uniform(0, n - 1, 20), np.arange(n), [n - 1, n - 1 - 1e-12, 0.0]])
            for n in shape
        ]
        assert out_kernels.inside_lattice(shape, axes)
        want = map_coordinates(v, np.meshgrid(*axes, indexing="ij"), order=1, mode="nearest")
        got = out_kernels.trilinear_lattice(v, *axes).astype(dtype)
        assert got.tobytes() == want.tobytes()
        pts = np.stack([rng.uniform(0, n - 1, 300) for n in shape])
        want = map_coordinates(v, pts, order=1, mode="nearest")
        assert out_kernels.trilinear_points(v, pts).astype(dtype).tobytes() == want.tobytes()


def test_outside_the_grid_goes_to_scipy():
    shape = (4, 5, 6)
    inside = [np.array([0.0, 2.5]), np.array([4.0]), np.array([1.0])]
    assert out_kernels.inside_lattice(shape, inside)
    assert not out_kernels.inside_lattice(shape, [np.array([-1e-9]), *inside[1:]])
    assert not out_kernels.inside_lattice(shape, [inside[0], np.array([4.0001]), inside[2]])
    assert not out_kernels.inside_lattice(shape, [inside[0], inside[1], np.array([np.nan])])
    assert not out_kernels.inside_lattice((4, 5, 1), [inside[0], inside[1], np.array([0.0])])
    rng = np.random.default_rng(4)
    s = rng.normal(size=shape)
    coords = np.stack([rng.uniform(-2, n + 1, 200) for n in shape])  # off the grid too
    want = map_coordinates(s, coords, order=1, mode="nearest")
    assert _trilinear(s, coords).tobytes() == want.tobytes()
    coords = np.stack([rng.uniform(0, n - 1, 200) for n in shape])
    want = map_coordinates(s, coords, order=1, mode="nearest")
    assert _trilinear(s, coords).tobytes() == want.tobytes()


def test_upsample_is_map_coordinates_of_the_centres():
    rng = np.random.default_rng(5)
    coarse = GridSpec(np.array([0.3, -1.0, 2.0]), 1.0, (7, 5, 4))
    grid = rng.random(coarse.shape).astype(np.float32)
    for fine in (
        GridSpec(np.array([0.3, -1.0, 2.0]), 0.1, (61, 41, 31)),  # inside: the kernel
        GridSpec(np.array([0.0, -1.5, 1.5]), 0.1, (80, 60, 50)),  # beyond the coarse ends
    ):
        axes = [
            (fine.origin[a] - coarse.origin[a] + fine.resolution * np.arange(fine.shape[a]))
            / coarse.resolution
            for a in range(3)
        ]
        want = map_coordinates(grid, np.meshgrid(*axes, indexing="ij"), order=1, mode="nearest")
        got = upsample(grid, coarse, fine)
        assert got.dtype == np.float32 and got.tobytes() == want.astype(np.float32).tobytes()
