"""Numba kernels of the Hilbert map's anchor lattice: the blocked open-addressing hash from
lattice cells to anchor ids, and anchor insertion (every cell, or sparse for free samples).

Anchors live on a lattice of spacing `s`: anchor a sits at the centre (cell + 0.5) * s of its
integer cell. Cells are grouped in blocks of 8^3; an open-addressing hash maps a block key to a
block row of `blocks` (512 anchor ids, -1 where a cell has no anchor) and of `bits` (the same
cells' presence, one bit each). Single-threaded, so results are bitwise reproducible.

Numba's on-disk cache (`cache=True`) keys a kernel on its own file's stamp only: the kernels
of `_kernels` and `_learn` inline the look-ups below, so any change here must also change those
files (or their cached code keeps the old one): their `INLINED_SOURCES` carry this file's digest,
and tests/test_numba_stamps.py fails until they are re-stamped.
"""

from __future__ import annotations

import numpy as np
from numba import njit

EMPTY = np.int64(-1)
BLOCK_BITS = 3  # 8 cells per block edge
BLOCK_CELLS = 1 << (3 * BLOCK_BITS)
KEY_OFFSET = 1 << 20  # block coordinates in [-2^20, 2^20) pack into 21 bits each
MAX_CELL = (KEY_OFFSET << BLOCK_BITS) - 2  # |cell index| bound that still packs
_MIX = np.uint64(0xFF51AFD7ED558CCD)


_NO_CORNER = np.iinfo(np.int64).min


@njit(cache=True, nogil=True)
def new_cache():
    """A fresh block cache (an impossible corner, so the first point fills it)."""
    c = np.full(12, -1, dtype=np.int64)
    c[0] = c[1] = c[2] = _NO_CORNER
    return c


@njit(cache=True, nogil=True, inline="always")
def _block_key(cx, cy, cz):
    bx = (cx >> BLOCK_BITS) + KEY_OFFSET
    by = (cy >> BLOCK_BITS) + KEY_OFFSET
    bz = (cz >> BLOCK_BITS) + KEY_OFFSET
    return (bx << 42) | (by << 21) | bz


@njit(cache=True, nogil=True, inline="always")
def _local(cx, cy, cz):
    return ((cx & 7) << 6) | ((cy & 7) << 3) | (cz & 7)


@njit(cache=True, nogil=True, inline="always")
def _slot(keys, key):
    """Slot of `key` in the table, or of the empty slot where it would go (linear probing).

    The key's 64 bits are mixed (murmur3's finaliser) before the mask: the block's x sits in
    the key's top bits, which a plain multiplicative hash masked to its low bits ignores (every
    block of one (y, z) column then probed one cluster: 26 probes a look-up on the side pass,
    1.2 now). Only the slots move; ids, anchors and every result are the same."""
    mask = np.uint64(keys.size - 1)
    h = np.uint64(key)
    h ^= h >> np.uint64(33)
    h *= _MIX
    h ^= h >> np.uint64(33)
    i = h & mask
    while True:
        k = keys[i]
        if k == key or k == EMPTY:
            return i
        i = (i + np.uint64(1)) & mask


@njit(cache=True, nogil=True, inline="always")
def _find_block(keys, vals, key):
    i = _slot(keys, key)
    if keys[i] == EMPTY:
        return -1
    return vals[i]


@njit(cache=True, nogil=True)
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


@njit(cache=True, nogil=True, inline="always")
def _has(bits, b, loc):
    """Whether cell `loc` of block row b holds an anchor: its bit in `bits` (n_blocks, 8) uint64,
    the blocks' presence masks (64 bytes a block against 2 KiB of ids: the sparse insertion's
    look-ups stay in the core's cache)."""
    return (bits[b, loc >> 6] >> np.uint64(loc & 63)) & np.uint64(1) != 0


@njit(cache=True, nogil=True)
def insert_cells(cells, start, keys, vals, blocks, bits, n_blocks, anchor_cells, n_anchors):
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
            bits[n_blocks, :] = 0
            n_blocks += 1
        b = vals[j]
        loc = _local(cx, cy, cz)
        if blocks[b, loc] < 0:
            if n_anchors == anchor_cells.shape[0]:
                return i, n_blocks, n_anchors
            blocks[b, loc] = n_anchors
            bits[b, loc >> 6] |= np.uint64(1) << np.uint64(loc & 63)
            anchor_cells[n_anchors, 0] = cx
            anchor_cells[n_anchors, 1] = cy
            anchor_cells[n_anchors, 2] = cz
            n_anchors += 1
    return n, n_blocks, n_anchors


@njit(cache=True, nogil=True)
def _any_anchor_near(cx0, cy0, cz0, keys, vals, bits, found):
    """True when one of the 27 cells around cell c0 holds an anchor. The cell's own block first
    (one probe; the common case: an anchor in the part of the 27 cells it holds), then each
    other block of the 27 cells only when one of its cells is reached (`found` (8,): the
    blocks looked up so far, -2 not yet), from the presence masks `bits`. Only whether one
    exists is asked, so the order of the look-ups does not change the answer."""
    bx0, by0, bz0 = cx0 >> BLOCK_BITS, cy0 >> BLOCK_BITS, cz0 >> BLOCK_BITS
    own = _find_block(keys, vals, _block_key(cx0, cy0, cz0))
    if own >= 0:
        for dx in range(-1, 2):
            cx = cx0 + dx
            if (cx >> BLOCK_BITS) != bx0:
                continue
            for dy in range(-1, 2):
                cy = cy0 + dy
                if (cy >> BLOCK_BITS) != by0:
                    continue
                for dz in range(-1, 2):
                    cz = cz0 + dz
                    if (cz >> BLOCK_BITS) == bz0 and _has(bits, own, _local(cx, cy, cz)):
                        return True
    ax, ay, az = (cx0 - 1) >> BLOCK_BITS, (cy0 - 1) >> BLOCK_BITS, (cz0 - 1) >> BLOCK_BITS
    for j in range(8):
        found[j] = -2
    for dx in range(-1, 2):
        cx = cx0 + dx
        ix = (cx >> BLOCK_BITS) - ax
        for dy in range(-1, 2):
            cy = cy0 + dy
            iy = (cy >> BLOCK_BITS) - ay
            for dz in range(-1, 2):
                cz = cz0 + dz
                iz = (cz >> BLOCK_BITS) - az
                if ax + ix == bx0 and ay + iy == by0 and az + iz == bz0:
                    continue  # the own block: read above
                j = 4 * ix + 2 * iy + iz
                b = found[j]
                if b == -2:
                    b = _find_block(keys, vals, _block_key(cx, cy, cz))
                    found[j] = b
                if b >= 0 and _has(bits, b, _local(cx, cy, cz)):
                    return True
    return False


@njit(cache=True, nogil=True)
def insert_cells_sparse(cells, start, keys, vals, blocks, bits, n_blocks, anchor_cells,
                        n_anchors):  # fmt: skip
    """As insert_cells, but a cell gets an anchor only if none of its 27 cells has one yet.

    Used for free samples: free space needs no anchor per cell, and this bounds its anchors by
    the explored volume / 8..27 (a point is never more than one empty cell from an anchor).
    """
    n = cells.shape[0]
    found = np.empty(8, dtype=np.int64)
    for i in range(start, n):
        if (
            i > start
            and cells[i, 0] == cells[i - 1, 0]
            and cells[i, 1] == cells[i - 1, 1]
            and cells[i, 2] == cells[i - 1, 2]
        ):
            continue  # the previous sample's cell: an anchor is near it by now
        if _any_anchor_near(cells[i, 0], cells[i, 1], cells[i, 2], keys, vals, bits, found):
            continue
        stop, n_blocks, n_anchors = insert_cells(
            cells[i : i + 1], 0, keys, vals, blocks, bits, n_blocks, anchor_cells, n_anchors
        )
        if stop == 0:
            return i, n_blocks, n_anchors
    return n, n_blocks, n_anchors


@njit(cache=True, nogil=True, inline="always")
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
