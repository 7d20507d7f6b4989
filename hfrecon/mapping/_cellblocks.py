"""The hit-support gate's cell tallies (hit_support.py, issue 16; made faster in issue 18) as a
blocked grid: cells of the lattice grouped in blocks of 4^3, an open-addressing hash (murmur3's
finaliser, linear probing, at most half full) from a block's key to its row of 64 float64
tallies, and a bit mask per block of the cells that were ever inserted.

The gate reads, for every hit of a frame, the tallies of the (2R + 1)^3 cells around the hit's
cell. In `_cellhash`'s table each of those reads was a probe at a hashed slot of two arrays of
the table's size; here the cells around a cell lie in at most W^3 blocks (W = 2 for R = 1),
found once per cell through a small block cache, and read from one 512-byte row each.
The tallies and the cells are those of `_cellhash`'s table (the packed cell keys of `_key`),
so every gate is the same bits; only the memory layout differs.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from hfrecon.mapping._cellhash import _key

SIDE_BITS = 2  # 4 cells a block edge
CELLS = 1 << (3 * SIDE_BITS)  # 64 cells a block
_M21 = (1 << 21) - 1  # a packed cell key's field (`_cellhash._key`)
_MIX = np.uint64(0xFF51AFD7ED558CCD)

# numba caches a kernel on its own file's stamp only: these inline _cellhash's `_key`
INLINED_SOURCES = {"_cellhash.py": "75899a7da5ad983b"}


@njit(cache=True, nogil=True, inline="always")
def _bslot(bkeys, bkey):
    """The slot of a block key (its own, or the empty one it would take)."""
    mask = np.uint64(bkeys.size - 1)
    h = np.uint64(bkey)
    h ^= h >> np.uint64(33)
    h *= _MIX
    h ^= h >> np.uint64(33)
    i = np.int64(h & mask)
    while bkeys[i] != bkey and bkeys[i] != -1:
        i = (i + 1) & np.int64(mask)
    return i


@njit(cache=True, nogil=True, inline="always")
def _bkey(bi, bj, bk):
    """A block's key; block coordinates from -2 (cells just below cell 0) are kept apart."""
    return ((bi + 2) << 42) | ((bj + 2) << 21) | (bk + 2)


@njit(cache=True, nogil=True, inline="always")
def _loc(i, j, k):
    return ((i & 3) << 4) | ((j & 3) << 2) | (k & 3)


@njit(cache=True, nogil=True, inline="always")
def _row_of(bkeys, brows, i, j, k):
    s = _bslot(bkeys, _bkey(i >> SIDE_BITS, j >> SIDE_BITS, k >> SIDE_BITS))
    return brows[s] if bkeys[s] != -1 else -1


@njit(cache=True, nogil=True, inline="always")
def _put(key, count, bkeys, brows, tally, present, nblocks):
    """Add `count` to the cell of packed key `key` (inserted where new; the caller has room
    for a new block). Returns (blocks after, 1 if the cell is new else 0)."""
    i, j, k = (key >> 42) & _M21, (key >> 21) & _M21, key & _M21
    bk = _bkey(i >> SIDE_BITS, j >> SIDE_BITS, k >> SIDE_BITS)
    s = _bslot(bkeys, bk)
    if bkeys[s] == -1:
        bkeys[s] = bk
        brows[s] = nblocks
        tally[nblocks, :] = 0.0
        present[nblocks] = 0
        nblocks += 1
    r, c = brows[s], _loc(i, j, k)
    bit = np.uint64(1) << np.uint64(c)
    new = 0
    if present[r] & bit == 0:
        present[r] |= bit
        new = 1
    tally[r, c] += count
    return nblocks, new


@njit(cache=True, nogil=True)
def put_cells(ckeys, counts, bkeys, brows, tally, present, nblocks):
    """Add `counts` to the cells of packed keys `ckeys`; the caller has room for one new block
    a key. Returns (blocks after, new cells)."""
    added = 0
    for q in range(ckeys.size):
        nblocks, a = _put(ckeys[q], counts[q], bkeys, brows, tally, present, nblocks)
        added += a
    return nblocks, added


@njit(cache=True, nogil=True)
def add_hits(P, s, lim, bkeys, brows, tally, present, nblocks, out_keys):
    """One hit each to the cells of points P (n, 3) at side `s`, their packed keys
    (`_cellhash._key`) into `out_keys`; room as for `put_cells`. Returns (blocks, new cells)."""
    added = 0
    for r in range(P.shape[0]):
        key = _key(P[r, 0], P[r, 1], P[r, 2], s, lim)
        out_keys[r] = key
        nblocks, a = _put(key, 1.0, bkeys, brows, tally, present, nblocks)
        added += a
    return nblocks, added


@njit(cache=True, nogil=True, inline="always")
def _fill(cache, W, i, j, k, reach, bkeys, brows):
    """Point the block cache (3 + W^3) at the blocks around cell (i, j, k) within `reach`."""
    b0, b1, b2 = (i - reach) >> SIDE_BITS, (j - reach) >> SIDE_BITS, (k - reach) >> SIDE_BITS
    if b0 == cache[0] and b1 == cache[1] and b2 == cache[2]:
        return
    cache[0], cache[1], cache[2] = b0, b1, b2
    q = 3
    for a in range(W):
        for b in range(W):
            for c in range(W):
                s = _bslot(bkeys, _bkey(b0 + a, b1 + b, b2 + c))
                cache[q] = brows[s] if bkeys[s] != -1 else -1
                q += 1


@njit(cache=True, nogil=True, inline="always")
def _tally_of(nk, bkeys, brows, tally):
    """The hits of the cell of packed key `nk` (0 where none; no cell has a negative key)."""
    if nk < 0:
        return 0.0
    i, j, k = (nk >> 42) & _M21, (nk >> 21) & _M21, nk & _M21
    r = _row_of(bkeys, brows, i, j, k)
    return tally[r, _loc(i, j, k)] if r >= 0 else 0.0


@njit(cache=True, nogil=True, inline="always")
def _packed_scan(i, j, k, R, peak, bkeys, brows, tally, top):
    """The neighbourhood scan with `_cellhash`'s packed neighbour keys ((i + a) << 42 | ...),
    for a cell whose neighbours leave a key field (the largest j or k: the packing then
    carries into the next field, as it did there)."""
    acc = top
    for a in range(-R, R + 1):
        for b in range(-R, R + 1):
            for c in range(-R, R + 1):
                h = _tally_of(((i + a) << 42) | ((j + b) << 21) | (k + c), bkeys, brows, tally)
                if peak:
                    if h > acc:
                        acc = h
                else:
                    acc += h
    return acc


@njit(cache=True, nogil=True)
def gates(hk, reach, support, floor, bkeys, brows, tally, out):
    """Scale out[r] (the hits' step weights) by hit r's gate, as hit_support's `scale` did with
    `_cellhash`'s table: reach > 0: clip(h_cell / (support * the most hits of a cell within
    `reach` cells), floor, 1); reach 0: clip((hits of the 27 cells around - 1) / support,
    floor, 1). The frame's hits are all counted before, so a gate depends on its cell only:
    the hits are visited in their order (neighbours along a scan share the block cache), a
    hit in the previous one's cell reusing its gate (issue 18, thirteenth pass: no sort; a
    frame's hits are ~96 % distinct cells). A cell without hits reads 0 (the tallies are
    >= 0), so a cell missing from the maximum or the sum (as the table skipped absent keys)
    is the same number. The default's reach 1 is its own compiled loop (R, W constants: the
    27 cells' loops unrolled; issue 18, fourteenth pass)."""
    if reach == 1:
        _gates_reach1(hk, support, floor, bkeys, brows, tally, out)
    else:
        peak = reach > 0
        R = reach if peak else 1
        _gates(hk, R, peak, (2 * R + 3) // 4 + 1, support, floor, bkeys, brows, tally, out)


@njit(cache=True, nogil=True)
def _gates_reach1(hk, support, floor, bkeys, brows, tally, out):
    _gates(hk, 1, True, 2, support, floor, bkeys, brows, tally, out)


@njit(cache=True, nogil=True, inline="always")
def _gates(hk, R, peak, W, support, floor, bkeys, brows, tally, out):
    """`gates`' loop; W: the blocks a side of the (2R + 1)^3 cells around a cell."""
    n = hk.size
    cache = np.full(3 + W * W * W, -1, np.int64)
    cache[0] = cache[1] = cache[2] = np.iinfo(np.int64).min
    last = np.int64(-1)  # no cell has a negative key
    g = 1.0
    for r in range(n):
        key = hk[r]
        if key != last:
            last = key
            g = _gate(key, R, peak, support, floor, bkeys, brows, tally, cache, W)
        out[r] *= g


@njit(cache=True, nogil=True, inline="always")
def _gate(key, R, peak, support, floor, bkeys, brows, tally, cache, W):
    """The gate of the cell of packed key `key` (see `gates`)."""
    i, j, k = (key >> 42) & _M21, (key >> 21) & _M21, key & _M21
    if j + R > _M21 or k + R > _M21:
        own = _tally_of(key, bkeys, brows, tally)
        acc = _packed_scan(i, j, k, R, peak, bkeys, brows, tally, own if peak else 0.0)
    else:
        _fill(cache, W, i, j, k, R, bkeys, brows)
        b0, b1, b2 = cache[0], cache[1], cache[2]
        q = (
            3
            + W * W * ((i >> SIDE_BITS) - b0)
            + W * ((j >> SIDE_BITS) - b1)
            + (k >> SIDE_BITS)
            - b2
        )
        row = cache[q]  # the own cell's block, from the cache (not a look-up of its own)
        own = tally[row, _loc(i, j, k)] if row >= 0 else 0.0
        acc = own if peak else 0.0
        for a in range(-R, R + 1):
            ii = i + a
            oa = 3 + W * W * ((ii >> SIDE_BITS) - b0)
            la = (ii & 3) << 4
            for b in range(-R, R + 1):
                jj = j + b
                ob = oa + W * ((jj >> SIDE_BITS) - b1)
                lb = la | ((jj & 3) << 2)
                for c in range(-R, R + 1):
                    kk = k + c
                    row = cache[ob + ((kk >> SIDE_BITS) - b2)]
                    # a cell of no block reads 0 (row 0 read instead: no branch on the data)
                    h = tally[max(row, 0), lb | (kk & 3)] if row >= 0 else 0.0
                    acc = max(acc, h) if peak else acc + h
    g = own / (support * acc) if peak else (acc - 1.0) / support
    return min(max(g, floor), 1.0)


@njit(cache=True, nogil=True)
def cells(bkeys, brows, tally, present):
    """Every inserted cell: packed keys and tallies, in no particular order."""
    n = 0
    for s in range(bkeys.size):
        if bkeys[s] != -1:
            v = present[brows[s]]
            while v:
                v &= v - np.uint64(1)
                n += 1
    keys = np.empty(n, np.int64)
    hits = np.empty(n)
    q = 0
    for s in range(bkeys.size):
        bk = bkeys[s]
        if bk == -1:
            continue
        r = brows[s]
        bi, bj, bb = ((bk >> 42) & _M21) - 2, ((bk >> 21) & _M21) - 2, (bk & _M21) - 2
        for c in range(CELLS):
            if present[r] & (np.uint64(1) << np.uint64(c)) == 0:
                continue
            i = (bi << SIDE_BITS) | (c >> 4)
            j = (bj << SIDE_BITS) | ((c >> 2) & 3)
            k = (bb << SIDE_BITS) | (c & 3)
            keys[q] = (i << 42) | (j << 21) | k
            hits[q] = tally[r, c]
            q += 1
    return keys, hits
