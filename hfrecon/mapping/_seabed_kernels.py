"""Numba kernels of the seabed free space (seabed_free.py, issue 18, thirteenth pass): the frame's
tile tallies, the tiles' seabed heights under points and the samples' repetition, each one
loop instead of a dozen small numpy calls (`np.unique`, `np.bincount`, `searchsorted`,
`np.repeat`, ...: ~0.3 ms a frame of call overhead on the side pass). The same operations in
the same order as the numpy code they replace (kept in tests/test_seabed_free.py as the
reference), so the same bits: each tile's sums accumulate the frame's points in their order from
0.0 (as `np.bincount`) and are then added to the running sums; a tile's height is its sums'
quotient; the rows of new tiles follow their sorted keys."""

from __future__ import annotations

import numpy as np
from numba import njit

_CLIP = float(2**30)


@njit(cache=True, nogil=True, inline="always")
def _tile_key(x, y, tile):
    """`SeabedFree._keys` of one point: its tile (ix, iy) packed as ix * 2^32 + iy."""
    ix = np.int64(min(max(np.floor(x / tile), -_CLIP), _CLIP))
    iy = np.int64(min(max(np.floor(y / tile), -_CLIP), _CLIP))
    return (ix << 32) + iy


@njit(cache=True, nogil=True)
def frame_tiles(points, z, band, tile):
    """The frame's tiles of its seabed hits (|p_z - z| <= band) and the hits above that band:
    their sorted distinct keys (m,) and per tile (m, 3) the sum of the seabed hits' heights,
    their count and the count of the hits above, each summed in point order from 0.0."""
    n = points.shape[0]
    top = z + band
    keys = np.empty(n, np.int64)
    zs = np.empty(n)
    bed = np.empty(n)
    q = 0
    for r in range(n):
        pz = points[r, 2]
        b = abs(pz - z) <= band
        if b or pz > top:
            keys[q] = _tile_key(points[r, 0], points[r, 1], tile)
            zs[q] = pz
            bed[q] = 1.0 if b else 0.0
            q += 1
    keys = keys[:q]
    order = np.argsort(keys, kind="mergesort")  # stable: each tile's points in their order
    m = 0
    for t in range(q):
        if t == 0 or keys[order[t]] != keys[order[t - 1]]:
            m += 1
    ukeys = np.empty(m, np.int64)
    add = np.zeros((m, 3))
    u = -1
    for t in range(q):
        r = order[t]
        if t == 0 or keys[r] != keys[order[t - 1]]:
            u += 1
            ukeys[u] = keys[r]
        add[u, 0] += zs[r] * bed[r]
        add[u, 1] += bed[r]
        add[u, 2] += 1.0 - bed[r]
    return ukeys, add


@njit(cache=True, nogil=True, inline="always")
def _row(sorted_keys, order, key):
    """`_TileIndex.find` of one key: its row, or -1."""
    t = sorted_keys.size
    pos = min(np.searchsorted(sorted_keys, key), t - 1)
    return order[pos] if sorted_keys[pos] == key else -1


@njit(cache=True, nogil=True)
def near_bed(points, z, band):
    """The indices of the points within `band` of the height `z` (`np.flatnonzero`)."""
    out = np.empty(points.shape[0], np.int64)
    q = 0
    for r in range(points.shape[0]):
        if abs(points[r, 2] - z) <= band:
            out[q] = r
            q += 1
    return out[:q]


@njit(cache=True, nogil=True)
def below(points, near, draws, per_hit, keep, z, tile, sorted_keys, order, sums, tile_min):
    """Each seabed hit near[i]'s floor(per_hit + draws[i]) samples (0 where `keep` (len(near)
    bools; empty: all) is False): those counts, the hit of each (`np.repeat`), a copy of its
    point, and the seabed height under it (`SeabedFree.local`: its tile's mean seabed-hit
    height where the tile has `tile_min` of them, else `z`)."""
    m = near.size
    cnt = np.empty(m, np.int64)
    total = 0
    for i in range(m):
        c = np.int64(np.floor(per_hit + draws[i]))
        if keep.size and not keep[i]:
            c = 0
        cnt[i] = c
        total += c
    hit = np.empty(total, np.int64)
    out = np.empty((total, 3))
    floor = np.empty(total)
    q = 0
    for i in range(m):
        if cnt[i] == 0:
            continue
        r = near[i]
        h = z
        if tile > 0 and sorted_keys.size:
            row = _row(sorted_keys, order, _tile_key(points[r, 0], points[r, 1], tile))
            if row >= 0 and sums[row, 1] >= tile_min:
                h = sums[row, 0] / sums[row, 1]
        for _ in range(cnt[i]):
            hit[q] = r
            out[q, 0], out[q, 1], out[q, 2] = points[r, 0], points[r, 1], points[r, 2]
            floor[q] = h
            q += 1
    return cnt, hit, out, floor


@njit(cache=True, nogil=True)
def add_heights(points, hist, limit, bin_):
    """Count each point's height bin floor((z + limit) / bin_) into `hist` (bins outside it
    left out); returns the bins [lo, hi) the frame touched ((0, 0): none)."""
    lo = hist.size
    hi = 0
    for r in range(points.shape[0]):
        i = np.int64(np.floor((points[r, 2] + limit) / bin_))
        if 0 <= i < hist.size:
            hist[i] += 1
            lo = min(lo, i)
            hi = max(hi, i + 1)
    return (lo, hi) if hi > 0 else (0, 0)


@njit(cache=True, nogil=True)
def _peak_below(smooth, lo, separate):
    """The densest bin below `lo` standing `separate` times over the
    lowest value between it and `lo` (the first of equal ones), or -1."""
    best = -1
    dip = np.iinfo(np.int64).max
    for t in range(lo - 1, -1, -1):  # dip: the lowest value of smooth[t:lo]
        dip = min(dip, smooth[t])
        if smooth[t] > separate * dip and (best < 0 or smooth[t] >= smooth[best]):
            best = t
    return best


@njit(cache=True, nogil=True)
def estimate(hist, a, b, k, w, lowest, min_hits, below_above, below_layer, separate):
    """`SeabedFree._estimate` on the occupied bins [a, b) of `hist` (int64): the bin (an integer,
    from which the caller makes the height) of the median hit of the seabed's layer, or -1.
    Integer sums throughout: the same numbers as its numpy code."""
    off = max(a - k, 0)
    end = min(b + k, hist.size)
    if end - off < 2 * k + 1:  # "same" would return the kernel's length
        off, end = 0, hist.size
    n = end - off
    h = hist[off:end]
    smooth = np.empty(n, np.int64)  # np.convolve(h, ones(2k + 1), "same")
    for i in range(n):
        acc = 0
        for j in range(max(0, i - k), min(n, i + k + 1)):
            acc += h[j]
        smooth[i] = acc
    mode = np.int64(np.argmax(smooth))
    while mode >= 0:
        lo, hi = max(mode - w, 0), min(mode + w + 1, n)
        total = 0
        for j in range(lo, hi):
            total += h[j]
        if total < min_hits:
            return -1
        below = 0
        for j in range(lo):
            below += h[j]
        above = 0
        for j in range(hi, n):
            above += h[j]
        if not lowest or below <= max(below_above * above, below_layer * total):
            half = 0.5 * total
            acc = 0
            for j in range(lo, hi):  # np.searchsorted(np.cumsum(layer), half) (side left)
                acc += h[j]
                if acc >= half:
                    return off + j
            return off + hi
        mode = _peak_below(smooth, lo, separate)
    return -1
