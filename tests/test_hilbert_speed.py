"""Issue 18's speed-ups of the Hilbert map keep its bits: the block hash spreads every coordinate
of a block key; the free samples' kernel computes numpy's expression exactly."""

import numpy as np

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
