"""The default's Bayesian step in one written-out kernel (issue 18, fourteenth pass): a diagonal
L, no feature normalisation. `_bayes.bayes_hash` stores each point's anchors and values
(`_scan.features_bits`) and then walks them; here each anchor's minibatch row, z and mass are
taken as the mask's bit is found, the store and the second walk gone (x0.89 of the kernel on
captured frames; as a case of a shared inlined loop it ran slower, so it is its own kernel).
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
_SLAB = 0x1FF  # as `_scan`
_ROW = 0x7 | (0x7 << 9) | (0x7 << 18)
_COL = 0b001001001001001001001001001


@njit(cache=True, nogil=True)
def bayes_fused(X, s, M, cutoff2, keys, vals, blocks, bits, y, sw, orders, mu, prec, slot,
                minibatch):  # fmt: skip
    """`_bayes.bayes_hash` for a diagonal M without normalisation (the default), written out
    as one loop: `_scan.features_bits`' mask (the same code), then each anchor's table row, z
    and mass as its bit is found (lowest first: the same order), `_bayes._visit`'s sigmoid
    (the same expressions): the same sums, so the same bits."""
    weighted = sw.size > 0
    n = X.shape[0]
    cap = min(n, minibatch) * 27
    touched = np.empty(cap, dtype=np.int64)
    loc = np.empty((cap, 3), dtype=np.float64)
    top_v = np.empty(27, dtype=np.float64)
    top_t = np.empty(27, dtype=np.int64)
    ax = np.empty((3, 3, 3), dtype=np.float64)
    found = np.empty(8, dtype=np.int64)
    for e in range(orders.shape[0]):
        for b0 in range(0, n, minibatch):
            b1 = min(n, b0 + minibatch)
            nt = 0
            for ii in range(b0, b1):
                i = orders[e, ii]
                x = X[i]
                cx0 = np.int64(np.floor(x[0] / s))
                cy0 = np.int64(np.floor(x[1] / s))
                cz0 = np.int64(np.floor(x[2] / s))
                bx = (cx0 - 1) >> BLOCK_BITS
                by = (cy0 - 1) >> BLOCK_BITS
                bz = (cz0 - 1) >> BLOCK_BITS
                sz = ((cz0 + 1) >> BLOCK_BITS) - bz
                for ix in range(((cx0 + 1) >> BLOCK_BITS) - bx + 1):
                    for iy in range(((cy0 + 1) >> BLOCK_BITS) - by + 1):
                        for iz in range(sz + 1):
                            key = _block_key(
                                (bx + ix) << BLOCK_BITS,
                                (by + iy) << BLOCK_BITS,
                                (bz + iz) << BLOCK_BITS,
                            )
                            found[4 * ix + 2 * iy + iz] = _find_block(keys, vals, key)
                for a in range(3):
                    d = x[0] - (cx0 + (a - 1) + 0.5) * s
                    ax[0, 0, a], ax[1, 0, a] = d, d * d
                    d = x[1] - (cy0 + (a - 1) + 0.5) * s
                    ax[0, 1, a], ax[1, 1, a] = d, d * d
                    d = x[2] - (cz0 + (a - 1) + 0.5) * s
                    ax[0, 2, a], ax[1, 2, a] = d, d * d
                p = _U((cz0 - 1) & 7)
                rz0, rz1, rz2 = ax[1, 2, 0], ax[1, 2, 1], ax[1, 2, 2]
                mask = np.int64(0)
                for i3 in range(3):
                    cx = cx0 + i3 - 1
                    ix = (cx >> BLOCK_BITS) - bx
                    wx = cx & 7
                    r0 = ax[1, 0, i3]
                    for j3 in range(3):
                        cy = cy0 + j3 - 1
                        q = 4 * ix + 2 * ((cy >> BLOCK_BITS) - by)
                        bb0 = found[q]
                        bb1 = found[q + sz]
                        w0 = bits[bb0, wx] if bb0 >= 0 else _U(0)
                        w1 = bits[bb1, wx] if bb1 >= 0 else _U(0)
                        sh = _U((cy & 7) << 3)
                        col = ((w0 >> sh) & _U(255)) | (((w1 >> sh) & _U(255)) << _U(8))
                        r1 = r0 + ax[1, 1, j3]
                        cut = (
                            np.int64(r1 + rz0 <= cutoff2)
                            | (np.int64(r1 + rz1 <= cutoff2) << 1)
                            | (np.int64(r1 + rz2 <= cutoff2) << 2)
                        )
                        mask |= (np.int64((col >> p) & _U(7)) & cut) << (9 * i3 + 3 * j3)
                if mask == 0:
                    continue
                for a in range(3):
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
                z = 0.0
                mass = 0.0
                while mask:
                    t = trailing_zeros(mask)  # pyright: ignore[reportCallIssue] (numba)
                    mask &= mask - 1
                    i3, j3, k3 = t // 9, (t // 3) % 3, t % 3
                    cx, cy, cz = cx0 + i3 - 1, cy0 + j3 - 1, cz0 + k3 - 1
                    q = (
                        4 * ((cx >> BLOCK_BITS) - bx)
                        + 2 * ((cy >> BLOCK_BITS) - by)
                        + (cz >> BLOCK_BITS)
                        - bz
                    )
                    aid = blocks[found[q], _local(cx, cy, cz)]
                    v = ax[2, 0, i3] * ax[2, 1, j3] * ax[2, 2, k3]
                    tt = slot[aid] - 1
                    if tt < 0:
                        tt = nt
                        slot[aid] = nt + 1
                        touched[nt] = aid
                        loc[nt, 0] = mu[aid]
                        loc[nt, 1] = 0.0
                        loc[nt, 2] = 0.0
                        nt += 1
                    top_t[m] = tt
                    top_v[m] = v
                    z += loc[tt, 0] * v
                    mass += v
                    m += 1
                sig = 1.0 / (1.0 + np.exp(-z))  # `_bayes._visit`
                err = sig - y[i]
                cur = sig * (1.0 - sig) * mass
                if weighted:
                    err *= sw[i]
                    cur *= sw[i]
                for j in range(m):
                    tt = top_t[j]
                    loc[tt, 1] += err * top_v[j]
                    loc[tt, 2] += cur * top_v[j]
            for t in range(nt):
                a = touched[t]
                prec[a] += loc[t, 2]
                mu[a] -= loc[t, 1] / prec[a]
                slot[a] = 0
