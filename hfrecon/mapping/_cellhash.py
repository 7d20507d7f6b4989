"""The cell tallies of the Hilbert map's hit gates (issue 16, eleventh pass: hit_ratio.py,
hit_support.py): an open-addressing hash table of lattice cells (packed int64 keys, -1 empty,
linear probing, the callers keep it at most half full) with float64 tallies beside it."""

from __future__ import annotations

import numpy as np
from numba import njit

_EMPTY = np.int64(-1)
_BITS = 21
_MASK = (1 << _BITS) - 1
_LIM = 2 ** (_BITS - 1) - 1


@njit(cache=True, nogil=True, inline="always")
def _slot(keys, key):
    """The slot of `key` in the open-addressing table (its own, or the empty one it takes)."""
    mask = keys.size - 1
    h = np.uint64(key) * np.uint64(0x9E3779B97F4A7C15)
    i = np.int64(h >> np.uint64(40)) & mask
    while keys[i] != key and keys[i] != -1:
        i = (i + 1) & mask
    return i


@njit(cache=True, nogil=True, inline="always")
def _key(x, y, z, s, lim):
    i = min(max(np.int64(np.floor(x / s)), -lim), lim) + lim
    j = min(max(np.int64(np.floor(y / s)), -lim), lim) + lim
    k = min(max(np.int64(np.floor(z / s)), -lim), lim) + lim
    return (i << 42) | (j << 21) | k


@njit(cache=True, nogil=True)
def _add_hits(P, s, keys, hits, lim, out_keys, size):
    for r in range(P.shape[0]):
        key = _key(P[r, 0], P[r, 1], P[r, 2], s, lim)
        i = _slot(keys, key)
        if keys[i] == -1:
            keys[i] = key
            size += 1
        hits[i] += 1.0
        out_keys[r] = key
    return size


@njit(cache=True, nogil=True)
def _insert(new, nh, np_, keys, hits, passes):
    for q in range(new.size):
        i = _slot(keys, new[q])
        keys[i], hits[i], passes[i] = new[q], nh[q], np_[q]
