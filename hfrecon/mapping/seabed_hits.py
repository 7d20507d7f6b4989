"""The seabed height around the target box from the measured hits themselves (issue 16, ninth
pass): what the mirror expert's seabed clearance reads with `mirror.seabed_source = "hits"`.

The mirror's first estimate (`hfrecon.mirror.seabed_height`) is the height of the Hilbert map's
most occupied cell per column. That follows the map's shell: a fat shell reads it 0.15-0.22 m
below the seabed, and anything that thins the shell near the seabed (`hilbert.seabed_free_*`)
moves it up by 0.1-0.3 m, a different amount on each dive. Hits do not move with the map.

Every hit the map learns is counted in a sparse (tile x, tile y, height bin) histogram:
`TILE` m tiles, `BIN` m bins, counts only, so the result does not depend on the order of the
frames. The estimate: the tiles on a ring `INNER`-`OUTER` m outside the box (in the box's own
x, y; the columns are vertical in the world), their pooled histogram's densest layer (smoothed
over +-`SMOOTH` m), then per tile with `TILE_MIN` hits within `BAND` of it the `quantile` of
those hits' heights; the median over those tiles. None with fewer than `MIN_TILES` such tiles.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["SeabedHits"]

TILE = 0.5  # m, side of a histogram tile
BIN = 0.05  # m, height bin
SMOOTH = 0.15  # m, half-width of the box smoothing the pooled histogram before its mode
BAND = 0.5  # m, hits this close to the mode are seabed hits
INNER, OUTER = 0.25, 1.75  # m, the ring of tile centres outside the box (the map's: 0.5-1.5)
TILE_MIN = 5  # seabed hits in a ring tile before it counts
MIN_TILES = 8  # ring tiles that must see the seabed (as the map's SEABED_MIN_COLUMNS)
BITS = 21  # bits per packed index (+-2^20 tiles or bins: +-524 km, +-52 km)
LIM = 2 ** (BITS - 1) - 1
MERGE = 64  # frames between merges of the per-frame counts


class SeabedHits:
    """Sparse counts of every hit per (tile, height bin), and the seabed height from them."""

    def __init__(self) -> None:
        self._keys = np.zeros(0, np.int64)  # packed (tile x, tile y, bin), sorted
        self._n = np.zeros(0, np.int64)  # hits per key
        self._pending: list[tuple[np.ndarray, np.ndarray]] = []  # frames not merged yet

    def observe(self, points: np.ndarray) -> None:
        """Count hits (N, 3) world (merged every `MERGE` frames and before a read)."""
        if len(points) == 0:
            return
        ijk = np.floor(points / np.array([TILE, TILE, BIN])).astype(np.int64)
        ijk = ijk[(np.abs(ijk) <= LIM).all(axis=1)] + LIM
        key = (ijk[:, 0] << (2 * BITS)) | (ijk[:, 1] << BITS) | ijk[:, 2]
        self._pending.append(np.unique(key, return_counts=True))
        if len(self._pending) >= MERGE:
            self._merge()

    def _merge(self) -> None:
        if not self._pending:
            return
        keys = np.concatenate([self._keys] + [k for k, _ in self._pending])
        n = np.concatenate([self._n] + [c for _, c in self._pending])
        self._keys, inv = np.unique(keys, return_inverse=True)
        self._n = np.bincount(inv.ravel(), n, len(self._keys)).astype(np.int64)
        self._pending = []

    @property
    def hits(self) -> int:
        self._merge()
        return int(self._n.sum())

    def _ijk(self) -> np.ndarray:
        m = (1 << BITS) - 1
        k = self._keys
        return np.column_stack([k >> (2 * BITS), (k >> BITS) & m, k & m]) - LIM

    def state(self) -> dict[str, Any]:
        """What `restore` reads back (a saved map's extra arrays)."""
        self._merge()
        return {"seabed_hit_keys": self._keys.copy(), "seabed_hit_counts": self._n.copy()}

    @classmethod
    def restored(cls, s: dict[str, Any]) -> SeabedHits | None:
        """A saved map's histogram (`state`), or None when the map kept none."""
        if "seabed_hit_keys" not in s:
            return None
        out = cls()
        out.restore(s)
        return out

    def restore(self, s: dict[str, Any]) -> None:
        """Read back `state` (nothing when absent or inconsistent: the mirror reads the map)."""
        keys, n = s.get("seabed_hit_keys"), s.get("seabed_hit_counts")
        if keys is None or n is None:
            return
        keys, n = np.asarray(keys), np.asarray(n)
        ok = keys.ndim == n.ndim == 1 and len(keys) == len(n) and keys.dtype.kind == "i"
        if ok and n.dtype.kind == "i" and np.all(np.diff(keys) > 0) and np.all(n >= 0):
            self._keys, self._n = keys.astype(np.int64), n.astype(np.int64)
            self._pending = []

    def height(self, target: Any, quantile: float = 0.5) -> float | None:
        """World z of the seabed around `target` (a TargetFrame), or None (too few tiles)."""
        self._merge()
        if len(self._n) == 0:
            return None
        T = np.asarray(target.T_world_target, np.float64)
        A = T[:2, :2]  # world xy of the box's (x, y, 0): A @ (x, y) + t
        if abs(np.linalg.det(A)) < 1e-6:
            return None
        ijk = self._ijk()
        xy = (ijk[:, :2] + 0.5) * TILE - T[:2, 3]
        local = np.linalg.solve(A, xy.T).T
        half = 0.5 * np.asarray(target.size, np.float64)[:2]
        d = (np.abs(local) - half).max(axis=1)
        ring = np.flatnonzero((d >= INNER) & (d <= OUTER))
        if len(ring) == 0:
            return None
        z, n = ijk[ring, 2], self._n[ring]
        z0 = int(z.min())
        hist = np.bincount(z - z0, n)
        k = int(round(SMOOTH / BIN))
        mode = z0 + int(np.argmax(np.convolve(hist, np.ones(2 * k + 1), mode="same")))
        band = int(round(BAND / BIN))
        sel = np.abs(z - mode) <= band
        ring, z, n = ring[sel], z[sel], n[sel]
        tile = ijk[ring, :2]
        order = np.lexsort((z, tile[:, 1], tile[:, 0]))
        tile, z, n = tile[order], z[order], n[order]
        cut = np.flatnonzero(np.any(np.diff(tile, axis=0) != 0, axis=1)) + 1
        heights = []
        for zs, ns in zip(np.split(z, cut), np.split(n, cut), strict=True):
            c = np.cumsum(ns)
            if c[-1] < TILE_MIN:
                continue
            i = int(np.searchsorted(c, quantile * c[-1]))
            heights.append((zs[min(i, len(zs) - 1)] + 0.5) * BIN)
        if len(heights) < MIN_TILES:
            return None
        return float(np.median(heights))
