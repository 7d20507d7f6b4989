"""Neighbour-supported hits for the Hilbert map (issue 16, eleventh pass; `hilbert.hit_support`,
0 = off): a radius outlier filter on the map's steps. The map counts its hits per cell of a
lattice of `hit_support_cell` metres (0: the anchor spacing); a hit's support is the hits so far
in the 27 cells around its own (this frame's included), itself left out, and its SGD step is
scaled by

    g = clip(support / hit_support, hit_support_floor, 1).

A speckle outlier (c172-orbit-noisy: 3 % of the returns, uniform over the sonar's field of view)
lands where nothing else does, so it stops making a blob that reads occupied (one hit raises
the map's logit by ~3 over its 27 anchors); a surface hit, however sparse the pass, lies beside
the other hits of its own scan. The free samples of the hit's ray are not scaled. The frame's
hits are all counted before any support is read (sums of whole numbers), so the order of the
hits within a frame does not matter."""

from __future__ import annotations

from typing import Any

import numpy as np

from hfrecon.errors import InputError
from hfrecon.mapping import _cellblocks as CB
from hfrecon.mapping._cellhash import _LIM

__all__ = ["HitSupport"]


class HitSupport:
    """Per-cell hit counts (a blocked grid, `_cellblocks`) and the support gates they give."""

    def __init__(self, support: float, floor: float, cell: float, peak: int = 0):
        self.support, self.floor, self.cell = float(support), float(floor), float(cell)
        self.peak = int(peak)  # > 0: the "peak" form, this many cells around
        self._empty(256 if self.enabled else 2)  # (off: every map has one)

    def _empty(self, slots: int) -> None:
        self._keys = np.full(slots, -1, np.int64)  # the block table: block keys, -1 empty
        self._rows = np.zeros(slots, np.int32)  # each block's row of _tally
        self._tally = np.zeros((slots // 2, CB.CELLS))  # per block, the hits of its 64 cells
        self._present = np.zeros(slots // 2, np.uint64)  # per block, its cells ever hit
        self._blocks = 0
        self.size = 0  # cells with hits

    @classmethod
    def from_params(cls, p: Any) -> HitSupport:
        cell = p.hit_support_cell if p.hit_support_cell > 0 else p.anchor_spacing
        return cls(p.hit_support, p.hit_support_floor, cell, p.hit_support_peak)

    @property
    def enabled(self) -> bool:
        return self.support > 0

    def _reserve(self, extra: int) -> None:
        """Room for `extra` more blocks (the table at most half full)."""
        if 2 * (self._blocks + extra) <= self._keys.size:
            return
        cap = self._keys.size
        while 2 * (self._blocks + extra) > cap:
            cap *= 2
        keys, hits = self.cells()
        self._empty(cap)
        self._put(keys, hits)

    def cells(self) -> tuple[np.ndarray, np.ndarray]:
        """Every cell with hits: packed keys (`_cellhash._key`) and hits, in no order."""
        return CB.cells(self._keys, self._rows, self._tally, self._present)

    def _put(self, keys: np.ndarray, h: np.ndarray) -> None:
        """Insert cells with their counts (the keys distinct and not in the grid; room made
        for one block a key)."""
        keys = np.ascontiguousarray(keys, np.int64)
        grid = (self._keys, self._rows, self._tally, self._present, self._blocks)
        self._blocks, added = CB.put_cells(keys, np.asarray(h, np.float64), *grid)
        self.size += added

    def scale(self, points: np.ndarray, sw: np.ndarray | None, n: int) -> np.ndarray | None:
        """The step weights (n,) with the first len(points) (the hits) scaled by their
        support; `sw` itself when off (None: every weight 1)."""
        if not self.enabled or len(points) == 0:
            return sw
        P = np.ascontiguousarray(points, np.float64)
        self._reserve(len(P))
        hk = np.empty(len(P), np.int64)
        grid = (self._keys, self._rows, self._tally, self._present, self._blocks)
        self._blocks, added = CB.add_hits(P, self.cell, _LIM, *grid, hk)
        self.size += added
        out = np.ones(n) if sw is None else np.array(sw, np.float64)
        CB.gates(hk, self.peak, self.support, self.floor, self._keys, self._rows, self._tally, out)
        return out

    def state(self) -> dict[str, Any]:
        """What `restore` reads back (a saved map's extra arrays); empty when off."""
        if not self.enabled:
            return {}
        keys, hits = self.cells()
        order = np.argsort(keys, kind="stable")
        return {"support_keys": keys[order], "support_hits": hits[order]}

    def restore(self, s: dict[str, Any]) -> None:
        k, h = s.get("support_keys"), s.get("support_hits")
        if not self.enabled or k is None or h is None or np.shape(k) != np.shape(h):
            return
        k, h = np.asarray(k).ravel(), np.asarray(h).ravel()
        ok = k.dtype.kind == "i" and h.dtype.kind == "f" and np.all(np.isfinite(h))
        if not (ok and np.all(h >= 0) and np.all(k >= 0) and np.unique(k).size == k.size):
            raise InputError("Hilbert map state: corrupt hit-support counts")
        self._empty(256)
        self._reserve(k.size)
        self._put(k.astype(np.int64), h.astype(np.float64))
