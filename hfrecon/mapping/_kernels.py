"""Numba kernels of the Hilbert map: sparse RBF features of the anchors in reach, the SGD
step and the grid splat; the lattice hash they look anchors up in is `_lattice`. Every kernel
here is single-threaded, so results are bitwise reproducible.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from hfrecon.mapping._lattice import (  # noqa: F401  (EMPTY, BLOCK_CELLS, ...: the callers' K.*)
    BLOCK_BITS,
    BLOCK_CELLS,
    EMPTY,
    MAX_CELL,
    _fill_cache,
    _local,
    insert_cells,
    insert_cells_sparse,
    new_cache,
    rehash,
)


@njit(cache=True, inline="always")
def _quad_d(d0, d1, d2, M, cutoff2):
    """d^T M d for an offset d, or -1 beyond the (Euclidean) cut-off radius."""
    if d0 * d0 + d1 * d1 + d2 * d2 > cutoff2:
        return -1.0
    return (
        M[0, 0] * d0 * d0
        + M[1, 1] * d1 * d1
        + M[2, 2] * d2 * d2
        + 2.0 * (M[0, 1] * d0 * d1 + M[0, 2] * d0 * d2 + M[1, 2] * d1 * d2)
    )


@njit(cache=True, inline="always")
def _quad(x, cx, cy, cz, s, M, cutoff2):
    """d^T M d for the anchor of cell c, or -1 beyond the (Euclidean) cut-off radius."""
    return _quad_d(x[0] - (cx + 0.5) * s, x[1] - (cy + 0.5) * s, x[2] - (cz + 0.5) * s, M, cutoff2)


@njit(cache=True, inline="always")
def _push(top_q, top_i, m, q, aid):
    """Insert (q, aid) into the ascending top list of capacity top_q.size; returns new m.

    Order is (quadratic form asc, anchor id asc), a total order, so the selected set and its
    order do not depend on the order candidates arrive in (hash and KD-tree agree bitwise).
    """
    K = top_q.size
    if m == K:
        lq, li = top_q[K - 1], top_i[K - 1]
        if q > lq or (q == lq and aid > li):
            return m
        j = K - 1
    else:
        j = m
        m += 1
    while j > 0 and (top_q[j - 1] > q or (top_q[j - 1] == q and top_i[j - 1] > aid)):
        top_q[j] = top_q[j - 1]
        top_i[j] = top_i[j - 1]
        j -= 1
    top_q[j] = q
    top_i[j] = aid
    return m


@njit(cache=True, inline="always")
def _finish(top_v, m, norm):
    """Quadratic forms -> kernel values exp(-q/2), in place, then the feature normalisation.

    norm 0: none; 1: divide by max(1, sum) so densely anchored regions are not louder.
    """
    tot = 0.0
    for j in range(m):
        top_v[j] = np.exp(-0.5 * top_v[j])
        tot += top_v[j]
    if norm == 1 and tot > 1.0:
        for j in range(m):
            top_v[j] /= tot


@njit(cache=True, inline="always")
def _hash_neighbours(x, s, M, cutoff2, keys, vals, blocks, top_v, top_i, cache):
    """Top-K anchors of x from the 27 cells around it.

    The 27 cells span at most 2x2x2 blocks; `cache` (12,) int64 holds the lower block corner of
    the last point (3), those 8 block ids and whether any exists, so coherent points skip the
    hash entirely and points in unexplored space return at once.
    """
    cx0 = np.int64(np.floor(x[0] / s))
    cy0 = np.int64(np.floor(x[1] / s))
    cz0 = np.int64(np.floor(x[2] / s))
    bx, by, bz = _fill_cache(cache, cx0, cy0, cz0, keys, vals)
    m = 0
    if cache[11] == 0:  # no block around: unexplored space, nothing to look at
        return m
    for dx in range(-1, 2):
        cx = cx0 + dx
        ix = (cx >> BLOCK_BITS) - bx
        for dy in range(-1, 2):
            cy = cy0 + dy
            iy = (cy >> BLOCK_BITS) - by
            for dz in range(-1, 2):
                cz = cz0 + dz
                b = cache[3 + 4 * ix + 2 * iy + ((cz >> BLOCK_BITS) - bz)]
                if b < 0:
                    continue
                aid = blocks[b, _local(cx, cy, cz)]
                if aid < 0:
                    continue
                q = _quad(x, cx, cy, cz, s, M, cutoff2)
                if q >= 0.0:
                    m = _push(top_v, top_i, m, q, aid)
    return m


@njit(cache=True)
def features_hash(X, s, M, cutoff2, K, norm, keys, vals, blocks):
    """Sparse features of X (n,3): anchor ids (n,K) int32 (-1 pads) and values (n,K)."""
    n = X.shape[0]
    idx = np.full((n, K), -1, dtype=np.int32)
    val = np.zeros((n, K), dtype=np.float64)
    top_v = np.empty(K, dtype=np.float64)
    top_i = np.empty(K, dtype=np.int32)
    cache = new_cache()
    for i in range(n):
        m = _hash_neighbours(X[i], s, M, cutoff2, keys, vals, blocks, top_v, top_i, cache)
        _finish(top_v, m, norm)
        for j in range(m):
            idx[i, j] = top_i[j]
            val[i, j] = top_v[j]
    return idx, val


@njit(cache=True)
def query_hash(X, s, M, cutoff2, K, norm, keys, vals, blocks, w):
    """P(occupied) of X (n,3): sigmoid(w . phi(x)); exactly 0.5 where no anchor is in reach."""
    n = X.shape[0]
    out = np.empty(n, dtype=np.float64)
    top_v = np.empty(K, dtype=np.float64)
    top_i = np.empty(K, dtype=np.int32)
    cache = new_cache()
    for i in range(n):
        m = _hash_neighbours(X[i], s, M, cutoff2, keys, vals, blocks, top_v, top_i, cache)
        _finish(top_v, m, norm)
        z = 0.0
        for j in range(m):
            z += w[top_i[j]] * top_v[j]
        out[i] = 1.0 / (1.0 + np.exp(-z))
    return out


@njit(cache=True)
def features_candidates(X, cand, anchor_cells, s, M, cutoff2, K, norm):
    """Sparse features of X (n,3) from candidate anchor ids (n,C) (-1 = none), e.g. a KD-tree's."""
    n = X.shape[0]
    idx = np.full((n, K), -1, dtype=np.int32)
    val = np.zeros((n, K), dtype=np.float64)
    top_v = np.empty(K, dtype=np.float64)
    top_i = np.empty(K, dtype=np.int32)
    for i in range(n):
        m = 0
        for c in range(cand.shape[1]):
            aid = cand[i, c]
            if aid < 0:
                continue
            q = _quad(
                X[i],
                anchor_cells[aid, 0],
                anchor_cells[aid, 1],
                anchor_cells[aid, 2],
                s,
                M,
                cutoff2,
            )
            if q >= 0.0:
                m = _push(top_v, top_i, m, q, np.int32(aid))
        _finish(top_v, m, norm)
        for j in range(m):
            idx[i, j] = top_i[j]
            val[i, j] = top_v[j]
    return idx, val


@njit(cache=True)
def predict(idx, val, w):
    """sigmoid(w . phi) for precomputed sparse features."""
    n, K = idx.shape
    out = np.empty(n, dtype=np.float64)
    for i in range(n):
        z = 0.0
        for j in range(K):
            a = idx[i, j]
            if a < 0:
                break
            z += w[a] * val[i, j]
        out[i] = 1.0 / (1.0 + np.exp(-z))
    return out


@njit(cache=True)
def sgd(idx, val, y, sw, orders, w, acc, grad, mark, lr, adagrad, lam, l1_ratio, minibatch):
    """SGD on the regularised logistic NLL over sparse features (seed 3.1, eqs. for J and w).

    Each minibatch sums the per-point NLL gradients at the current weights, adds the penalty's
    gradient for the touched weights (lazy regularisation), and steps w -= eta A g, with A the
    identity or AdaGrad's diag(1/sqrt(sum g^2)). The L1 share of an elastic net is applied as
    its proximal step (soft threshold). `orders` (epochs, n) gives the visiting order per epoch.
    `sw` (n,) scales each point's NLL gradient; empty = every weight 1 (no multiplication).
    """
    weighted = sw.size > 0
    n, K = idx.shape
    touched = np.empty(min(n, minibatch) * K, dtype=np.int64)
    l2 = lam * (1.0 - l1_ratio)
    l1 = lam * l1_ratio
    for e in range(orders.shape[0]):
        for b0 in range(0, n, minibatch):
            b1 = min(n, b0 + minibatch)
            nt = 0
            for ii in range(b0, b1):
                i = orders[e, ii]
                z = 0.0
                for j in range(K):
                    a = idx[i, j]
                    if a < 0:
                        break
                    z += w[a] * val[i, j]
                err = 1.0 / (1.0 + np.exp(-z)) - y[i]
                if weighted:
                    err *= sw[i]
                for j in range(K):
                    a = idx[i, j]
                    if a < 0:
                        break
                    if not mark[a]:
                        mark[a] = True
                        touched[nt] = a
                        nt += 1
                    grad[a] += err * val[i, j]
            for t in range(nt):
                a = touched[t]
                g = grad[a] + l2 * w[a]
                step = lr
                if adagrad:
                    acc[a] += g * g
                    step = lr / (np.sqrt(acc[a]) + 1e-8)
                wa = w[a] - step * g
                if l1 > 0.0:
                    shrink = step * l1
                    if wa > shrink:
                        wa -= shrink
                    elif wa < -shrink:
                        wa += shrink
                    else:
                        wa = 0.0
                w[a] = wa
                grad[a] = 0.0
                mark[a] = False


@njit(cache=True)
def splat_grid(anchor_cells, n, s, w, M, cutoff2, origin, res, shape, norm):
    """P(occupied) on a regular grid by splatting each anchor's w k(x, t) onto the cells in reach.

    Equals the per-point query (up to summation order) when every anchor in reach contributes
    (k >= 27), and visits only cells near anchors, so unexplored space costs nothing.
    """
    num = np.zeros((shape[0], shape[1], shape[2]))
    den = np.zeros((shape[0], shape[1], shape[2]))
    cutoff = np.sqrt(cutoff2)
    lo = np.empty(3, dtype=np.int64)
    hi = np.empty(3, dtype=np.int64)
    for a in range(n):
        for ax in range(3):
            c = (anchor_cells[a, ax] + 0.5) * s
            lo[ax] = max(0, np.int64(np.ceil((c - cutoff - origin[ax]) / res)) - 1)
            hi[ax] = min(shape[ax] - 1, np.int64(np.floor((c + cutoff - origin[ax]) / res)) + 1)
        for i in range(lo[0], hi[0] + 1):
            x0 = origin[0] + res * i
            for j in range(lo[1], hi[1] + 1):
                x1 = origin[1] + res * j
                for k in range(lo[2], hi[2] + 1):
                    x2 = origin[2] + res * k
                    q = _quad_d(
                        x0 - (anchor_cells[a, 0] + 0.5) * s,
                        x1 - (anchor_cells[a, 1] + 0.5) * s,
                        x2 - (anchor_cells[a, 2] + 0.5) * s,
                        M,
                        cutoff2,
                    )
                    if q >= 0.0:
                        kv = np.exp(-0.5 * q)
                        num[i, j, k] += w[a] * kv
                        den[i, j, k] += kv
    out = np.empty((shape[0], shape[1], shape[2]), dtype=np.float32)
    for i in range(shape[0]):
        for j in range(shape[1]):
            for k in range(shape[2]):
                z = num[i, j, k]
                if norm == 1 and den[i, j, k] > 1.0:
                    z /= den[i, j, k]
                out[i, j, k] = 1.0 / (1.0 + np.exp(-z))
    return out
