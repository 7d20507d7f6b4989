"""One frame into the Hilbert map (the pipeline's `hilbert_update` stage), with the free-only
rays of an FLS ping's beams that saw no return (issue 19; `[sonar] free_no_return`).

A point cloud (no weights, no free rays) is learned exactly as before: `update(origin, points)`.
A ping's arcs carry weights (each sample a share of one hit), and its free rays are cropped like
the hits: to `workspace.max_range` from the sensor (shortened, not dropped: the beam saw nothing
up to there), then to the segment inside the workspace bounds (a ray that misses the workspace
adds nothing to the mapped region and is left out). The map samples the whole of that segment
(HilbertMap's free-only rays: no margin, no window)."""

from __future__ import annotations

from typing import Any

import numpy as np

from hfrecon.types import Frame, FreeRays


def learn_frame(pipe: Any, frame: Frame, pts: np.ndarray, w: np.ndarray | None) -> int:
    """Update `pipe.hilbert` with one cropped frame (world points `pts`, weights `w`); 1 when the
    map learned something, else 0."""
    free = None
    if frame.free is not None:
        free = crop_free(frame, pipe.min_range, pipe.max_range, pipe.workspace.bounds)
    if not len(pts) and free is None:
        return 0
    origin = np.asarray(frame.origin_world, float)
    if w is None and free is None:
        pipe.hilbert.update(origin, pts)
    else:  # FLS arcs: each sample a share of one hit; free rays of beams without a return
        pipe.hilbert.update(origin, pts, weights=w, free=free)
    return 1


def crop_free(
    frame: Frame, min_range: float, max_range: float, bounds: tuple[np.ndarray, np.ndarray]
) -> FreeRays | None:
    """The frame's free rays in the world frame: each the segment inside the box `bounds`
    (lower, upper) of the ray shortened to `max_range` (its end where it leaves the box, its
    start where it enters); rays shorter than `min_range` or missing the box are left out. None
    when none is left."""
    assert frame.free is not None
    ends = np.asarray(frame.free.ends, np.float64)
    weights = np.asarray(frame.free.weights, np.float64)
    r = np.linalg.norm(ends, axis=1)
    ok = r >= max(min_range, 1e-9)
    ends, weights, r = ends[ok], weights[ok], r[ok]
    ends = ends * (np.minimum(max_range, r) / r)[:, None]
    R, o = frame.T_world_sensor[:3, :3], frame.T_world_sensor[:3, 3]
    d = ends @ R.T  # world-frame ray vectors, origin o, t in [0, 1]
    lo, hi = bounds
    with np.errstate(divide="ignore", invalid="ignore"):
        t0 = (lo - o) / d
        t1 = (hi - o) / d
    near = np.where(d == 0, np.where((o >= lo) & (o < hi), -np.inf, np.inf), np.minimum(t0, t1))
    far = np.where(d == 0, np.where((o >= lo) & (o < hi), np.inf, -np.inf), np.maximum(t0, t1))
    t_in = np.maximum(near.max(axis=1), 0.0)
    t_out = np.minimum(far.min(axis=1), 1.0)
    keep = t_out > t_in
    if not keep.any():
        return None
    out = o + d[keep] * t_out[keep, None]
    starts = t_in[keep] * np.linalg.norm(d[keep], axis=1)
    return FreeRays(out, weights[keep], starts)
