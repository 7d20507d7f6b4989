"""The Bayesian step's features of one point from the anchor store's presence bits (issue 18,
fourteenth pass): every anchor within the cut-off of the 27 cells around the point, in the
scan order of `_kernels._hash_all` (dx, dy, dz ascending), with its kernel value, for a
diagonal L (the default's).

`_bayes._features` walks the 27 cells one by one: a cut-off test, a block, an id read and an
"is there an anchor" branch per cell (most cells of a free sample are empty: 1.4 anchors in
reach of a free sample on the side pass, 6.8 of a hit). Here the cells' presence comes from the
blocks' bit masks (`AnchorStore.bits`, one uint64 per block and x-slab: a (y, z) column of 8
cells is one byte of it) as one 27-bit mask, cell t = 9 i + 3 j + k: 3 bits a column of the 9
(i, j) columns, ANDed with the 27 cut-off tests (as bits, no branch); the ids are read only for
the set bits, lowest first (the scan order). The cut-off test is `_features`' one ((d_x^2 +
d_y^2) + d_z^2 <= cut-off^2: its earlier exits are the same test, as adding a square never makes
a sum smaller); the values the same product of the same axis factors exp(-M_aa d^2 / 2), each
computed once when an anchor needs it. So the same anchors, in the same order, with the same
values: the same bits (tests/test_anchor_lookups.py).
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numba.cpython.unsafe.numbers import trailing_zeros

from hfrecon.mapping._lattice import BLOCK_BITS, _block_key, _find_block, _local

# numba caches a kernel on its own file's stamp only; these kernels inline _lattice's look-ups,
# so this file must change whenever _lattice.py does (tests/test_numba_stamps.py checks)
INLINED_SOURCES = {"_lattice.py": "ce50605e37b72ac1"}

_U = np.uint64
_SLAB = 0x1FF  # the 9 cells of x offset i (bits 9 i .. 9 i + 8)
_ROW = 0x7 | (0x7 << 9) | (0x7 << 18)  # the 9 cells of y offset j, shifted by 3 j
_COL = 0b001001001001001001001001001  # the 9 cells of z offset k, shifted by k


@njit(cache=True, nogil=True, inline="always")
def features_bits(x, s, M, cutoff2, keys, vals, blocks, bits, out_v, out_i, found, ax):
    """`_bayes._features` for a diagonal M (see the module): the anchors in reach of x into
    (out_v, out_i), their number returned. found (8,) int64 and ax (3, 3, 3) float64: scratch."""
    cx0 = np.int64(np.floor(x[0] / s))
    cy0 = np.int64(np.floor(x[1] / s))
    cz0 = np.int64(np.floor(x[2] / s))
    bx = (cx0 - 1) >> BLOCK_BITS
    by = (cy0 - 1) >> BLOCK_BITS
    bz = (cz0 - 1) >> BLOCK_BITS
    sz = ((cz0 + 1) >> BLOCK_BITS) - bz  # 1: the 3 z cells straddle two blocks
    for ix in range(((cx0 + 1) >> BLOCK_BITS) - bx + 1):  # the blocks the 27 cells lie in
        for iy in range(((cy0 + 1) >> BLOCK_BITS) - by + 1):
            for iz in range(sz + 1):
                key = _block_key(
                    (bx + ix) << BLOCK_BITS, (by + iy) << BLOCK_BITS, (bz + iz) << BLOCK_BITS
                )
                found[4 * ix + 2 * iy + iz] = _find_block(keys, vals, key)
    for a in range(3):  # offsets and squares per axis, as `_features`
        d = x[0] - (cx0 + (a - 1) + 0.5) * s
        ax[0, 0, a], ax[1, 0, a] = d, d * d
        d = x[1] - (cy0 + (a - 1) + 0.5) * s
        ax[0, 1, a], ax[1, 1, a] = d, d * d
        d = x[2] - (cz0 + (a - 1) + 0.5) * s
        ax[0, 2, a], ax[1, 2, a] = d, d * d
    p = _U((cz0 - 1) & 7)  # the lowest z cell's bit in its column's byte (two bytes: straddle)
    rz0, rz1, rz2 = ax[1, 2, 0], ax[1, 2, 1], ax[1, 2, 2]
    mask = np.int64(0)
    for i in range(3):
        cx = cx0 + i - 1
        ix = (cx >> BLOCK_BITS) - bx
        wx = cx & 7
        r0 = ax[1, 0, i]
        for j in range(3):
            cy = cy0 + j - 1
            q = 4 * ix + 2 * ((cy >> BLOCK_BITS) - by)
            b0 = found[q]
            b1 = found[q + sz]
            w0 = bits[b0, wx] if b0 >= 0 else _U(0)
            w1 = bits[b1, wx] if b1 >= 0 else _U(0)
            sh = _U((cy & 7) << 3)
            col = ((w0 >> sh) & _U(255)) | (((w1 >> sh) & _U(255)) << _U(8))
            r1 = r0 + ax[1, 1, j]
            cut = (
                np.int64(r1 + rz0 <= cutoff2)
                | (np.int64(r1 + rz1 <= cutoff2) << 1)
                | (np.int64(r1 + rz2 <= cutoff2) << 2)
            )
            mask |= (np.int64((col >> p) & _U(7)) & cut) << (9 * i + 3 * j)
    if mask == 0:
        return 0
    for a in range(3):  # the axis factors the anchors in reach use
        if mask & (_SLAB << (9 * a)):
            d = ax[0, 0, a]
            ax[2, 0, a] = np.exp(-0.5 * M[0, 0] * d * d)
        if mask & (_ROW << (3 * a)):
            d = ax[0, 1, a]
            ax[2, 1, a] = np.exp(-0.5 * M[1, 1] * d * d)
        if mask & (_COL << a):
            d = ax[0, 2, a]
            ax[2, 2, a] = np.exp(-0.5 * M[2, 2] * d * d)
    m = 0
    while mask:  # the set bits, lowest first: the scan order
        t = trailing_zeros(mask)  # pyright: ignore[reportCallIssue] (a numba intrinsic)
        mask &= mask - 1
        i, j, k = t // 9, (t // 3) % 3, t % 3
        cx, cy, cz = cx0 + i - 1, cy0 + j - 1, cz0 + k - 1
        q = 4 * ((cx >> BLOCK_BITS) - bx) + 2 * ((cy >> BLOCK_BITS) - by) + (cz >> BLOCK_BITS) - bz
        out_i[m] = blocks[found[q], _local(cx, cy, cz)]
        out_v[m] = ax[2, 0, i] * ax[2, 1, j] * ax[2, 2, k]
        m += 1
    return m
