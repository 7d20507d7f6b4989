"""Numba kernels of the Hilbert map: the blocked lattice hash, sparse RBF features, SGD.

Anchors live on a lattice of spacing `s`: anchor a sits at the centre (cell + 0.5) * s of its
integer cell. Cells are grouped in blocks of 8^3; an open-addressing hash maps a block key to a
block row of `blocks` (512 anchor ids, -1 where a cell has no anchor). Every kernel here is
single-threaded, so results are bitwise reproducible.
"""

from __future__ import annotations

import numpy as np
from numba import njit

EMPTY = np.int64(-1)
BLOCK_BITS = 3  # 8 cells per block edge
BLOCK_CELLS = 1 << (3 * BLOCK_BITS)
KEY_OFFSET = 1 << 20  # block coordinates in [-2^20, 2^20) pack into 21 bits each
MAX_CELL = (KEY_OFFSET << BLOCK_BITS) - 2  # |cell index| bound that still packs
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)


_NO_CORNER = np.iinfo(np.int64).min


@njit(cache=True)
def new_cache():
    """A fresh block cache (an impossible corner, so the first point fills it)."""
    c = np.full(12, -1, dtype=np.int64)
    c[0] = c[1] = c[2] = _NO_CORNER
    return c


@njit(cache=True, inline="always")
def _block_key(cx, cy, cz):
    bx = (cx >> BLOCK_BITS) + KEY_OFFSET
    by = (cy >> BLOCK_BITS) + KEY_OFFSET
    bz = (cz >> BLOCK_BITS) + KEY_OFFSET
    return (bx << 42) | (by << 21) | bz


@njit(cache=True, inline="always")
def _local(cx, cy, cz):
    return ((cx & 7) << 6) | ((cy & 7) << 3) | (cz & 7)


@njit(cache=True, inline="always")
def _slot(keys, key):
    """Slot of `key` in the table, or of the empty slot where it would go (linear probing)."""
    mask = np.uint64(keys.size - 1)
    h = (np.uint64(key) * _GOLDEN) >> np.uint64(20)
    i = h & mask
    while True:
        k = keys[i]
        if k == key or k == EMPTY:
            return i
        i = (i + np.uint64(1)) & mask


@njit(cache=True, inline="always")
def _find_block(keys, vals, key):
    i = _slot(keys, key)
    if keys[i] == EMPTY:
        return -1
    return vals[i]


@njit(cache=True)
def rehash(keys, vals, new_size):
    """A new table of `new_size` (a power of two) slots holding the same entries."""
    nk = np.full(new_size, EMPTY, dtype=np.int64)
    nv = np.full(new_size, -1, dtype=np.int32)
    for i in range(keys.size):
        if keys[i] != EMPTY:
            j = _slot(nk, keys[i])
            nk[j] = keys[i]
            nv[j] = vals[i]
    return nk, nv


@njit(cache=True)
def insert_cells(cells, start, keys, vals, blocks, n_blocks, anchor_cells, n_anchors):
    """Add an anchor for every cell of `cells` (n,3) int64 from `start` on that has none.

    Stops early when the table, the block store or the anchor store is full and returns
    (index reached, n_blocks, n_anchors); the caller grows the full store and calls again.
    """
    n = cells.shape[0]
    for i in range(start, n):
        cx, cy, cz = cells[i, 0], cells[i, 1], cells[i, 2]
        key = _block_key(cx, cy, cz)
        j = _slot(keys, key)
        if keys[j] == EMPTY:
            if n_blocks == blocks.shape[0] or 2 * (n_blocks + 1) > keys.size:
                return i, n_blocks, n_anchors
            keys[j] = key
            vals[j] = n_blocks
            blocks[n_blocks, :] = -1
            n_blocks += 1
        b = vals[j]
        loc = _local(cx, cy, cz)
        if blocks[b, loc] < 0:
            if n_anchors == anchor_cells.shape[0]:
                return i, n_blocks, n_anchors
            blocks[b, loc] = n_anchors
            anchor_cells[n_anchors, 0] = cx
            anchor_cells[n_anchors, 1] = cy
            anchor_cells[n_anchors, 2] = cz
            n_anchors += 1
    return n, n_blocks, n_anchors


@njit(cache=True)
def _any_anchor_near(cx0, cy0, cz0, keys, vals, blocks, cache):
    """True when one of the 27 cells around cell c0 holds an anchor (block cache as below)."""
    bx, by, bz = _fill_cache(cache, cx0, cy0, cz0, keys, vals)
    if cache[11] == 0:
        return False
    for dx in range(-1, 2):
        cx = cx0 + dx
        ix = (cx >> BLOCK_BITS) - bx
        for dy in range(-1, 2):
            cy = cy0 + dy
            iy = (cy >> BLOCK_BITS) - by
            for dz in range(-1, 2):
                cz = cz0 + dz
                b = cache[3 + 4 * ix + 2 * iy + ((cz >> BLOCK_BITS) - bz)]
                if b >= 0 and blocks[b, _local(cx, cy, cz)] >= 0:
                    return True
    return False


@njit(cache=True)
def insert_cells_sparse(cells, start, keys, vals, blocks, n_blocks, anchor_cells, n_anchors):
    """As insert_cells, but a cell gets an anchor only if none of its 27 cells has one yet.

    Used for free samples: free space needs no anchor per cell, and this bounds its anchors by
    the explored volume / 8..27 (a point is never more than one empty cell from an anchor).
    """
    n = cells.shape[0]
    cache = new_cache()
    for i in range(start, n):
        if _any_anchor_near(cells[i, 0], cells[i, 1], cells[i, 2], keys, vals, blocks, cache):
            continue
        before = n_blocks
        stop, n_blocks, n_anchors = insert_cells(
            cells[i : i + 1], 0, keys, vals, blocks, n_blocks, anchor_cells, n_anchors
        )
        if stop == 0:
            return i, n_blocks, n_anchors
        if n_blocks != before:  # a new block: the cached "no block here" entries are stale
            cache[0] = _NO_CORNER
    return n, n_blocks, n_anchors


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
def _fill_cache(cache, cx0, cy0, cz0, keys, vals):
    """Point the block cache at the (up to) 2x2x2 blocks around cell c0; returns their corner."""
    bx = (cx0 - 1) >> BLOCK_BITS
    by = (cy0 - 1) >> BLOCK_BITS
    bz = (cz0 - 1) >> BLOCK_BITS
    if bx != cache[0] or by != cache[1] or bz != cache[2]:
        cache[0], cache[1], cache[2] = bx, by, bz
        for ix in range(2):
            for iy in range(2):
                for iz in range(2):
                    key = _block_key(
                        (bx + ix) << BLOCK_BITS, (by + iy) << BLOCK_BITS, (bz + iz) << BLOCK_BITS
                    )
                    cache[3 + 4 * ix + 2 * iy + iz] = _find_block(keys, vals, key)
        cache[11] = 0
        for j in range(3, 11):
            if cache[j] >= 0:
                cache[11] = 1
    return bx, by, bz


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
def sgd(idx, val, y, orders, w, acc, grad, mark, lr, adagrad, lam, l1_ratio, minibatch):
    """SGD on the regularised logistic NLL over sparse features (seed 3.1, eqs. for J and w).

    Each minibatch sums the per-point NLL gradients at the current weights, adds the penalty's
    gradient for the touched weights (lazy regularisation), and steps w -= eta A g, with A the
    identity or AdaGrad's diag(1/sqrt(sum g^2)). The L1 share of an elastic net is applied as
    its proximal step (soft threshold). `orders` (epochs, n) gives the visiting order per epoch.
    """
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
