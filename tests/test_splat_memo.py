"""Issue 18, eleventh session: the Hilbert grid summed again only where the anchors changed
(hfrecon.mapping._splat) has `_learn.splat_grid`'s bits, whatever changed between two grids."""

from __future__ import annotations

import gc

import numpy as np
import pytest

from hfrecon.config import HilbertConfig
from hfrecon.mapping import HilbertMap, Params
from hfrecon.mapping import _learn as L
from hfrecon.mapping import _splat as S
from hfrecon.types import GridSpec


class Store:
    """What `_splat.grid` reads of an AnchorStore: append-only cells, their count, spacing."""

    def __init__(self, spacing: float, cutoff: float):
        self.cells = np.zeros((0, 3), np.int64)
        self.size, self.spacing, self.cutoff = 0, spacing, cutoff

    def add(self, cells: np.ndarray) -> None:
        self.cells = np.concatenate([self.cells[: self.size], cells]).astype(np.int64)
        self.size = len(self.cells)


M = np.diag([44.4, 40.0, 52.0]).astype(np.float64)
M[0, 1] = M[1, 0] = 3.0


def _plain(store, w, origin, res, shape, norm, readout):
    args = (store.cells, store.size, store.spacing, w, M, store.cutoff**2, origin, res, shape)
    return L.splat_grid(*args, norm, *readout)


def _same(store, w, origin, res, shape, norm=0, readout=(0.0, 0.0)):
    got = S.grid(store, w, M, origin, res, shape, norm, *readout)
    want = _plain(store, w, origin, res, shape, norm, readout)
    assert got.dtype == np.float32 and np.array_equal(got.view(np.uint32), want.view(np.uint32))
    return got


@pytest.mark.parametrize("norm, readout", [(0, (0.0, 0.0)), (1, (-0.4, 0.1))])
def test_every_kind_of_change_gives_the_plain_splats_bits(norm, readout):
    rng = np.random.default_rng(norm)
    store = Store(0.1, 0.15)
    origin, res = np.array([-1.25, -1.05, -0.838]), 0.1
    shape = np.array([26, 22, 18], np.int64)
    first = np.unique(rng.integers(-10, 10, (600, 3)), axis=0)
    store.add(first)
    w = rng.normal(size=4 * store.size)  # a longer array than the anchors, as the map's
    _same(store, w, origin, res, shape, norm, readout)  # first grid: every cell
    for share in (0.02, 0.3, 0.9, 0.0):  # resummed at a few cells, at many, all (> 0.5), none
        change = rng.random(store.size) < share
        w[: store.size][change] += rng.normal(size=change.sum())
        _same(store, w, origin, res, shape, norm, readout)
    fresh = np.unique(rng.integers(-12, 12, (300, 3)), axis=0)
    seen = {tuple(c) for c in store.cells}
    store.add(np.array([c for c in fresh if tuple(c) not in seen][:40]))  # new anchors
    _same(store, w, origin, res, shape, norm, readout)
    _same(store, w, origin, res, shape, 1 - norm, (0.2, 0.0))  # another read-out
    _same(store, w, origin + 0.03, res, shape, norm, readout)  # another lattice: all again
    store.cells = store.cells[::-1].copy()  # not the cells it summed: all again
    _same(store, w, origin + 0.03, res, shape, norm, readout)


def test_the_memo_goes_with_its_store():
    store = Store(0.1, 0.15)
    store.add(np.array([[0, 0, 0], [1, 0, 0]]))
    _same(store, np.ones(2), np.zeros(3), 0.1, np.array([4, 4, 4], np.int64))
    key = id(store)
    assert key in S._MEMOS
    del store
    gc.collect()
    assert key not in S._MEMOS


def test_an_empty_store_is_unknown_everywhere():
    store = Store(0.1, 0.15)
    g = _same(store, np.zeros(0), np.zeros(3), 0.1, np.array([3, 4, 5], np.int64))
    assert np.all(g == 0.5)


def test_a_maps_grids_between_updates_are_the_plain_splats():
    hm = HilbertMap(Params.from_config(HilbertConfig()), seed=0)
    rng = np.random.default_rng(3)
    spec = GridSpec(origin=np.array([-1.63, -1.61, -0.6]), resolution=0.07, shape=(47, 46, 45))
    st = hm._store
    for k in range(4):
        o = np.array([3.0, 0.2 * k, 1.0])
        hits = rng.normal([0.0, 0.3 * k - 0.4, 1.0], 0.3, (400, 3))
        hm.update(o, hits)
        got = hm.query_grid(spec)
        w, readout = hm._read()
        origin = np.asarray(spec.origin, np.float64)
        args = (st.cells, st.size, st.spacing, w, hm._M, st.cutoff**2, origin, spec.resolution)
        want = L.splat_grid(*args, np.asarray(spec.shape, np.int64), hm._norm, *readout)
        assert np.array_equal(got.view(np.uint32), want.view(np.uint32))
