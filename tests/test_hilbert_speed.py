"""Issue 18's speed-ups of the Hilbert map keep its bits: the block hash spreads every coordinate
of a block key; the free samples' kernel computes numpy's expression exactly."""

import numpy as np
import pytest

from hfrecon.mapping import _kernels as K
from hfrecon.mapping import _learn as L
from hfrecon.mapping.anchors import AnchorStore


def _longest_run(occupied: np.ndarray) -> int:
    best = run = 0
    for o in np.concatenate([occupied, occupied]):  # the table wraps around
        run = run + 1 if o else 0
        best = max(best, run)
    return min(best, len(occupied))


def test_blocks_along_each_axis_do_not_cluster_in_the_table():
    for axis in range(3):
        store = AnchorStore(0.1)
        cells = np.zeros((96, 3), np.int64)
        cells[:, axis] = 8 * np.arange(96) - 400  # one cell in each of 96 blocks on a line
        store.insert_cells(cells)
        assert store.n_blocks == 96 and store.size == 96
        occupied = store.keys != K.EMPTY
        # a multiplicative hash masked to its low bits ignored x: one run of 96 slots
        assert _longest_run(occupied) <= 12, axis
        # and every anchor is found again: the features of the anchor centres hold themselves
        idx, val = store.features(store.centres(), np.eye(3) * 100.0, 27, 0)
        assert np.all((idx == np.arange(96)[:, None]).any(axis=1))


def test_free_samples_kernel_equals_the_numpy_expression_bit_for_bit():
    rng = np.random.default_rng(4)
    o = rng.normal(size=3) * 30.0
    d = rng.normal(size=(700, 3)) * rng.uniform(0.1, 40.0, size=(700, 1))
    r = np.linalg.norm(d, axis=1)
    start = rng.uniform(0.0, 1.0, 700) * r
    length = np.where(rng.random(700) < 0.1, 0.0, r - start)
    n = np.floor(1.3 * length + rng.random(700)).astype(np.int64)
    u = rng.random(int(n.sum()))
    ray = np.repeat(np.arange(len(r)), n)
    j = np.arange(len(u)) - (np.cumsum(n) - n)[ray]
    t = start[ray] + (j + u) / n[ray] * length[ray]
    expected = o + d[ray] / r[ray, None] * t[:, None]
    pts, got_ray = L.along_rays(o, d, r, start, length, n, u)
    np.testing.assert_array_equal(got_ray, ray)
    assert pts.tobytes() == expected.tobytes()


@pytest.mark.parametrize(
    ("norm", "adagrad", "l1_ratio", "weighted"),
    [(0, False, 0.0, False), (1, True, 0.5, True), (0, False, 0.5, True), (1, False, 0.0, False)],
)
def test_sgd_with_features_on_the_fly_gives_the_same_weights(norm, adagrad, l1_ratio, weighted):
    rng = np.random.default_rng(7)
    X = np.concatenate([rng.normal(size=(900, 3)), rng.normal(size=(600, 3)) * 3.0])
    y = (np.arange(len(X)) < 900).astype(np.float64)
    store = AnchorStore(0.1)
    store.insert(X[:900])
    store.insert_sparse(X[900:])
    M = np.diag([1 / 0.15**2, 1 / 0.12**2, 1 / 0.2**2])
    M[0, 1] = M[1, 0] = 3.0 if norm else 0.0  # a full L too
    sw = rng.uniform(0.1, 1.0, len(X)) if weighted else np.zeros(0)
    orders = rng.permutation(len(X))[None]
    out = []
    for fused in (False, True):
        n = store.size
        w, acc, grad = np.full(n, -0.2), np.zeros(n), np.zeros(n)
        mark = np.zeros(n, np.bool_)
        rest = (y, sw, orders, w, acc, grad, mark, 0.5, adagrad, 1e-3, l1_ratio, 256)
        if fused:
            L.sgd_hash(X, store.spacing, M, store.cutoff**2, norm, *store.lookup(), *rest)
        else:
            L.sgd(*store.features(X, M, 27, norm), *rest)
        out.append(w)
    assert np.any(out[0] != -0.2)
    assert out[0].tobytes() == out[1].tobytes()
