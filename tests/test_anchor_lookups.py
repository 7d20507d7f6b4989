"""Issue 18, thirteenth pass: the anchor store's presence bits, the sparse insertion's near test
(the own block first, the other blocks only when reached) and the Bayesian step's lazily looked
up blocks give the anchors, ids and features of the code before, bit for bit."""

import numpy as np
from numba import njit

from hfrecon.mapping import _bayes as B
from hfrecon.mapping import _kernels as K
from hfrecon.mapping import _scan as S
from hfrecon.mapping.anchors import AnchorStore


def _reference_insert(present: dict, order: list, cells: np.ndarray, sparse: bool) -> None:
    """The rule in plain Python: a cell gets the next id if it has none (sparse: if none of
    its 27 cells has one)."""
    for c in map(tuple, cells.tolist()):
        if c in present:
            continue
        if sparse:
            near = (
                (c[0] + a, c[1] + b, c[2] + d) in present
                for a in (-1, 0, 1)
                for b in (-1, 0, 1)
                for d in (-1, 0, 1)
            )
            if any(near):
                continue
        present[c] = len(order)
        order.append(c)


def _cells(rng, n):
    """Cells clustered on block faces, edges and corners (multiples of 8), both signs."""
    base = 8 * rng.integers(-3, 4, (n, 3))
    return base + rng.integers(-2, 2, (n, 3))


def test_sparse_and_dense_insertion_give_the_reference_anchors_in_order():
    rng = np.random.default_rng(7)
    store, present, order = AnchorStore(0.1), {}, []
    for step in range(60):
        sparse = step % 3 != 0
        cells = _cells(rng, int(rng.integers(50, 400)))
        if step % 7 == 0:  # a run along a ray: repeated cells one after the other
            cells = np.repeat(cells, 2, axis=0)
        added = store.insert_cells(cells, sparse=sparse)
        before = len(order)
        _reference_insert(present, order, cells, sparse)
        assert added == len(order) - before
    n = store.size
    assert n == len(order) and n > 4096 and store.n_blocks > 64  # the stores grew
    assert np.array_equal(store.cells[:n], np.array(order))
    # the presence bits are the blocks' ids >= 0, cell for cell
    bits = store.bits[: store.n_blocks]
    unpacked = (bits[:, :, None] >> np.arange(64, dtype=np.uint64)) & np.uint64(1)
    assert np.array_equal(unpacked.reshape(store.n_blocks, -1) == 1, store.blocks[: len(bits)] >= 0)


@njit
def _both(X, s, M, diag, c2, keys, vals, blocks):
    """`_kernels._hash_all` (its block cache in data order) and `_bayes._features` per point."""
    n = X.shape[0]
    ids = np.full((2, n, 27), -1, np.int32)
    vs = np.zeros((2, n, 27))
    cnt = np.zeros((2, n), np.int64)
    cache = K.new_cache()
    found = np.empty(8, np.int64)
    ax = np.empty((3, 3, 3))
    done = np.zeros((3, 3), np.bool_)
    tv = np.empty(27)
    ti = np.empty(27, np.int32)
    for i in range(n):
        m = K._hash_all(X[i], s, M, diag, c2, keys, vals, blocks, tv, ti, cache, ax)
        cnt[0, i] = m
        ids[0, i, :m], vs[0, i, :m] = ti[:m], tv[:m]
        m = B._features(X[i], s, M, diag, c2, keys, vals, blocks, tv, ti, found, ax, done)
        cnt[1, i] = m
        ids[1, i, :m], vs[1, i, :m] = ti[:m], tv[:m]
    return cnt, ids, vs


def test_the_bayesian_steps_features_are_those_of_the_hash_scan():
    rng = np.random.default_rng(3)
    store = AnchorStore(0.1)
    store.insert_cells(_cells(rng, 3000))
    # points near the anchors (block corners included), and far from any
    X = np.concatenate(
        [(_cells(rng, 4000) + rng.random((4000, 3))) * 0.1, rng.normal(0, 5, (300, 3))]
    )
    rng.shuffle(X)
    for M in (
        np.eye(3) / 0.15**2,
        np.array([[40.0, 5.0, 0.0], [5.0, 30.0, 2.0], [0.0, 2.0, 50.0]]),
    ):
        diag = bool(M[0, 1] == 0.0 and M[0, 2] == 0.0 and M[1, 2] == 0.0)
        cnt, ids, vs = _both(X, 0.1, M, diag, store.cutoff**2, *store.lookup())
        assert np.array_equal(cnt[0], cnt[1]) and cnt[0].sum() > 4000
        assert np.array_equal(ids[0], ids[1])
        assert vs[0].tobytes() == vs[1].tobytes()


# -- issue 18, fourteenth pass: the features from the presence bits, the one-call insertion ----


@njit
def _bits_and_scan(X, s, M, c2, keys, vals, blocks, bits):
    """`_bayes._features` and `_scan.features_bits` per point: counts, ids, values."""
    n = X.shape[0]
    ids = np.full((2, n, 27), -1, np.int32)
    vs = np.zeros((2, n, 27))
    cnt = np.zeros((2, n), np.int64)
    found = np.empty(8, np.int64)
    ax = np.empty((3, 3, 3))
    done = np.zeros((3, 3), np.bool_)
    tv = np.empty(27)
    ti = np.empty(27, np.int32)
    for i in range(n):
        m = B._features(X[i], s, M, True, c2, keys, vals, blocks, tv, ti, found, ax, done)
        cnt[0, i] = m
        ids[0, i, :m], vs[0, i, :m] = ti[:m], tv[:m]
        m = S.features_bits(X[i], s, M, c2, keys, vals, blocks, bits, tv, ti, found, ax)
        cnt[1, i] = m
        ids[1, i, :m], vs[1, i, :m] = ti[:m], tv[:m]
    return cnt, ids, vs


def test_the_features_from_the_presence_bits_are_the_scans():
    """Every anchor in reach in the scan order with the same value bits: points in cells at
    block faces, edges and corners of both signs (the 27 cells in 1-8 blocks), next to no
    block, with 0 and with many anchors in reach; three diagonal length scales (the cut-off
    cuts differently)."""
    rng = np.random.default_rng(11)
    store = AnchorStore(0.1)
    store.insert_cells(_cells(rng, 6000))
    dense = np.stack(np.meshgrid(*[np.arange(-5, 5)] * 3, indexing="ij"), -1).reshape(-1, 3)
    store.insert_cells(dense + np.array([16, -8, 8]))  # every cell: up to 19 anchors in reach
    X = np.concatenate(
        [
            (_cells(rng, 6000) + rng.random((6000, 3))) * 0.1,
            (dense + np.array([16, -8, 8]) + rng.random((1000, 3))) * 0.1,
            rng.normal(0, 5, (500, 3)),
        ]
    )
    for ls in (0.15, 0.1, 0.3):
        M = np.eye(3) / ls**2
        cnt, ids, vs = _bits_and_scan(X, 0.1, M, store.cutoff**2, *store.lookup(), store.bits)
        assert np.array_equal(cnt[0], cnt[1]) and np.array_equal(ids[0], ids[1])
        assert vs[0].tobytes() == vs[1].tobytes()
        assert (cnt[0] == 0).sum() > 300 and (cnt[0] >= 8).sum() > 300 and cnt[0].max() >= 15


def test_the_one_call_insertion_gives_the_anchors_of_the_two_calls():
    """`insert_labelled(X, y)` against `insert(X[y == 1])` + `insert_sparse(X[y != 1])`: the
    same anchors in the same order frame after frame, through the stores' growth (from
    their first sizes), with runs of points in one cell and labels interleaved."""
    rng = np.random.default_rng(5)
    one, two = AnchorStore(0.1), AnchorStore(0.1)
    for _ in range(40):
        n = int(rng.integers(100, 900))
        X = (_cells(rng, n) + rng.random((n, 3))) * 0.1
        X = np.repeat(X, rng.integers(1, 3, n), axis=0)  # repeated points: the same cell
        y = (rng.random(len(X)) < 0.3).astype(np.float64)
        added = one.insert_labelled(X, y)
        assert added == two.insert(X[y == 1.0]) + two.insert_sparse(X[y != 1.0])
    n = one.size
    assert n == two.size > 4096 and one.n_blocks == two.n_blocks > 64
    assert np.array_equal(one.cells[:n], two.cells[:n])
    nb = one.n_blocks
    assert np.array_equal(one.blocks[:nb], two.blocks[:nb])
    assert np.array_equal(one.bits[:nb], two.bits[:nb])
