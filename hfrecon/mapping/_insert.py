"""The Hilbert map's anchor insertion for one frame's dataset in one kernel call (issue 18,
fourteenth pass): the hits' cells (label 1), then the other points' cells where no anchor is
in their 27 cells (`sparse_free_anchors`), as `AnchorStore.insert(X[y == 1])` and then
`insert_sparse(X[y != 1])` did, without their numpy (the two selections, the cells'
`floor(X / s)` and their copies: ~60 us a frame of ~5000 points). The cells are the same
numbers (`np.int64(np.floor(x / s))` is `cells_of`'s), visited in the same order, and inserted
by `_lattice.insert_cells`, so the same anchors with the same ids.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from hfrecon.mapping._lattice import _any_anchor_near, insert_cells

# numba caches a kernel on its own file's stamp only; these kernels inline _lattice's,
# so this file must change whenever _lattice.py does (tests/test_numba_stamps.py checks)
INLINED_SOURCES = {"_lattice.py": "ce50605e37b72ac1"}


@njit(cache=True, nogil=True)
def insert_labelled(X, y, s, phase, start, keys, vals, blocks, bits, n_blocks, anchor_cells,
                    n_anchors):  # fmt: skip
    """Anchors for the points X (n, 3) with labels y (n,): phase 0 the hits' (y == 1) cells,
    phase 1 the others' (sparse), from point `start` of `phase` on. Stops when a store is full
    and returns (phase, index reached, n_blocks, n_anchors) for the caller to grow the store
    and call again; (2, 0, ...) when done."""
    n = X.shape[0]
    one = np.empty((1, 3), dtype=np.int64)
    found = np.empty(8, dtype=np.int64)
    for ph in range(phase, 2):
        prev = False  # a previous sparse point's cell is in (px, py, pz)
        px = py = pz = np.int64(0)
        for i in range(start if ph == phase else 0, n):
            if (y[i] == 1.0) != (ph == 0):
                continue
            cx = np.int64(np.floor(X[i, 0] / s))
            cy = np.int64(np.floor(X[i, 1] / s))
            cz = np.int64(np.floor(X[i, 2] / s))
            if ph == 1:
                if prev and cx == px and cy == py and cz == pz:
                    continue  # the previous point's cell: an anchor is near it by now
                prev = True
                px, py, pz = cx, cy, cz
                if _any_anchor_near(cx, cy, cz, keys, vals, bits, found):
                    continue
            one[0, 0], one[0, 1], one[0, 2] = cx, cy, cz
            stop, n_blocks, n_anchors = insert_cells(
                one, 0, keys, vals, blocks, bits, n_blocks, anchor_cells, n_anchors
            )
            if stop == 0:
                return ph, i, n_blocks, n_anchors
    return 2, 0, n_blocks, n_anchors
