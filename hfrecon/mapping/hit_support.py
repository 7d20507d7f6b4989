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
from numba import njit

from hfrecon.mapping._cellhash import _EMPTY, _LIM, _MASK, _add_hits, _insert, _slot

# numba caches a kernel on its own file's stamp only: these inline _cellhash's look-ups
INLINED_SOURCES = {"_cellhash.py": "75899a7da5ad983b"}

__all__ = ["HitSupport"]


@njit(cache=True, nogil=True)
def _peak(qkeys, keys, hits, reach, own, peak):
    """Per key, its own cell's hits and the most hits of a cell within `reach` cells."""
    for q in range(qkeys.size):
        key = qkeys[q]
        i, j, k = (key >> 42) & _MASK, (key >> 21) & _MASK, key & _MASK
        s = _slot(keys, key)
        own[q] = hits[s] if keys[s] != -1 else 0.0
        top = own[q]
        for a in range(-reach, reach + 1):
            for b in range(-reach, reach + 1):
                for c in range(-reach, reach + 1):
                    nk = ((i + a) << 42) | ((j + b) << 21) | (k + c)
                    s = _slot(keys, nk)
                    if keys[s] != -1 and hits[s] > top:
                        top = hits[s]
        peak[q] = top


@njit(cache=True, nogil=True)
def _support(qkeys, keys, hits, out):
    """Per key, the hits of the 27 cells around it (its own included)."""
    for q in range(qkeys.size):
        key = qkeys[q]
        i, j, k = (key >> 42) & _MASK, (key >> 21) & _MASK, key & _MASK
        total = 0.0
        for a in range(-1, 2):
            for b in range(-1, 2):
                for c in range(-1, 2):
                    nk = ((i + a) << 42) | ((j + b) << 21) | (k + c)
                    s = _slot(keys, nk)
                    if keys[s] != -1:
                        total += hits[s]
        out[q] = total


class HitSupport:
    """Per-cell hit counts (a hash table) and the support gates they give."""

    def __init__(self, support: float, floor: float, cell: float, peak: int = 0):
        self.support, self.floor, self.cell = float(support), float(floor), float(cell)
        self.peak = int(peak)  # > 0: the "peak" form, this many cells around
        self._keys = np.full(1024, _EMPTY, np.int64)
        self._h = np.zeros(1024)
        self.size = 0

    @classmethod
    def from_params(cls, p: Any) -> HitSupport:
        cell = p.hit_support_cell if p.hit_support_cell > 0 else p.anchor_spacing
        return cls(p.hit_support, p.hit_support_floor, cell, p.hit_support_peak)

    @property
    def enabled(self) -> bool:
        return self.support > 0

    def _reserve(self, extra: int) -> None:
        if 2 * (self.size + extra) <= self._keys.size:
            return
        cap = self._keys.size
        while 2 * (self.size + extra) > cap:
            cap *= 2
        keys, h = self._keys, self._h
        keep = keys != _EMPTY
        self._keys, self._h = np.full(cap, _EMPTY, np.int64), np.zeros(cap)
        self._put(keys[keep], h[keep])

    def _put(self, keys: np.ndarray, h: np.ndarray) -> None:
        """Insert cells with their counts (the keys distinct and not in the table)."""
        keys = np.ascontiguousarray(keys, np.int64)
        _insert(keys, np.asarray(h, np.float64), np.zeros(len(keys)), self._keys, self._h,
                np.zeros(self._keys.size))  # fmt: skip
        self.size = int(np.count_nonzero(self._keys != _EMPTY))

    def scale(self, points: np.ndarray, sw: np.ndarray | None, n: int) -> np.ndarray | None:
        """The step weights (n,) with the first len(points) (the hits) scaled by their
        support; `sw` itself when off (None: every weight 1)."""
        if not self.enabled or len(points) == 0:
            return sw
        P = np.ascontiguousarray(points, np.float64)
        self._reserve(len(P))
        hk = np.empty(len(P), np.int64)
        self.size = _add_hits(P, self.cell, self._keys, self._h, _LIM, hk, self.size)
        s = np.empty(len(P))
        out = np.ones(n) if sw is None else np.array(sw, np.float64)
        if self.peak > 0:  # the cell's hits against the densest cell near it
            top = np.empty(len(P))
            _peak(hk, self._keys, self._h, self.peak, s, top)
            out[: len(P)] *= np.clip(s / (self.support * top), self.floor, 1.0)
            return out
        _support(hk, self._keys, self._h, s)
        out[: len(P)] *= np.clip((s - 1.0) / self.support, self.floor, 1.0)
        return out

    def state(self) -> dict[str, Any]:
        """What `restore` reads back (a saved map's extra arrays); empty when off."""
        if not self.enabled:
            return {}
        keep = self._keys != _EMPTY
        order = np.argsort(self._keys[keep], kind="stable")
        return {"support_keys": self._keys[keep][order], "support_hits": self._h[keep][order]}

    def restore(self, s: dict[str, Any]) -> None:
        k, h = s.get("support_keys"), s.get("support_hits")
        if not self.enabled or k is None or h is None or np.shape(k) != np.shape(h):
            return
        self._keys, self._h, self.size = np.full(1024, _EMPTY, np.int64), np.zeros(1024), 0
        self._reserve(len(k))
        self._put(np.asarray(k, np.int64), np.asarray(h, np.float64))
