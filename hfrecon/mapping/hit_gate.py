"""Count-gated hit weights for the Hilbert map (issue 16, ninth pass; `hilbert.hit_gate`, 0 =
off): a hit's SGD step is scaled by min(1, n / K), n the hits its anchor cell has had so far
(this frame's included), K = `hit_gate`. The hit counts need about 3 hits in a cell before
they read it occupied (P_c = 1 - exp(-hits / 3) > 0.6); the map, whose kernel sums the hits of
27 cells and whose first step on a new anchor is its largest, reads a cell occupied where its
neighbourhood has had a few scattered hits: the fat shell of a noisy dive (c172-orbit-noisy:
11 % of the box's cells 0.3-0.5 m off the aircraft read occupied, 2.6 % by the counts). The
gate scales only the hits' own steps, not the free samples of their rays. It depends on the
order of the frames (as the map does), not on the order of the hits within one."""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["HitGate"]

BITS = 21
LIM = 2 ** (BITS - 1) - 1


class HitGate:
    """Per anchor-cell hit counts, and the hit weights they give."""

    def __init__(self, k: float, spacing: float):
        self.k, self.spacing = float(k), float(spacing)
        self._keys = np.zeros(0, np.int64)  # packed cells, sorted
        self._n = np.zeros(0, np.int64)

    @property
    def enabled(self) -> bool:
        return self.k > 0

    def scale(self, points: np.ndarray, sw: np.ndarray | None, n: int) -> np.ndarray | None:
        """The step weights (n,) with the first len(points) (the hits) scaled by the gate;
        `sw` itself when off (None: every weight 1)."""
        if not self.enabled or len(points) == 0:
            return sw
        ijk = np.clip(np.floor(points / self.spacing).astype(np.int64), -LIM, LIM) + LIM
        key = (ijk[:, 0] << (2 * BITS)) | (ijk[:, 1] << BITS) | ijk[:, 2]
        keys, inv, cnt = np.unique(key, return_inverse=True, return_counts=True)
        pos = np.searchsorted(self._keys, keys)
        found = pos < len(self._keys)
        found[found] = self._keys[pos[found]] == keys[found]
        total = cnt.copy()
        total[found] += self._n[pos[found]]
        self._n[pos[found]] += cnt[found]
        if not found.all():
            self._keys = np.insert(self._keys, pos[~found], keys[~found])
            self._n = np.insert(self._n, pos[~found], cnt[~found])
        out = np.ones(n) if sw is None else np.array(sw, np.float64)
        out[: len(points)] *= np.minimum(1.0, total[inv.ravel()] / self.k)
        return out

    def state(self) -> dict[str, Any]:
        """What `restore` reads back (a saved map's extra arrays); empty when off."""
        return (
            {"gate_keys": self._keys.copy(), "gate_counts": self._n.copy()} if self.enabled else {}
        )

    def restore(self, s: dict[str, Any]) -> None:
        keys, n = s.get("gate_keys"), s.get("gate_counts")
        if self.enabled and keys is not None and n is not None and np.shape(keys) == np.shape(n):
            self._keys, self._n = np.asarray(keys, np.int64), np.asarray(n, np.int64)
