"""Issue 18's speed-ups of the Hilbert map keep its bits: the block hash spreads every coordinate
of a block key; the free samples' kernel computes numpy's expression exactly; the hit-support
gate's blocked grid gives the gates and the state of the table it replaced."""

import numpy as np
import pytest
from numba import njit

from hfrecon.errors import InputError
from hfrecon.mapping import _cellhash as CH
from hfrecon.mapping import _kernels as K
from hfrecon.mapping import _learn as L
from hfrecon.mapping.anchors import AnchorStore
from hfrecon.mapping.hit_support import HitSupport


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


# -- the hit-support gate's blocked grid (hfrecon/mapping/_cellblocks.py) against the table it
# replaced: `_cellhash`'s open-addressing table and the two scans of it, kept here as the
# reference (the code of hit_support.py before issue 18's pass, 2026-12-24)
@njit(cache=False)
def _ref_peak(qkeys, keys, hits, reach, own, peak):
    for q in range(qkeys.size):
        key = qkeys[q]
        i, j, k = (key >> 42) & CH._MASK, (key >> 21) & CH._MASK, key & CH._MASK
        s = CH._slot(keys, key)
        own[q] = hits[s] if keys[s] != -1 else 0.0
        top = own[q]
        for a in range(-reach, reach + 1):
            for b in range(-reach, reach + 1):
                for c in range(-reach, reach + 1):
                    s = CH._slot(keys, ((i + a) << 42) | ((j + b) << 21) | (k + c))
                    if keys[s] != -1 and hits[s] > top:
                        top = hits[s]
        peak[q] = top


@njit(cache=False)
def _ref_support(qkeys, keys, hits, out):
    for q in range(qkeys.size):
        key = qkeys[q]
        i, j, k = (key >> 42) & CH._MASK, (key >> 21) & CH._MASK, key & CH._MASK
        total = 0.0
        for a in range(-1, 2):
            for b in range(-1, 2):
                for c in range(-1, 2):
                    s = CH._slot(keys, ((i + a) << 42) | ((j + b) << 21) | (k + c))
                    if keys[s] != -1:
                        total += hits[s]
        out[q] = total


class _RefSupport:
    """hit_support.HitSupport as it was: the same gates from `_cellhash`'s table."""

    def __init__(self, support, floor, cell, peak=0):
        self.support, self.floor, self.cell, self.peak = support, floor, cell, peak
        self.keys, self.h, self.size = np.full(1024, CH._EMPTY, np.int64), np.zeros(1024), 0

    def scale(self, points, sw, n):
        P = np.ascontiguousarray(points, np.float64)
        if 2 * (self.size + len(P)) > self.keys.size:
            cap = self.keys.size
            while 2 * (self.size + len(P)) > cap:
                cap *= 2
            keep = self.keys != CH._EMPTY
            old_k, old_h = self.keys[keep], self.h[keep]
            self.keys, self.h = np.full(cap, CH._EMPTY, np.int64), np.zeros(cap)
            CH._insert(old_k, old_h, np.zeros(len(old_k)), self.keys, self.h, np.zeros(cap))
        hk = np.empty(len(P), np.int64)
        self.size = CH._add_hits(P, self.cell, self.keys, self.h, CH._LIM, hk, self.size)
        s = np.empty(len(P))
        out = np.ones(n) if sw is None else np.array(sw, np.float64)
        if self.peak > 0:
            top = np.empty(len(P))
            _ref_peak(hk, self.keys, self.h, self.peak, s, top)
            out[: len(P)] *= np.clip(s / (self.support * top), self.floor, 1.0)
            return out
        _ref_support(hk, self.keys, self.h, s)
        out[: len(P)] *= np.clip((s - 1.0) / self.support, self.floor, 1.0)
        return out

    def state(self):
        keep = self.keys != CH._EMPTY
        order = np.argsort(self.keys[keep], kind="stable")
        return {"support_keys": self.keys[keep][order], "support_hits": self.h[keep][order]}


def _clouds(rng, cell, n_frames=6):
    """Frames of hits: a dense blob, a surface, speckle, repeated points, and cells at the ends
    of the packed key's fields (where a neighbour's key carries into the next field)."""
    edge = CH._LIM * cell
    out = []
    for f in range(n_frames):
        blob = rng.normal(0.0, 0.3, (300, 3))
        wall = np.column_stack([rng.uniform(-2, 2, 400), np.full(400, 0.5), rng.uniform(0, 1, 400)])
        speckle = rng.uniform(-6, 6, (40, 3))
        rep = np.repeat(blob[:20], 4, axis=0)
        ends = np.array(
            [[0.0, edge + 0.5 * cell, edge + 0.5 * cell], [0.0, 0.0, edge + 0.5 * cell],
             [0.0, edge + 0.5 * cell, 0.0], [-edge - 5 * cell, 0.0, -edge - 5 * cell],
             [edge * 3, -edge * 3, 0.0], [0.0, (-CH._LIM + 0.5) * cell, (-CH._LIM + 0.5) * cell]]
        ) + rng.uniform(0, 0.3 * cell, (6, 3)) * (f % 2)  # fmt: skip
        # x = y = 0 sit in the odd cell CH._LIM, so the key of the cell past the top of z (y)
        # carries into the cell at the bottom of z (y) of the same column: these count there
        far = np.repeat([[0.0, 0.0, -edge - 0.5 * cell], [0.0, -edge - 0.5 * cell, 0.0]], 5, 0)
        P = np.vstack([blob, wall, speckle, rep, ends, far])
        out.append(P[rng.permutation(len(P))])
    return out


@pytest.mark.parametrize(("support", "floor", "cell", "peak"),
                         [(0.5, 0.0, 0.2, 1), (2.0, 0.0, 0.1, 0), (3.0, 0.2, 0.1, 0),
                          (0.5, 0.1, 0.1, 2), (0.7, 0.0, 0.2, 3), (0.5, 0.0, 0.25, 5)])  # fmt: skip
def test_the_blocked_hit_support_gives_the_tables_gates_and_state_bit_for_bit(
    tmp_path, support, floor, cell, peak
):
    rng = np.random.default_rng(11)
    new, ref = HitSupport(support, floor, cell, peak), _RefSupport(support, floor, cell, peak)
    for k, P in enumerate(_clouds(rng, cell)):
        sw = None if k % 2 else rng.uniform(0.1, 1.0, len(P) + 50)
        a, b = new.scale(P, sw, len(P) + 50), ref.scale(P, sw, len(P) + 50)
        assert a is not None and a.tobytes() == b.tobytes(), k
        assert np.any(a[: len(P)] != (1.0 if sw is None else sw[: len(P)]))  # some are gated
    s_new, s_ref = new.state(), ref.state()
    assert new.size == ref.size == len(s_ref["support_keys"])
    for name in s_ref:
        assert s_new[name].tobytes() == s_ref[name].tobytes()
    back = HitSupport(support, floor, cell, peak)
    back.restore(s_new)  # and on from a saved state: the same gates again
    P = _clouds(rng, cell, 1)[0]
    a = back.scale(P, None, len(P))
    assert a is not None and a.tobytes() == ref.scale(P, None, len(P)).tobytes()


def test_a_corrupt_hit_support_state_is_an_input_error():
    g = HitSupport(0.5, 0.0, 0.2, 1)
    good = {"support_keys": np.array([5, 9], np.int64), "support_hits": np.array([1.0, 2.0])}
    g.restore(good)
    assert g.size == 2
    for bad in ([1.0, -1.0], [1.0, np.nan]):
        with pytest.raises(InputError):
            g.restore({"support_keys": good["support_keys"], "support_hits": np.array(bad)})
    with pytest.raises(InputError):
        g.restore({"support_keys": np.array([5, 5]), "support_hits": np.array([1.0, 1.0])})
