"""Numba kernels of the Hilbert map's features: sparse RBF features of the anchors in reach
(the SGD step and the grid splat are in `_learn`; the lattice hash that anchors are looked up in
is `_lattice`). Every kernel here is single-threaded, so results are bitwise reproducible."""

from __future__ import annotations

import numpy as np
from numba import njit

from hfrecon.mapping._lattice import (  # noqa: F401  (EMPTY, BLOCK_CELLS, ...: the callers' K.*)
    BLOCK_BITS,
    BLOCK_CELLS,
    EMPTY,
    MAX_CELL,
    _block_key,
    _fill_cache,
    _find_block,
    _local,
    insert_cells,
    insert_cells_sparse,
    new_cache,
    rehash,
)

# numba caches a kernel on its own file's stamp only; these kernels inline _lattice's look-ups,
# so this file must change whenever _lattice.py does (tests/test_numba_stamps.py checks)
INLINED_SOURCES = {"_lattice.py": "ce50605e37b72ac1"}


@njit(cache=True, nogil=True, inline="always")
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


@njit(cache=True, nogil=True, inline="always")
def _quad(x, cx, cy, cz, s, M, cutoff2):
    """d^T M d for the anchor of cell c, or -1 beyond the (Euclidean) cut-off radius."""
    return _quad_d(x[0] - (cx + 0.5) * s, x[1] - (cy + 0.5) * s, x[2] - (cz + 0.5) * s, M, cutoff2)


@njit(cache=True, nogil=True, inline="always")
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


@njit(cache=True, nogil=True, inline="always")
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


@njit(cache=True, nogil=True, inline="always")
def _readout(z, m, prior, band):
    """P(occupied) from the logit z = w . phi and the kernel mass m = sum phi (readout).

    band 0: sigmoid(z), the seed's map. band > 0 (the evidence readout of a map whose anchors
    start at `prior` < 0): z_r = z - prior * m is the evidence the data added. No more than
    free evidence (z_r <= 0): sigmoid(z_r). Hits that have not yet made up the prior's deficit
    (z < 0 < z_r) read in (0.5, 0.5 + band), by the share made up: just above UNKNOWN, below
    any meshing level. Beyond it, sigmoid(z) squeezed into [0.5 + band, 1). Continuous and
    increasing in the evidence; a point with no anchor in reach is exactly 0.5.
    """
    if band <= 0.0:
        return 1.0 / (1.0 + np.exp(-z))
    zr = z - prior * m
    if zr <= 0.0:
        return 1.0 / (1.0 + np.exp(-zr))
    if z < 0.0:
        return 0.5 + band * zr / (zr - z)
    return 0.5 + band + (1.0 - 2.0 * band) * (1.0 / (1.0 + np.exp(-z)) - 0.5)


@njit(cache=True, nogil=True, inline="always")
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


@njit(cache=True, nogil=True, inline="always")
def _axes(x, cx0, cy0, cz0, s, M, ax):
    """Per axis and offset -1, 0, 1 from x's cell: the offset d to the anchor centre (ax[0]),
    d^2 (ax[1]) and the kernel's factor exp(-M_aa d^2 / 2) (ax[2]); ax (3, 3, 3) =
    (quantity, axis, offset). With a diagonal L the kernel is the product of the three
    factors: 9 exponentials a point instead of one per anchor in reach."""
    for a in range(3):
        d = x[0] - (cx0 + (a - 1) + 0.5) * s
        ax[0, 0, a], ax[1, 0, a], ax[2, 0, a] = d, d * d, np.exp(-0.5 * M[0, 0] * d * d)
        d = x[1] - (cy0 + (a - 1) + 0.5) * s
        ax[0, 1, a], ax[1, 1, a], ax[2, 1, a] = d, d * d, np.exp(-0.5 * M[1, 1] * d * d)
        d = x[2] - (cz0 + (a - 1) + 0.5) * s
        ax[0, 2, a], ax[1, 2, a], ax[2, 2, a] = d, d * d, np.exp(-0.5 * M[2, 2] * d * d)


@njit(cache=True, nogil=True, inline="always")
def _kernel(ax, i, j, k, M, diagonal):
    """k(x, t) = exp(-d^T M d / 2) for the anchor at offsets (i, j, k) (0..2) from x's cell."""
    if diagonal:
        return ax[2, 0, i] * ax[2, 1, j] * ax[2, 2, k]
    d0, d1, d2 = ax[0, 0, i], ax[0, 1, j], ax[0, 2, k]
    q = M[0, 0] * d0 * d0 + M[1, 1] * d1 * d1 + M[2, 2] * d2 * d2
    q += 2.0 * (M[0, 1] * d0 * d1 + M[0, 2] * d0 * d2 + M[1, 2] * d1 * d2)
    return np.exp(-0.5 * q)


@njit(cache=True, nogil=True, inline="always")
def _normalise(top_v, m, norm):
    """Feature normalisation of kernel values, in place (norm as in `_finish`)."""
    if norm == 1:
        tot = 0.0
        for j in range(m):
            tot += top_v[j]
        if tot > 1.0:
            for j in range(m):
                top_v[j] /= tot


@njit(cache=True, nogil=True, inline="always")
def _hash_all(x, s, M, diagonal, cutoff2, keys, vals, blocks, out_v, out_i, cache, ax):
    """Every anchor of x within the cut-off, in the fixed scan order of the 27 cells (dx, dy,
    dz ascending), with their kernel values: the K >= 27 case, where no top-K selection is
    needed. Cells beyond the cut-off are skipped before their look-up; `features_candidates`
    (KD-tree) uses the same arithmetic (`_axes`, `_kernel`), so both give the same bits."""
    cx0 = np.int64(np.floor(x[0] / s))
    cy0 = np.int64(np.floor(x[1] / s))
    cz0 = np.int64(np.floor(x[2] / s))
    bx, by, bz = _fill_cache(cache, cx0, cy0, cz0, keys, vals)
    m = 0
    if cache[11] == 0:
        return m
    _axes(x, cx0, cy0, cz0, s, M, ax)
    for i in range(3):
        r0 = ax[1, 0, i]
        if r0 > cutoff2:
            continue
        cx = cx0 + i - 1
        ix = (cx >> BLOCK_BITS) - bx
        for j in range(3):
            r1 = r0 + ax[1, 1, j]
            if r1 > cutoff2:
                continue
            cy = cy0 + j - 1
            iy = (cy >> BLOCK_BITS) - by
            for k in range(3):
                if r1 + ax[1, 2, k] > cutoff2:
                    continue
                cz = cz0 + k - 1
                b = cache[3 + 4 * ix + 2 * iy + ((cz >> BLOCK_BITS) - bz)]
                if b < 0:
                    continue
                aid = blocks[b, _local(cx, cy, cz)]
                if aid < 0:
                    continue
                out_v[m] = _kernel(ax, i, j, k, M, diagonal)
                out_i[m] = aid
                m += 1
    return m


@njit(cache=True, nogil=True)
def features_hash(X, s, M, cutoff2, K, norm, keys, vals, blocks):
    """Sparse features of X (n,3): anchor ids (n,K) int32 (-1 pads) and values (n,K); with
    K >= 27 every anchor in reach, in scan order, else the K nearest in distance order."""
    n = X.shape[0]
    idx = np.full((n, K), -1, dtype=np.int32)
    val = np.zeros((n, K), dtype=np.float64)
    top_v = np.empty(max(K, 27), dtype=np.float64)
    top_i = np.empty(max(K, 27), dtype=np.int32)
    ax = np.empty((3, 3, 3), dtype=np.float64)
    diag = M[0, 1] == 0.0 and M[0, 2] == 0.0 and M[1, 2] == 0.0
    cache = new_cache()
    for i in range(n):
        if K >= 27:
            m = _hash_all(X[i], s, M, diag, cutoff2, keys, vals, blocks, top_v, top_i, cache, ax)
            _normalise(top_v, m, norm)
        else:
            m = _hash_neighbours(X[i], s, M, cutoff2, keys, vals, blocks, top_v, top_i, cache)
            _finish(top_v, m, norm)
        for j in range(m):
            idx[i, j] = top_i[j]
            val[i, j] = top_v[j]
    return idx, val


@njit(cache=True, nogil=True)
def query_hash(X, s, M, cutoff2, K, norm, keys, vals, blocks, w, prior, band):
    """P(occupied) of X (n,3): sigmoid(w . phi(x)); exactly 0.5 where no anchor is in reach."""
    n = X.shape[0]
    out = np.empty(n, dtype=np.float64)
    top_v = np.empty(max(K, 27), dtype=np.float64)
    top_i = np.empty(max(K, 27), dtype=np.int32)
    ax = np.empty((3, 3, 3), dtype=np.float64)
    diag = M[0, 1] == 0.0 and M[0, 2] == 0.0 and M[1, 2] == 0.0
    cache = new_cache()
    for i in range(n):
        if K >= 27:
            m = _hash_all(X[i], s, M, diag, cutoff2, keys, vals, blocks, top_v, top_i, cache, ax)
            _normalise(top_v, m, norm)
        else:
            m = _hash_neighbours(X[i], s, M, cutoff2, keys, vals, blocks, top_v, top_i, cache)
            _finish(top_v, m, norm)
        z = 0.0
        mass = 0.0
        for j in range(m):
            z += w[top_i[j]] * top_v[j]
            mass += top_v[j]
        out[i] = _readout(z, mass, prior, band)
    return out


@njit(cache=True, nogil=True)
def features_candidates(X, cand, anchor_cells, s, M, cutoff2, K, norm):
    """Sparse features of X (n,3) from candidate anchor ids (n,C) (-1 = none), e.g. a KD-tree's."""
    n = X.shape[0]
    idx = np.full((n, K), -1, dtype=np.int32)
    val = np.zeros((n, K), dtype=np.float64)
    top_v = np.empty(K, dtype=np.float64)
    top_i = np.empty(K, dtype=np.int32)
    slot = np.full(27, -1, dtype=np.int32)
    ax = np.empty((3, 3, 3), dtype=np.float64)
    diag = M[0, 1] == 0.0 and M[0, 2] == 0.0 and M[1, 2] == 0.0
    for i in range(n):
        if K >= 27:  # every anchor in reach, in the hash's scan order of the 27 cells
            m = _scan_order(
                X[i], cand[i], anchor_cells, s, M, diag, cutoff2, slot, ax, top_v, top_i
            )
            _normalise(top_v, m, norm)
            for j in range(m):
                idx[i, j] = top_i[j]
                val[i, j] = top_v[j]
            continue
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


@njit(cache=True, nogil=True, inline="always")
def _scan_order(x, cand, anchor_cells, s, M, diagonal, cutoff2, slot, ax, out_v, out_i):
    """Candidates within the cut-off, ordered by their cell among the 27 around x's cell, with
    `_hash_all`'s arithmetic."""
    cx0 = np.int64(np.floor(x[0] / s))
    cy0 = np.int64(np.floor(x[1] / s))
    cz0 = np.int64(np.floor(x[2] / s))
    for c in range(cand.shape[0]):
        aid = cand[c]
        if aid < 0:
            continue
        ox = anchor_cells[aid, 0] - cx0 + 1
        oy = anchor_cells[aid, 1] - cy0 + 1
        oz = anchor_cells[aid, 2] - cz0 + 1
        if 0 <= ox < 3 and 0 <= oy < 3 and 0 <= oz < 3:
            slot[9 * ox + 3 * oy + oz] = aid
    _axes(x, cx0, cy0, cz0, s, M, ax)
    m = 0
    for j in range(27):
        aid = slot[j]
        if aid < 0:
            continue
        slot[j] = -1
        i0, i1, i2 = j // 9, (j // 3) % 3, j % 3
        if ax[1, 0, i0] + ax[1, 1, i1] + ax[1, 2, i2] > cutoff2:
            continue
        out_v[m] = _kernel(ax, i0, i1, i2, M, diagonal)
        out_i[m] = np.int32(aid)
        m += 1
    return m
