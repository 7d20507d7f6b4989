"""A log's measured points in the world frame, accumulated over the whole log (thinned to one
point per small voxel so that a long log stays small), and the detection on them."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hfrecon.target_detect.fit import Detection

THIN_EVERY = 2_000_000  # points gathered before the next thinning


def _thin(points: np.ndarray, origins: np.ndarray, voxel: float):
    """The first point of every `voxel` cell (and its sensor origin), in input order."""
    keys = np.floor(points / voxel).astype(np.int64)
    _, first = np.unique(keys, axis=0, return_index=True)
    keep = np.sort(first)
    return points[keep], origins[keep]


def log_points(log: Path, cfg, *, voxel: float) -> tuple[np.ndarray, np.ndarray]:
    """World-frame hits of `log` read with the config's `input` section, between the workspace's
    min_range and max_range from the sensor, one per `voxel` cell, with the sensor origin each
    was measured from (the rays tell seen-empty space from unseen space)."""
    from hfrecon.io.mcap_source import FrameSource

    source = FrameSource.from_config(log, cfg.input)
    lo, hi = cfg.workspace.min_range, cfg.workspace.max_range
    chunks: list[np.ndarray] = []
    origins: list[np.ndarray] = []
    gathered = 0
    for frame in source:
        r = np.linalg.norm(frame.points, axis=1)
        keep = (r >= lo) & (r <= hi)
        if not keep.any():
            continue
        chunks.append(frame.points_world()[keep])
        origins.append(np.broadcast_to(frame.origin_world, (int(keep.sum()), 3)))
        gathered += int(keep.sum())
        if gathered > THIN_EVERY:
            pts, org = _thin(np.concatenate(chunks), np.concatenate(origins), voxel)
            chunks, origins, gathered = [pts], [org], len(pts)
    if not chunks:
        return np.zeros((0, 3)), np.zeros((0, 3))
    return _thin(np.concatenate(chunks), np.concatenate(origins), voxel)


def detect_in_log(log: Path, cfg, *, near=None, radius=None) -> Detection:
    """The target of `log` (world frame of its frame source), with `cfg.detect`'s settings."""
    from hfrecon.target_detect.detector import Detector

    points, origins = log_points(Path(log), cfg, voxel=cfg.detect.thin_voxel)
    return Detector.from_config(cfg.detect)(points, origins=origins, near=near, radius=radius)
