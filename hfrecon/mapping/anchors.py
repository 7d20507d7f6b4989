"""The anchor store: anchors merged on a lattice, found by a blocked hash or a KD-tree.

An anchor is a lattice cell of spacing `spacing` holding at least one data point; it sits at the
cell centre and owns one weight. Data falling in a cell that already has an anchor merge into it,
so the store grows with the explored volume, not with the number of frames.
"""

from __future__ import annotations

import numpy as np

from hfrecon.mapping import _kernels as K
from hfrecon.mapping import _learn as L
from hfrecon.mapping._insert import insert_labelled

#: Every anchor within this many spacings of a point lies in the 27 cells around the point's
#: cell (anchors sit at cell centres), so the hash's look-up is exact up to this radius.
REACH = 1.5


class AnchorStore:
    """Lattice anchors with O(1) neighbour look-up; ids are assigned in insertion order."""

    def __init__(self, spacing: float, search: str = "hash"):
        if search not in ("hash", "kdtree"):
            raise ValueError(f"neighbour search {search!r}: expected 'hash' or 'kdtree'")
        self.spacing = float(spacing)
        self.search = search
        self.cutoff = REACH * self.spacing * (1.0 - 1e-9)
        self.keys = np.full(1024, K.EMPTY, dtype=np.int64)
        self.vals = np.full(1024, -1, dtype=np.int32)
        self.blocks = np.empty((64, K.BLOCK_CELLS), dtype=np.int32)
        self.bits = np.zeros((64, K.BLOCK_CELLS // 64), dtype=np.uint64)  # the cells' presence
        self.cells = np.empty((4096, 3), dtype=np.int64)
        self.n_blocks = 0
        self.size = 0
        self._tree = None
        self._tree_size = -1

    def cells_of(self, points: np.ndarray) -> np.ndarray:
        """Lattice cells (n,3) int64 of points (n,3)."""
        return np.floor(points / self.spacing).astype(np.int64)

    def insert(self, points: np.ndarray) -> int:
        """Add anchors for the cells of `points` (n,3) that have none; returns how many."""
        return self.insert_cells(self.cells_of(np.ascontiguousarray(points, dtype=np.float64)))

    def insert_sparse(self, points: np.ndarray) -> int:
        """Add anchors only for cells of `points` with no anchor in their 27 cells; how many."""
        cells = self.cells_of(np.ascontiguousarray(points, dtype=np.float64))
        return self.insert_cells(cells, sparse=True)

    def insert_labelled(self, X: np.ndarray, y: np.ndarray) -> int:
        """`insert(X[y == 1])` then `insert_sparse(X[y != 1])` in one kernel (_insert.py): the
        same anchors, the same ids; returns how many were added."""
        before = self.size
        X = np.ascontiguousarray(X, dtype=np.float64)
        y = np.ascontiguousarray(y, dtype=np.float64)
        phase, i = 0, 0
        while phase < 2:
            look = (self.keys, self.vals, self.blocks, self.bits)
            phase, i, self.n_blocks, self.size = insert_labelled(
                X, y, self.spacing, phase, i, *look, self.n_blocks, self.cells, self.size
            )
            if phase < 2:
                self._grow()
        return self.size - before

    def insert_cells(self, cells: np.ndarray, sparse: bool = False) -> int:
        """Add anchors for the lattice cells (n,3) int64 that have none; returns how many."""
        before = self.size
        cells = np.ascontiguousarray(cells, dtype=np.int64)
        fn = K.insert_cells_sparse if sparse else K.insert_cells
        i = 0
        while i < len(cells):
            look = (self.keys, self.vals, self.blocks, self.bits)
            i, self.n_blocks, self.size = fn(cells, i, *look, self.n_blocks, self.cells, self.size)
            if i < len(cells):
                self._grow()
        return self.size - before

    def _grow(self) -> None:
        """Double whichever store is full (table at half load, blocks, anchors)."""
        if 2 * (self.n_blocks + 1) > self.keys.size:
            self.keys, self.vals = K.rehash(self.keys, self.vals, 2 * self.keys.size)
        if self.n_blocks == self.blocks.shape[0]:
            self.blocks, self.bits = _grown(self.blocks), _grown(self.bits)
        if self.size == self.cells.shape[0]:
            self.cells = _grown(self.cells)

    def centres(self) -> np.ndarray:
        """Anchor positions (num_anchors, 3) float64, in id order."""
        return (self.cells[: self.size] + 0.5) * self.spacing

    def nbytes(self) -> int:
        """Bytes held by the look-up structure and the anchor cells."""
        look = self.keys.nbytes + self.vals.nbytes + self.blocks.nbytes + self.bits.nbytes
        return int(look + self.cells.nbytes)

    def lookup(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The hash's arrays as the kernels take them: (keys, vals, blocks)."""
        return self.keys, self.vals, self.blocks

    def features(self, X: np.ndarray, M: np.ndarray, k: int, norm: int):
        """Sparse features of X (n,3): ids (n,k) int32 (-1 pads), values (n,k) float64."""
        X = np.ascontiguousarray(X, dtype=np.float64)
        c2 = self.cutoff**2
        if self.search == "hash":
            return K.features_hash(
                X, self.spacing, M, c2, k, norm, self.keys, self.vals, self.blocks
            )
        cand = self._kdtree_candidates(X)
        return K.features_candidates(X, cand, self.cells, self.spacing, M, c2, k, norm)

    def query(
        self, X: np.ndarray, M: np.ndarray, k: int, norm: int, w: np.ndarray, readout=(0.0, 0.0)
    ):
        """P(occupied) for X (n,3), (n,) float64; readout = (anchor prior, weak band), see
        `_kernels._readout` ((0, 0): sigmoid(w . phi(x)))."""
        X = np.ascontiguousarray(X, dtype=np.float64)
        prior, band = readout
        if self.search == "hash":
            c2 = self.cutoff**2
            return K.query_hash(
                X, self.spacing, M, c2, k, norm, self.keys, self.vals, self.blocks, w, prior, band
            )
        idx, val = self.features(X, M, k, norm)
        return L.predict(idx, val, w, prior, band)

    def _kdtree_candidates(self, X: np.ndarray) -> np.ndarray:
        """Anchor ids within the cut-off of each point (n,27), -1 where fewer, by a KD-tree."""
        from scipy.spatial import KDTree  # scipy's KDTree is its cKDTree (same queries)

        if self.size == 0:
            return np.full((len(X), 1), -1, dtype=np.int64)
        if self._tree is None or self._tree_size != self.size:
            self._tree = KDTree(self.centres())
            self._tree_size = self.size
        # at most one anchor per cell and all within reach lie in 27 cells
        kk = min(27, self.size)
        _, ids = self._tree.query(X, k=kk, distance_upper_bound=self.cutoff * (1 + 1e-6))
        ids = np.asarray(ids, dtype=np.int64).reshape(len(X), kk)
        ids[ids >= self.size] = -1
        return ids


def _grown(a: np.ndarray) -> np.ndarray:
    out = np.empty((2 * a.shape[0],) + a.shape[1:], dtype=a.dtype)
    out[: a.shape[0]] = a
    return out
