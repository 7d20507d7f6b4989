"""Hit-ratio gated hits for the Hilbert map (issue 16, eleventh pass; `hilbert.hit_ratio`, 0 =
off). The map keeps, per anchor-lattice cell, the hits that fell in it and the rays that
crossed it without a return there (OctoMap's misses): each ray is traced over its last
`hit_ratio_window` metres, up to `hit_ratio_stop` short of its hit (the range noise), a cell
counted once a ray. A hit's SGD step is scaled by

    g = clip(max((r / hit_ratio) ** hit_ratio_power, h / hit_ratio_count), hit_ratio_floor, 1)

with r = h / (h + p), h and p the cell's hits and passes so far (this frame's included;
`hit_ratio_count` 0: no count term), so a cell that rays cross often and hit rarely (a noisy
dive's shell: c172-orbit-noisy) stops reading occupied, while a cell seen once and never
crossed (a sparse side pass) keeps its full step. OctoMap's default log-odds (+0.85 a hit,
-0.4 a miss) call a cell occupied at r > 0.32.

`hit_ratio_free`: also a free sample (label 0) at each traced pass through a cell that has had
a hit and reads r < hit_ratio: the map's own free samples stop `free_margin` short of the hit,
so without these nothing undoes the steps a noise hit took before the rays that cross its cell
came. Deterministic: the frame's passes, then its hits, are tallied before any gate is read
(sums of whole numbers), so the order of the hits within a frame does not matter."""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit

from hfrecon.mapping._cellhash import _EMPTY, _LIM, _MASK, _add_hits, _insert, _key, _slot

# numba caches a kernel on its own file's stamp only: these inline _cellhash's look-ups
INLINED_SOURCES = {"_cellhash.py": "75899a7da5ad983b"}

__all__ = ["HitRatio"]


@njit(cache=True, nogil=True)
def _trace(o, P, s, stop, window, keys, passes, lim, out_keys, out_pts, out_ray, size):
    """Add each ray's passes (the cells sampled every s / 3 on [r - window, r - stop], once a
    ray); record each pass's cell, first sample point and ray in out_*; returns (passes, size)."""
    step = s / 3.0
    q = 0
    for r in range(P.shape[0]):
        d0, d1, d2 = P[r, 0] - o[0], P[r, 1] - o[1], P[r, 2] - o[2]
        length = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        t1 = length - stop
        t0 = max(length - window, 0.0)
        if t1 <= t0:
            continue
        u0, u1, u2 = d0 / length, d1 / length, d2 / length
        last = np.int64(-2)
        for m in range(int(np.ceil(t0 / step)), int(np.floor(t1 / step)) + 1):
            t = m * step
            x, y, z = o[0] + t * u0, o[1] + t * u1, o[2] + t * u2
            key = _key(x, y, z, s, lim)
            if key == last:
                continue
            last = key
            i = _slot(keys, key)
            if keys[i] == -1:
                keys[i] = key
                size += 1
            passes[i] += 1.0
            out_keys[q] = key
            out_pts[q, 0], out_pts[q, 1], out_pts[q, 2] = x, y, z
            out_ray[q] = r
            q += 1
    return q, size


@njit(cache=True, nogil=True)
def _ratios(qkeys, keys, hits, passes, out_h, out_r, out_p):
    for q in range(qkeys.size):
        i = _slot(keys, qkeys[q])
        h, p = hits[i], passes[i]
        out_h[q], out_p[q] = h, p
        out_r[q] = h / (h + p) if h + p > 0 else 1.0


class HitRatio:
    """Per-cell hits and passes (a hash table on the anchor lattice), and the gates they give."""

    def __init__(self, ratio: float, floor: float, stop: float, window: float, free: str,
                 spacing: float, count: float = 0.0, power: float = 1.0,
                 seen: float = 0.0):  # fmt: skip
        self.ratio, self.floor, self.free = float(ratio), float(floor), str(free)
        self.count, self.power, self.seen = float(count), float(power), float(seen)
        self.stop, self.window, self.spacing = float(stop), float(window), float(spacing)
        self._keys = np.full(1024, _EMPTY, np.int64)
        self._h = np.zeros(1024)
        self._p = np.zeros(1024)
        self.size = 0
        self.frozen = False

    @classmethod
    def from_params(cls, p: Any) -> HitRatio:
        return cls(p.hit_ratio, p.hit_ratio_floor, p.hit_ratio_stop, p.hit_ratio_window,
                   p.hit_ratio_free, p.anchor_spacing, p.hit_ratio_count,
                   p.hit_ratio_power, p.hit_ratio_seen)  # fmt: skip

    @property
    def enabled(self) -> bool:
        return self.ratio > 0 or self.count > 0

    def _reserve(self, extra: int) -> None:
        if 2 * (self.size + extra) <= self._keys.size:
            return
        cap = self._keys.size
        while 2 * (self.size + extra) > cap:
            cap *= 2
        keys, h, p = self._keys, self._h, self._p
        keep = keys != _EMPTY
        self._keys, self._h, self._p = np.full(cap, _EMPTY, np.int64), np.zeros(cap), np.zeros(cap)
        self.size = 0
        self._put(keys[keep], h[keep], p[keep])

    def _put(self, keys: np.ndarray, h: np.ndarray, p: np.ndarray) -> None:
        """Insert cells with their tallies (the keys distinct and not in the table)."""
        _insert(np.ascontiguousarray(keys, np.int64), h, p, self._keys, self._h, self._p)
        self.size += len(keys)

    def apply(self, o: np.ndarray, P: np.ndarray, X: np.ndarray, y: np.ndarray,
              sw: np.ndarray | None, w: np.ndarray | None):  # fmt: skip
        """The frame's dataset (X, y, sw; the first len(P) rows its hits P seen from o) with
        the hits' steps gated and, with `free`, the free samples at low-ratio passes appended.
        `w`: the hits' own weights (None: 1), which the appended samples take."""
        if not self.enabled or len(P) == 0:
            return X, y, sw
        span = max(self.window - self.stop, 0.0)
        per_ray = int(np.ceil(span / (self.spacing / 3.0))) + 2
        self._reserve(len(P) * (per_ray + 1))
        pk = np.empty(len(P) * per_ray, np.int64)
        pts, ray = np.empty((len(pk), 3)), np.empty(len(pk), np.int64)
        kept = self._keys, self._h, self._p, self.size
        if self.frozen:  # a study's oracle (scripts/hilbert_study): the tallies read, not kept
            self._keys, self._h, self._p = self._keys.copy(), self._h.copy(), self._p.copy()
        n, self.size = _trace(o, P, self.spacing, self.stop, self.window, self._keys, self._p,
                              _LIM, pk, pts, ray, self.size)  # fmt: skip
        hk = np.empty(len(P), np.int64)
        self.size = _add_hits(P, self.spacing, self._keys, self._h, _LIM, hk, self.size)
        h, r, p = np.empty(len(P)), np.empty(len(P)), np.empty(len(P))
        _ratios(hk, self._keys, self._h, self._p, h, r, p)
        if self.frozen:
            self._keys, self._h, self._p, self.size = kept
        out = np.ones(len(y)) if sw is None else np.array(sw, np.float64)
        g = np.zeros(len(P)) if self.ratio <= 0 else (r / self.ratio) ** self.power
        if self.count > 0:  # hit_gate's h / K, K growing from 1 with the rays that saw the cell
            seen = 1.0 if self.seen <= 0 else np.minimum(1.0, (h + p) / self.seen)
            g = np.maximum(g, h / (1.0 + (self.count - 1.0) * seen))
        out[: len(P)] *= np.clip(g, self.floor, 1.0)
        if self.free == "off" or n == 0:
            return X, y, out
        ph, pr, pp = np.empty(n), np.empty(n), np.empty(n)
        _ratios(pk[:n], self._keys, self._h, self._p, ph, pr, pp)
        pick = (ph > 0) & (pr < self.ratio) & ((ph < self.count) | (self.count <= 0))
        if self.free == "cell":  # one a cell a frame, at its centre (whatever the rays' order)
            cells = np.unique(pk[:n][pick])
            m = _MASK
            ijk = np.stack([(cells >> 42) & m, (cells >> 21) & m, cells & m], axis=1) - _LIM
            extra, fw = (ijk + 0.5) * self.spacing, np.ones(len(cells))
        else:
            extra = pts[:n][pick]
            fw = np.ones(len(extra)) if w is None else w[ray[:n][pick]]
        X = np.concatenate([X, extra])
        return X, np.concatenate([y, np.zeros(len(extra))]), np.concatenate([out, fw])

    def state(self) -> dict[str, Any]:
        """What `restore` reads back (a saved map's extra arrays); empty when off."""
        if not self.enabled:
            return {}
        keep = self._keys != _EMPTY
        order = np.argsort(self._keys[keep], kind="stable")
        k, h, p = self._keys[keep][order], self._h[keep][order], self._p[keep][order]
        return {"ratio_keys": k, "ratio_hits": h, "ratio_passes": p}

    def restore(self, s: dict[str, Any]) -> None:
        k, h, p = s.get("ratio_keys"), s.get("ratio_hits"), s.get("ratio_passes")
        if not self.enabled or k is None or h is None or p is None:
            return
        if not np.shape(k) == np.shape(h) == np.shape(p):
            return
        self._keys, self._h, self._p = (
            np.full(1024, _EMPTY, np.int64),
            np.zeros(1024),
            np.zeros(1024),
        )
        self.size = 0
        self._reserve(len(k))
        self._put(np.asarray(k, np.int64), np.asarray(h, np.float64), np.asarray(p, np.float64))
