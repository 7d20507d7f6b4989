"""Seabed-aware free space for the Hilbert map (issue 16): solid ground below the seabed is not
the target, so the map learns it as free.

A noisy sonar scatters its seabed hits above and below the seabed (elevation noise of 2 deg is
0.35 m at 10 m range). No ray ever reaches the space below the seabed, so nothing contradicts
the kernel of the hits that fell below it, and the map's shell reads occupied well under the
seabed (on c172-orbit-noisy those cells read P 0.66 on average, the true surface 0.61).

The map estimates the seabed from its own hits, online: a histogram of every hit's height
(`BIN` m bins; the seabed fills most of a sonar image, so it is the histogram's densest layer),
smoothed over +-`SMOOTH` m; the estimate is the median height of the hits within `band` of that
mode. For each hit of a frame within `band` of the estimate, `per_hit` free samples are drawn
straight below it, uniformly in [z_s - cut - depth, z_s - cut]: the column under a seen patch
of seabed, never the space under the target (no seabed hit is there), so the hidden faces of a
buried target stay unknown unless the seabed next to them is seen. No estimate (and no samples)
until `MIN_HITS` hits lie in the mode's layer.

Only where there is a seabed (twelfth pass): a seabed hides what lies below it, so the hits
below its layer are noise, and noise scatters as many hits above it (a target on the seabed
adds more above). The densest layer is the seabed only when the hits below its band are at most
`BELOW_ABOVE` times those above it, or `BELOW_LAYER` times its own (a bare, noisy seabed's
share). Else (a floating target's middle, a box top over a seabed) the densest layer below it
that stands apart from it (its peak `SEPARATE` times the dip between them) is tried in turn;
none: no seabed, no samples. On the suite: the same samples on 19 of 20 dives; the test's
ratio at most 0.78 where it passes (1 rejects), a floating sphere's at least 1.45.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from hfrecon.mapping import _seabed_kernels as SK

__all__ = ["SeabedFree"]

BIN = 0.05  # m, histogram bin of hit heights
SMOOTH = 0.15  # m, half-width of the box smoothing the histogram before its mode
LIMIT = 1024.0  # m, heights beyond +-LIMIT are left out of the histogram
MIN_HITS = 500  # hits in the mode's layer before the first estimate
TILE_MIN = 20  # seabed hits in a tile before its own height replaces the estimate
BELOW_ABOVE = 1.0  # a seabed layer has at most this many hits below it per hit above it ...
BELOW_LAYER = 0.15  # ... or this many per hit in it (the noise's share on a bare seabed)
SEPARATE = 2.0  # a lower layer's peak is this many times the dip between it and the one above
_ALL = np.zeros(0, dtype=np.bool_)  # `_seabed_kernels.below`'s "keep every hit"


class _TileIndex:
    """Tile keys -> rows of `SeabedFree._sums` (rows in the order the keys were first seen),
    looked up in bulk by a sorted copy (`searchsorted`) instead of one dict access a key."""

    def __init__(self, keys: np.ndarray | None = None):
        self.keys = np.zeros(0, np.int64) if keys is None else keys.copy()  # row i's key
        self.order = np.argsort(self.keys, kind="stable")
        self.sorted_keys = self.keys[self.order]

    def __len__(self) -> int:
        return len(self.keys)

    def find(self, keys: np.ndarray) -> np.ndarray:
        """The row of each key (int64), -1 where a key has none."""
        if not len(self.keys):
            return np.full(len(keys), -1, np.int64)
        pos = np.minimum(np.searchsorted(self.sorted_keys, keys), len(self.keys) - 1)
        return np.where(self.sorted_keys[pos] == keys, self.order[pos], -1)

    def add(self, keys: np.ndarray) -> np.ndarray:
        """The rows of sorted unique `keys`, new keys appended in their (sorted) order."""
        rows = self.find(keys)
        new = rows < 0
        if new.any():
            rows[new] = len(self.keys) + np.arange(int(new.sum()))
            self.keys = np.concatenate([self.keys, keys[new]])
            self.order = np.argsort(self.keys, kind="stable")
            self.sorted_keys = self.keys[self.order]
        return rows


class SeabedFree:
    """Online seabed estimate from hit heights, and the free samples below it."""

    def __init__(self, per_hit: float, cut: float, depth: float, band: float, above: float = 0.0,
                 tile: float = 0.0, clear: float = 0.0,
                 margin: tuple[float, float] = (1.0, 0.0)):  # fmt: skip
        self.per_hit, self.cut, self.depth, self.band = per_hit, cut, depth, band
        self.above, self.tile, self.clear, self.margin = above, tile, clear, margin
        self.lowest = True  # the estimate's layer must be the lowest (`_estimate`); False: the
        # densest layer whatever lies below it (the eleventh session's rule, for comparisons)
        self.hist = np.zeros(int(2 * LIMIT / BIN), dtype=np.int64)
        self._span = (0, 0)  # the bins [a, b) outside which `hist` is 0 (a = b: empty)
        self._tiles = _TileIndex()  # tile key (`_keys`) -> row of _sums
        self._z: float | None = None  # the estimate after the last `observe`
        self._sums = np.zeros((0, 3))  # per tile: sum of seabed-hit heights, their count, and
        # the count of the hits above the seabed band (a target or anything standing there)

    @classmethod
    def from_params(cls, p: Any) -> SeabedFree:
        """From the map's Params (`seabed_free_*`; the margin: `free_margin(_range)`)."""
        keys = ("per_hit", "cut", "depth", "band", "above", "tile", "clear")
        args = [getattr(p, "seabed_free_" + k) for k in keys]
        return cls(*args, margin=(p.free_margin, p.free_margin_range))

    def state(self) -> dict[str, Any]:
        """What `restore` reads back (a saved map's extra arrays); empty when off."""
        if not self.enabled:
            return {}
        keys = self._tiles.keys.copy()
        return {"seabed_hist": self.hist.copy(), "seabed_tiles": keys, "seabed_sums": self._sums}

    def restore(self, s: dict[str, np.ndarray]) -> None:
        """Read back `state` (ignored when off or absent or of another shape)."""
        if not self.enabled or s.get("seabed_hist", self.hist[:0]).shape != self.hist.shape:
            return
        self.hist[:] = s["seabed_hist"]
        nz = np.flatnonzero(self.hist)
        self._span = (int(nz[0]), int(nz[-1]) + 1) if len(nz) else (0, 0)
        self._z = self._estimate()
        keys, sums = s.get("seabed_tiles"), s.get("seabed_sums")
        if keys is not None and sums is not None and len(keys) == len(sums):
            self._tiles = _TileIndex(np.asarray(keys, np.int64).ravel())
            self._sums = np.asarray(sums, np.float64).reshape(-1, 3).copy()

    def _keys(self, points: np.ndarray) -> np.ndarray:
        """One int64 per point: its tile (ix, iy) packed as ix * 2^32 + iy."""
        ij = np.clip(np.floor(points[:, :2] / self.tile), -(2**30), 2**30).astype(np.int64)
        return (ij[:, 0] << 32) + ij[:, 1]

    def _observe_tiles(self, points: np.ndarray) -> None:
        z = self.estimate()
        if z is None or self.tile <= 0:
            return
        pts = np.ascontiguousarray(points, np.float64)
        keys, add = SK.frame_tiles(pts, float(z), float(self.band), float(self.tile))
        rows = self._tiles.add(keys)
        if len(self._tiles) > len(self._sums):
            grow = np.zeros((len(self._tiles) - len(self._sums), 3))
            self._sums = np.concatenate([self._sums, grow])
        self._sums[rows] += add

    def cleared(self, points: np.ndarray) -> np.ndarray:
        """(n,) bool: no tile in the 3 x 3 around the point's has `clear` of its hits (or more)
        above the seabed band, i.e. no target stands near it (all True when `clear` is 0)."""
        ok = np.ones(len(points), dtype=bool)
        if self.clear <= 0 or self.tile <= 0 or not self._tiles or len(points) == 0:
            return ok
        keys, inv = np.unique(self._keys(points), return_inverse=True)
        s = self._sums
        up = np.zeros(len(keys), dtype=bool)
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                rows = self._tiles.find(keys + (dx << 32) + dy)
                has = rows >= 0
                r = s[rows[has]]
                up[has] |= r[:, 2] >= self.clear * np.maximum(r[:, 1] + r[:, 2], 1.0)
        return ~up[inv]

    def local(self, points: np.ndarray, z: float) -> np.ndarray:
        """The seabed height under each point (n,): its tile's mean seabed-hit height where
        the tile has `TILE_MIN` of them, else the estimate `z`."""
        out = np.full(len(points), z)
        if self.tile <= 0 or not self._tiles or len(points) == 0:
            return out
        keys, inv = np.unique(self._keys(points), return_inverse=True)
        rows = self._tiles.find(keys)[inv]
        ok = rows >= 0
        sums = self._sums[rows[ok]]
        good = sums[:, 1] >= TILE_MIN
        idx = np.flatnonzero(ok)[good]
        out[idx] = sums[good, 0] / sums[good, 1]
        return out

    @property
    def enabled(self) -> bool:
        return self.per_hit > 0

    def observe(self, points: np.ndarray) -> None:
        """Add hits (N, 3) world to the height histogram."""
        pts = np.ascontiguousarray(points, np.float64)
        lo, hi = SK.add_heights(pts, self.hist, LIMIT, BIN)  # integers: the same counts
        if hi > lo:
            a, b = self._span
            self._span = (lo, hi) if a == b else (min(a, lo), max(b, hi))
        self._z = self._estimate()
        self._observe_tiles(pts)

    def estimate(self) -> float | None:
        """World z of the seabed, or None before `MIN_HITS` hits lie in its layer."""
        return self._z

    def _estimate(self) -> float | None:
        a, b = self._span
        if a == b:
            return None
        # the smoothing on the occupied bins and k either side only: 0 elsewhere (integers, so
        # the same sums; the first maximum and the peak below see the same values): a numba
        # kernel, the same bins as its numpy reference (tests/test_seabed_free.py)
        k, w = int(round(SMOOTH / BIN)), int(round(self.band / BIN))
        rule = (self.lowest, MIN_HITS, BELOW_ABOVE, BELOW_LAYER, SEPARATE)
        median = SK.estimate(self.hist, a, b, k, w, *rule)
        return None if median < 0 else (median + 0.5) * BIN - LIMIT

    def samples(
        self, points: np.ndarray, rng, origin: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Free points (n, 3) below this frame's seabed hits, and the index of each one's hit.
        With `above` > 0 and the sensor `origin`, also `per_hit` points on each seabed hit's
        ray within the free margin short of the hit (where the map's own free samples
        stop) and more than `above` over the estimate: the ray passed there to reach the seabed."""
        z = self.estimate()
        if z is None or len(points) == 0:
            return np.zeros((0, 3)), np.zeros(0, dtype=np.int64)
        pts = np.ascontiguousarray(points, np.float64)
        near = SK.near_bed(pts, float(z), float(self.band))
        draws = rng.random(len(near))
        keep = self.cleared(pts[near]) if self.clear > 0 else _ALL
        ti = self._tiles
        n, hit, out, floor = SK.below(pts, near, draws, float(self.per_hit), keep, float(z),
                                      float(self.tile), ti.sorted_keys, ti.order, self._sums,
                                      TILE_MIN)  # fmt: skip
        out[:, 2] = floor - self.cut - self.depth * rng.random(len(hit))
        if self.above <= 0 or origin is None:
            return out, hit
        origin = np.asarray(origin, np.float64).reshape(3)
        d = points[near] - origin
        r = np.linalg.norm(d, axis=1)
        margin = self.margin[0] + self.margin[1] * r
        down = d[:, 2] < -1e-9  # the ray descends to the seabed: z(t) = o_z + d_z t / r
        t_up = np.where(down, r * (z + self.above - origin[2]) / np.where(down, d[:, 2], -1), 0)
        t0, t1 = np.maximum(r - margin, 0.0), np.minimum(r, t_up)
        ok = down & (t1 > t0)
        m = np.where(ok, n, 0)
        ray = np.repeat(np.arange(len(near)), m)
        t = t0[ray] + rng.random(len(ray)) * (t1 - t0)[ray]
        up = origin + d[ray] * (t / r[ray])[:, None]
        return np.concatenate([out, up]), np.concatenate([hit, near[ray]])
