"""Observed and occluded cells. The *observed* cells are those a logged sensor ray crossed on
its way to its hit, plus the cells within one cell of a hit (ray casting the run's own frames,
logged poses, same range limits); the *occluded region* is every other cell of the target box.
A false positive there is a cell above the level that is not in the true surface band. Without
the log, the observed cells fall back to "Hilbert map not 0.5"."""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any

import numpy as np

from hfrecon.evaluation.metrics import LEVEL, UNKNOWN_EPS
from hfrecon.types import Frame, GridSpec


def _trace_kernel():
    """The numba ray-marching kernel, compiled on first use (keeps import light)."""
    global _TRACE
    if _TRACE is None:
        import numba

        @numba.njit(cache=False)
        def trace(origin, hits, lower, res, shape, out):
            nx, ny, nz = shape[0], shape[1], shape[2]
            step = res / 3.0
            for r in range(hits.shape[0]):
                d = hits[r] - origin
                length = math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
                if length == 0.0:
                    continue
                # clip the segment to the grid box (slab method)
                t0, t1 = 0.0, 1.0
                for a in range(3):
                    hi = lower[a] + shape[a] * res
                    if abs(d[a]) < 1e-12:
                        if origin[a] < lower[a] or origin[a] > hi:
                            t1 = -1.0
                    else:
                        ta = (lower[a] - origin[a]) / d[a]
                        tb = (hi - origin[a]) / d[a]
                        t0 = max(t0, min(ta, tb))
                        t1 = min(t1, max(ta, tb))
                if t1 < t0:
                    continue
                n = int((t1 - t0) * length / step) + 1
                for s in range(n + 1):
                    t = min(t0 + s * step / length, t1)
                    i = int((origin[0] + t * d[0] - lower[0]) / res)
                    j = int((origin[1] + t * d[1] - lower[1]) / res)
                    k = int((origin[2] + t * d[2] - lower[2]) / res)
                    if 0 <= i < nx and 0 <= j < ny and 0 <= k < nz:
                        out[i, j, k] = True
            # the cells within one cell of each hit are observed (occupied) too
            for r in range(hits.shape[0]):
                i0 = int(math.floor((hits[r, 0] - lower[0]) / res))
                j0 = int(math.floor((hits[r, 1] - lower[1]) / res))
                k0 = int(math.floor((hits[r, 2] - lower[2]) / res))
                for i in range(i0 - 1, i0 + 2):
                    for j in range(j0 - 1, j0 + 2):
                        for k in range(k0 - 1, k0 + 2):
                            if 0 <= i < nx and 0 <= j < ny and 0 <= k < nz:
                                out[i, j, k] = True

        _TRACE = trace
    return _TRACE


_TRACE = None


def observed_mask(
    frames: Iterable[Frame],
    spec: GridSpec,
    *,
    min_range: float = 0.0,
    max_range: float = math.inf,
    max_frames: int | None = None,
) -> np.ndarray:
    """(nx, ny, nz) bool: cells some ray crossed up to its hit, or within one cell of a hit."""
    out = np.zeros(spec.shape, bool)
    trace = _trace_kernel()
    lower = np.asarray(spec.lower, np.float64)
    shape = np.asarray(spec.shape, np.int64)
    for n, frame in enumerate(frames):
        if max_frames is not None and n >= max_frames:
            break
        rng = np.linalg.norm(frame.points, axis=1)
        keep = (rng >= min_range) & (rng <= max_range)
        hits = np.ascontiguousarray(frame.points_world()[keep], np.float64)
        if len(hits):
            origin = np.ascontiguousarray(frame.origin_world, np.float64)
            trace(origin, hits, lower, float(spec.resolution), shape, out)
    return out


def occluded_false_positives(
    grid: np.ndarray, occluded: np.ndarray, occupied: np.ndarray, ignored: np.ndarray,
    resolution: float, level: float = LEVEL,
) -> dict[str, Any]:  # fmt: skip
    """False positives (> level, not in the true band) among the occluded cells."""
    negatives = occluded & ~occupied & ~ignored
    fp = negatives & (grid > level + UNKNOWN_EPS)
    n_neg = int(negatives.sum())
    return {
        "fp_cells": int(fp.sum()),
        "fp_rate": float(fp.sum() / n_neg) if n_neg else None,
        "fp_volume_m3": float(fp.sum() * resolution**3),
        "mean_p": float(grid[negatives].mean()) if n_neg else None,
        "occluded_free_cells": n_neg,
    }


def observed_from_hilbert(hilbert: np.ndarray) -> np.ndarray:
    """Fallback observed mask: cells where the Hilbert map is not exactly unknown (0.5)."""
    return np.abs(np.asarray(hilbert, np.float64) - 0.5) > UNKNOWN_EPS
