"""A log's measured points in the world frame, accumulated over the whole log (thinned to one
point per small voxel so that a long log stays small), and the detection on them."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hfrecon.target_detect.fit import Detection, detect_target

THIN_EVERY = 2_000_000  # points gathered before the next thinning


def _thin(points: np.ndarray, voxel: float) -> np.ndarray:
    """The first point of every `voxel` cell, in input order (deterministic)."""
    keys = np.floor(points / voxel).astype(np.int64)
    _, first = np.unique(keys, axis=0, return_index=True)
    return points[np.sort(first)]


def log_points(log: Path, cfg, *, voxel: float = 0.05) -> np.ndarray:
    """World-frame hits of `log` read with the config's `input` section, between the workspace's
    min_range and max_range from the sensor, one per `voxel` cell."""
    from hfrecon.io.mcap_source import FrameSource

    source = FrameSource.from_config(log, cfg.input)
    lo, hi = cfg.workspace.min_range, cfg.workspace.max_range
    chunks: list[np.ndarray] = []
    gathered = 0
    for frame in source:
        r = np.linalg.norm(frame.points, axis=1)
        keep = (r >= lo) & (r <= hi)
        if not keep.any():
            continue
        R, t = frame.T_world_sensor[:3, :3], frame.T_world_sensor[:3, 3]
        chunks.append(frame.points[keep] @ R.T + t)
        gathered += int(keep.sum())
        if gathered > THIN_EVERY:
            chunks = [_thin(np.concatenate(chunks), voxel)]
            gathered = len(chunks[0])
    if not chunks:
        return np.zeros((0, 3))
    return _thin(np.concatenate(chunks), voxel)


def detect_in_log(log: Path, cfg, *, near=None, radius=None) -> Detection:
    """The target of `log` (world frame of its frame source)."""
    return detect_target(log_points(Path(log), cfg), near=near, radius=radius)
