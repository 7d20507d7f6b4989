"""The count expert's evidence (issue 16): hits per cell of the workspace lattice, counted frame
by frame as the pipeline crops them, each hit also counted at its mirror image across the
target's plane of symmetry (the mirror expert's reflection). `fusion.count_expert` turns the
counts into P_c; `fusion.counts_x_fused` fuses it."""

from __future__ import annotations

import numpy as np

from hfrecon.types import GridSpec


class HitCountGrid:
    """Hits (and mirrored hits) per cell of a fixed lattice: cell (i, j, k) spans
    `lower + (i, j, k) * resolution` .. `+ resolution`; points outside it are dropped.
    Memory: one int32 per cell; each `add` costs O(points), not O(cells)."""

    def __init__(
        self,
        *,
        lower: np.ndarray,
        resolution: float,
        shape: tuple[int, int, int],
        reflection: np.ndarray | None,
    ) -> None:
        self.lower = np.asarray(lower, np.float64).reshape(3)
        self.resolution = float(resolution)
        self.shape = tuple(int(n) for n in shape)
        self.reflection = None if reflection is None else np.asarray(reflection, np.float64)
        # float32: whole hits stay exact to 2**24 per cell, FLS arc samples add fractions
        self._hits = np.zeros(self.shape, np.float32)

    def _add_cells(self, points: np.ndarray, weights: np.ndarray | None) -> None:
        idx = np.floor((points - self.lower) / self.resolution).astype(np.int64)
        ok = np.all((idx >= 0) & (idx < np.asarray(self.shape)), axis=1)
        flat = np.ravel_multi_index(tuple(idx[ok].T), self.shape)
        np.add.at(self._hits.reshape(-1), flat, 1 if weights is None else weights[ok])

    def add(self, points_world: np.ndarray, weights: np.ndarray | None = None) -> None:
        """Count these (N, 3) world hits, and their mirror images when a reflection is set;
        `weights` (N,): each point's share of a hit (None: whole hits)."""
        pts = np.asarray(points_world, np.float64).reshape(-1, 3)
        if len(pts) == 0:
            return
        w = None if weights is None else np.asarray(weights, np.float32).reshape(-1)
        self._add_cells(pts, w)
        if self.reflection is not None:
            R = self.reflection
            self._add_cells(pts @ R[:3, :3].T + R[:3, 3], w)

    @property
    def total(self) -> int:
        """Counted hits (mirror images included) that fell inside the lattice."""
        return int(round(float(self._hits.sum(dtype=np.float64))))

    def counts(self, spec: GridSpec) -> np.ndarray:
        """(nx, ny, nz) float64 counts over `spec`, a grid on this lattice (cells outside it 0)."""
        start = np.rint((spec.lower - self.lower) / self.resolution).astype(np.int64)
        out = np.zeros(spec.shape, np.float64)
        lo = np.maximum(start, 0)
        hi = np.minimum(start + np.asarray(spec.shape), np.asarray(self.shape))
        if np.any(hi <= lo):
            return out
        src = tuple(slice(a, b) for a, b in zip(lo, hi, strict=True))
        dst = tuple(slice(a - s, b - s) for a, b, s in zip(lo, hi, start, strict=True))
        out[dst] = self._hits[src]
        return out
