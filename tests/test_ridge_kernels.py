"""Issue 18, eleventh session: the ridge test without LAPACK (hfrecon.ridge_kernels) gives the
bits of the eigh formula: the Hessians are np.gradient's, every decided cell is eigh's answer,
and `ridge_thin` returns the same grid whether the kernel decides or numpy's eigh does."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.ndimage import gaussian_filter

from hfrecon import meshing
from hfrecon import ridge_kernels as rk
from hfrecon.meshing import _off_ridge, ridge_field, ridge_thin


def _dense_hessians(s: np.ndarray, cand: np.ndarray) -> np.ndarray:
    grad = np.gradient(s)
    at = tuple(cand.T)
    H = np.empty((len(cand), 3, 3))
    for i in range(3):
        g = np.gradient(grad[i])
        for j in range(3):
            H[:, i, j] = g[j][at]
    return 0.5 * (H + H.transpose(0, 2, 1))


@pytest.mark.parametrize("shape", [(2, 5, 7), (9, 3, 6), (12, 11, 10)])
def test_hessians_are_np_gradients_bit_for_bit_edges_included(shape):
    rng = np.random.default_rng(sum(shape))
    s = rng.normal(size=shape)
    cand = np.argwhere(np.ones(shape, bool))
    assert np.array_equal(rk.hessians(s, cand), _dense_hessians(s, cand))


def _fields():
    rng = np.random.default_rng(5)
    rough = rng.normal(size=(20, 18, 16))
    yield rough  # Hessians of every kind, ties only by chance
    yield gaussian_filter(rough, 1.5)  # what ridge_thin tests: a smoothed field
    flat = np.zeros((10, 10, 10))
    flat[3:7, 3:7, 3:7] = 1.0  # exact zero Hessians, equal eigenvalues, ties along axes
    yield flat
    yy, xx, zz = np.meshgrid(*(np.arange(14.0),) * 3, indexing="ij")
    yield -((xx - 6.5) ** 2)  # a slab: two zero eigenvalues, the third < 0 exactly
    yield -((xx - 6.0) ** 2 + (yy - 7.0) ** 2 + (zz - 6.0) ** 2)  # -2 I: a triple eigenvalue


@pytest.mark.parametrize("index", range(5))
def test_every_decided_cell_is_eighs_answer(index):
    s = list(_fields())[index]
    pad = 2
    inner = np.zeros(s.shape, bool)
    inner[pad:-pad, pad:-pad, pad:-pad] = True
    cand = np.argwhere(inner)
    hs = rk.hessians(s, cand)
    got = rk.decide(s, cand, hs)
    want = _off_ridge(s, cand, hs)
    decided = got != rk.UNSURE
    assert np.array_equal(got[decided] == rk.OFF, want[decided])
    if index == 1:  # a smooth field: (nearly) every cell decided here
        assert decided.mean() > 0.99
    if index == 4:  # a triple eigenvalue has no eigenvector to bound: left to eigh
        assert not decided.all()


def test_ridge_thin_is_the_same_when_eigh_decides_every_cell(monkeypatch):
    rng = np.random.default_rng(7)
    grid = np.full((30, 26, 20), 0.3, np.float32)
    grid[8:20, 6:18, 5:12] = rng.uniform(0.45, 0.99, (12, 12, 7)).astype(np.float32)
    region = np.zeros(grid.shape, bool)
    region[5:25, 4:22, 3:16] = True
    for space in ("p", "logit"):
        fast = ridge_thin(grid, 0.6, 1.2, region, space=space)
        monkeypatch.setattr(rk, "decide", lambda s, c, h: np.full(len(c), rk.UNSURE, np.int8))
        slow = ridge_thin(grid, 0.6, 1.2, region, space=space)
        monkeypatch.undo()
        assert np.array_equal(fast, slow)
        assert not np.array_equal(fast, grid)  # some cells were squeezed


def test_ridge_thin_is_the_dense_eigh_definition():
    rng = np.random.default_rng(8)
    grid = np.full((24, 22, 18), 0.2, np.float32)
    grid[5:19, 4:18, 4:14] = rng.uniform(0.4, 1.0, (14, 14, 10)).astype(np.float32)
    sigma, level = 1.0, 0.65
    s = gaussian_filter(ridge_field(grid, "logit").astype(np.float64), sigma)  # type: ignore[union-attr]
    cand = np.argwhere(grid > 0.5)
    val, vec = np.linalg.eigh(_dense_hessians(s, cand))
    n = vec[:, :, 0]
    here = s[tuple(cand.T)]
    ahead = meshing._trilinear(s, (cand + n).T)
    behind = meshing._trilinear(s, (cand - n).T)
    off = ~((val[:, 0] < 0) & (here >= ahead) & (here >= behind))
    want = grid.copy()
    idx = tuple(cand[off].T)
    want[idx] = 0.5 + (level - 0.5) * (want[idx] - 0.5) / 0.5
    assert np.array_equal(ridge_thin(grid, level, sigma, space="logit"), want)


def test_a_zero_hessian_is_off_as_with_eigh():
    s = np.ones((5, 5, 5))
    cand = np.array([[2, 2, 2]])
    hs = rk.hessians(s, cand)
    assert not hs.any()
    assert rk.decide(s, cand, hs)[0] == rk.OFF and _off_ridge(s, cand, hs)[0]
