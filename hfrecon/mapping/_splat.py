"""Issue 18: the Hilbert grid's splat (`_learn.splat_grid`) again only where it can have changed
since the map's last grid of the same lattice.

A cell's splat sums w[a] k(x, a) and k(x, a) over the anchors a in reach, in anchor order from
0, then reads them out; an anchor reaches only the cells of its box (`splat_grid`'s). Between
two output frames the anchors are the same cells (the store only appends) and most weights keep
their bits (side pass: 13-85 % of them move, the last frame none). So the cells in the box of
an anchor that is new or whose weight changed ("dirty") are summed again from 0 by every anchor
whose box holds one of them, in anchor order, with splat_grid's own operations; every other
cell's sums are the last grid's, which had the same terms in the same order; then the read-out
of every cell. The same bits as `splat_grid` (tested). The sums are kept per anchor store by a
weak reference, one lattice's (16 bytes a workspace cell: the splat's two float64 accumulators
that `workspace.WORKSPACE_CELL_BYTES` counts already), for the run's life."""

from __future__ import annotations

import weakref

import numpy as np
from numba import njit

from hfrecon.mapping import _learn  # called, not inlined: no stamp
from hfrecon.mapping._kernels import _quad_d, _readout

# numba caches a kernel on its own file's stamp only; these kernels inline _kernels' code,
# so this file must change whenever _kernels.py does (tests/test_numba_stamps.py checks)
INLINED_SOURCES = {"_kernels.py": "a76be3d70c4ff5cb"}

_MEMOS: dict[int, tuple[weakref.ref, tuple, dict]] = {}
FULL_SHARE = 0.5  # above this share of dirty anchors every cell is summed again (faster)


@njit(cache=True, nogil=True, inline="always")
def _box(cell, s, cutoff, origin, res, shape, lo, hi):
    # splat_grid's box of the anchor in lattice cell `cell`
    for ax in range(3):
        c = (cell[ax] + 0.5) * s
        lo[ax] = max(0, np.int64(np.ceil((c - cutoff - origin[ax]) / res)) - 1)
        hi[ax] = min(shape[ax] - 1, np.int64(np.floor((c + cutoff - origin[ax]) / res)) + 1)


@njit(cache=True, nogil=True, inline="always")
def _touches(redo, lo, hi):
    for i in range(lo[0], hi[0] + 1):
        for j in range(lo[1], hi[1] + 1):
            for k in range(lo[2], hi[2] + 1):
                if redo[i, j, k]:
                    return True
    return False


@njit(cache=True, nogil=True, inline="always")
def _add(a, anchor_cells, s, w, M, cutoff2, origin, res, lo, hi, num, den, redo, only_redo):
    """Anchor a's terms at the cells of its box (at the `redo` cells only with `only_redo`),
    splat_grid's operations. A row (i) or column (i, j) whose partial sum of squared offsets
    is already beyond the cut-off is skipped: _quad_d's sum only grows from there (with a
    1e-12 margin against any rounding difference), so it would return -1 at every cell."""
    prune = cutoff2 * (1.0 + 1e-12)
    c0 = (anchor_cells[a, 0] + 0.5) * s
    c1 = (anchor_cells[a, 1] + 0.5) * s
    c2 = (anchor_cells[a, 2] + 0.5) * s
    for i in range(lo[0], hi[0] + 1):
        x0 = origin[0] + res * i
        d0 = x0 - c0
        q0 = d0 * d0
        if q0 > prune:
            continue
        for j in range(lo[1], hi[1] + 1):
            x1 = origin[1] + res * j
            d1 = x1 - c1
            if q0 + d1 * d1 > prune:
                continue
            for k in range(lo[2], hi[2] + 1):
                if only_redo and not redo[i, j, k]:
                    continue
                x2 = origin[2] + res * k
                q = _quad_d(d0, d1, x2 - c2, M, cutoff2)
                if q >= 0.0:
                    kv = np.exp(-0.5 * q)
                    num[i, j, k] += w[a] * kv
                    den[i, j, k] += kv


@njit(cache=True, nogil=True)
def resplat(anchor_cells, n, s, w, M, cutoff2, origin, res, shape, num, den, dirty):
    """Sum again, in place, `num` / `den` at the cells in the box of every anchor with
    `dirty[a]`. Every anchor whose box holds such a cell
    adds its terms there, in anchor order, from 0: splat_grid's sums at those cells."""
    cutoff = np.sqrt(cutoff2)
    lo = np.empty(3, dtype=np.int64)
    hi = np.empty(3, dtype=np.int64)
    redo = np.zeros((shape[0], shape[1], shape[2]), dtype=np.bool_)
    for a in range(n):
        if dirty[a]:
            _box(anchor_cells[a], s, cutoff, origin, res, shape, lo, hi)
            for i in range(lo[0], hi[0] + 1):
                for j in range(lo[1], hi[1] + 1):
                    for k in range(lo[2], hi[2] + 1):
                        if not redo[i, j, k]:
                            redo[i, j, k] = True
                            num[i, j, k] = 0.0
                            den[i, j, k] = 0.0
    for a in range(n):
        _box(anchor_cells[a], s, cutoff, origin, res, shape, lo, hi)
        if not dirty[a]:
            if not _touches(redo, lo, hi):
                continue
        _add(a, anchor_cells, s, w, M, cutoff2, origin, res, lo, hi, num, den, redo, True)
    return redo


@njit(cache=True, nogil=True)
def readout(num, den, norm, prior, band):
    """splat_grid's read-out of the sums (its own loop); a cell no anchor reaches (its sums
    still the 0.0 they started at) gets the read-out of (0, 0), computed once."""
    n0, n1, n2 = num.shape
    out = np.empty((n0, n1, n2), dtype=np.float32)
    unknown = np.float32(_readout(0.0, 0.0, prior, band))
    for i in range(n0):
        for j in range(n1):
            for k in range(n2):
                z = num[i, j, k]
                mass = den[i, j, k]
                if mass == 0.0 and z == 0.0:
                    out[i, j, k] = unknown
                    continue
                if norm == 1 and mass > 1.0:
                    z /= mass
                    mass = 1.0
                out[i, j, k] = _readout(z, mass, prior, band)
    return out


@njit(cache=True, nogil=True)
def sums(anchor_cells, n, s, w, M, cutoff2, origin, res, shape):
    """splat_grid's sums (num, den) of every anchor, in its order (its own loop)."""
    num = np.zeros((shape[0], shape[1], shape[2]))
    den = np.zeros((shape[0], shape[1], shape[2]))
    cutoff = np.sqrt(cutoff2)
    lo = np.empty(3, dtype=np.int64)
    hi = np.empty(3, dtype=np.int64)
    redo = np.zeros((1, 1, 1), dtype=np.bool_)  # not read
    for a in range(n):
        _box(anchor_cells[a], s, cutoff, origin, res, shape, lo, hi)
        _add(a, anchor_cells, s, w, M, cutoff2, origin, res, lo, hi, num, den, redo, False)
    return num, den


def grid(store, w, M, origin, res, shape, norm, prior, band) -> np.ndarray:
    """`splat_grid(store.cells, store.size, store.spacing, w, M, store.cutoff**2, origin, res,
    shape, norm, prior, band)`, the same bits, re-summed only where the anchors changed since
    this store's last grid on the same lattice (a fresh array each call)."""
    n = int(store.size)
    cells = store.cells
    cutoff2 = float(store.cutoff) ** 2
    args = (float(store.spacing), M, cutoff2, origin, float(res), shape)
    key = (args[0], M.tobytes(), cutoff2, origin.tobytes(), args[4], shape.tobytes())
    entry = _MEMOS.get(id(store))
    memo = entry[2] if entry is not None and entry[0]() is store and entry[1] == key else None
    if memo is not None and not (
        memo["n"] <= n and np.array_equal(memo["cells"], cells[: memo["n"]])
    ):
        memo = None
    if n == 0:
        return _learn.splat_grid(cells, n, args[0], w, *args[1:], norm, prior, band)
    dirty = np.ones(n, bool)
    if memo is not None:
        old = memo["n"]
        now = np.ascontiguousarray(w[:old], np.float64)
        dirty[:old] = memo["w"].view(np.uint64) != now.view(np.uint64)
    if memo is None or dirty.mean() > FULL_SHARE:
        num, den = sums(cells, n, args[0], w, *args[1:])
    else:
        num, den = memo["num"], memo["den"]
        del _MEMOS[id(store)]  # summed in place: kept again only once the sums are whole
        if dirty.any():
            resplat(cells, n, args[0], w, *args[1:], num, den, dirty)
    ref = weakref.ref(store, lambda _, k=id(store): _MEMOS.pop(k, None))
    memo = dict(n=n, cells=cells[:n].copy(), w=np.array(w[:n], np.float64), num=num, den=den)
    _MEMOS[id(store)] = (ref, key, memo)
    return readout(num, den, norm, prior, band)
