"""Issue 18 (tally-17): marching cubes of the grid cut past its last cell above the level on
each high side (`meshing._high_cut`) gives the whole grid's mesh bit for bit."""

import numpy as np
import pytest
from skimage.measure import marching_cubes as skimage_mc

from hfrecon import meshing
from hfrecon.types import GridSpec


def _whole(grid, spec, level, mask=None):
    """The uncut path (e70d4fb's `marching_cubes`): skimage on the whole padded grid."""
    iso = float(level) + meshing.LEVEL_EPS
    vol = np.pad(grid, 1, constant_values=0.0)
    cubes = None
    if mask is not None:
        m = np.pad(mask, 1, constant_values=False)
        cubes = np.zeros_like(m)
        cubes[1:, 1:, 1:] = m[1:, 1:, 1:]
        for dx, dy, dz in np.ndindex(2, 2, 2):
            sl = (slice(1 - dx, m.shape[0] - dx), slice(1 - dy, m.shape[1] - dy),
                  slice(1 - dz, m.shape[2] - dz))  # fmt: skip
            cubes[1:, 1:, 1:] &= m[sl]
    v, f, _, _ = skimage_mc(vol, level=iso, spacing=(spec.resolution,) * 3, mask=cubes)
    v = v.astype(np.float64) - spec.resolution + np.asarray(spec.origin, np.float64)
    return v, np.ascontiguousarray(f[:, ::-1], dtype=np.int64)


def _grid(seed, shape, hi):
    """Smooth blobs above 0.6 in the cells below `hi`, noise under 0.6 (not 0) everywhere."""
    rng = np.random.default_rng(seed)
    g = rng.uniform(0.0, 0.59, shape).astype(np.float32)
    idx = np.indices(shape).reshape(3, -1).T
    for _ in range(4):
        c = rng.uniform([2, 2, 2], np.asarray(hi) - 3)
        r = rng.uniform(1.5, 4.0)
        d = np.linalg.norm(idx - c, axis=1).reshape(shape)
        g = np.maximum(g, (0.95 * np.exp(-((d / r) ** 2))).astype(np.float32))
    return g


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("with_mask", [False, True])
def test_the_cut_grid_gives_the_whole_grids_mesh(seed, with_mask):
    shape = (37, 29, 41)
    hi = [(20, 25, 18), (30, 12, 39), (37, 29, 41), (10, 10, 10), (36, 8, 22), (9, 28, 40)][seed]
    grid = _grid(seed, shape, hi)
    spec = GridSpec(np.array([-1.234, 0.517, -3.01]), 0.1, shape)
    mask = None
    if with_mask:
        mask = np.zeros(shape, bool)
        mask[3:33, 2:27, 4:38] = True
    cut = meshing._high_cut(grid > 0.6 + meshing.LEVEL_EPS)
    stops = [s.stop for s in cut]
    got = meshing.marching_cubes(grid, spec, 0.6, mask)
    want_v, want_f = _whole(grid, spec, 0.6, mask)
    assert len(want_f) > 100
    assert got.vertices.dtype == want_v.dtype and got.vertices.tobytes() == want_v.tobytes()
    assert got.faces.tobytes() == want_f.tobytes()
    if seed in (0, 1, 3):
        assert stops != list(shape)  # the cut is taken on these grids


def test_a_cut_is_one_cell_past_the_last_cell_above():
    above = np.zeros((10, 8, 6), bool)
    above[2, 3, 1] = above[4, 1, 5] = True
    assert meshing._high_cut(above) == (slice(0, 6), slice(0, 5), slice(0, 6))
