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
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["SeabedFree"]

BIN = 0.05  # m, histogram bin of hit heights
SMOOTH = 0.15  # m, half-width of the box smoothing the histogram before its mode
LIMIT = 1024.0  # m, heights beyond +-LIMIT are left out of the histogram
MIN_HITS = 500  # hits in the mode's layer before the first estimate


class SeabedFree:
    """Online seabed estimate from hit heights, and the free samples below it."""

    def __init__(self, per_hit: float, cut: float, depth: float, band: float, above: float = 0.0,
                 margin: tuple[float, float] = (1.0, 0.0)):  # fmt: skip
        self.per_hit, self.cut, self.depth, self.band = per_hit, cut, depth, band
        self.above, self.margin = above, margin
        self.hist = np.zeros(int(2 * LIMIT / BIN), dtype=np.int64)

    @classmethod
    def from_params(cls, p: Any) -> SeabedFree:
        """From the map's Params (`seabed_free_*`; the margin: `free_margin(_range)`)."""
        keys = ("per_hit", "cut", "depth", "band", "above")
        args = [getattr(p, "seabed_free_" + k) for k in keys]
        return cls(*args, margin=(p.free_margin, p.free_margin_range))

    @property
    def enabled(self) -> bool:
        return self.per_hit > 0

    def observe(self, points: np.ndarray) -> None:
        """Add hits (N, 3) world to the height histogram."""
        i = np.floor((points[:, 2] + LIMIT) / BIN).astype(np.int64)
        i = i[(i >= 0) & (i < self.hist.size)]
        self.hist += np.bincount(i, minlength=self.hist.size)

    def estimate(self) -> float | None:
        """World z of the seabed, or None before `MIN_HITS` hits lie in its layer."""
        if not self.hist.any():
            return None
        k = int(round(SMOOTH / BIN))
        smooth = np.convolve(self.hist, np.ones(2 * k + 1, dtype=np.int64), mode="same")
        mode = int(np.argmax(smooth))
        b = int(round(self.band / BIN))
        lo, hi = max(mode - b, 0), min(mode + b + 1, self.hist.size)
        layer = self.hist[lo:hi]
        total = int(layer.sum())
        if total < MIN_HITS:
            return None
        median = lo + int(np.searchsorted(np.cumsum(layer), 0.5 * total))
        return (median + 0.5) * BIN - LIMIT

    def samples(
        self, points: np.ndarray, rng, origin: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Free points (n, 3) below this frame's seabed hits, and the index of each one's hit.
        With `above` > 0 and the sensor `origin`, also `per_hit` points on each seabed hit's
        ray within the free margin short of the hit (where the map's own free samples stop) and more
        than `above` over the estimate: the ray passed there to reach the seabed."""
        z = self.estimate()
        if z is None or len(points) == 0:
            return np.zeros((0, 3)), np.zeros(0, dtype=np.int64)
        near = np.flatnonzero(np.abs(points[:, 2] - z) <= self.band)
        n = np.floor(self.per_hit + rng.random(len(near))).astype(np.int64)
        hit = np.repeat(near, n)
        out = points[hit].copy()
        out[:, 2] = z - self.cut - self.depth * rng.random(len(hit))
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
