"""Point-cloud files of `hfrecon prior complete`: (N, 3) clouds as .npy or .ply (a `simulate`
truth file is read by hfrecon.truth). Writes go through hfrecon.atomic."""

from __future__ import annotations

from pathlib import Path
from typing import cast

import numpy as np

from hfrecon.atomic import atomic_open
from hfrecon.errors import InputError, OutputError

CLOUD_SUFFIXES = (".npy", ".ply")


def read_cloud(path: Path) -> np.ndarray:
    """(N, 3) float64 finite points of a .npy or .ply file (InputError otherwise)."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such point-cloud file")
    suffix = path.suffix.lower()
    try:
        if suffix == ".npy":
            pts = np.load(path, allow_pickle=False)
        elif suffix == ".ply":
            import open3d as o3d

            pts = np.asarray(o3d.io.read_point_cloud(path).points)
        else:
            raise InputError(f"{path}: point clouds are read from .npy or .ply files")
    except (OSError, ValueError, EOFError) as e:
        raise InputError(f"{path}: not a readable point cloud ({e})") from None
    pts = np.asarray(pts, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) == 0:
        raise InputError(f"{path}: expected an (N, 3) array of points, got shape {pts.shape}")
    pts = pts[np.isfinite(pts).all(1)]
    if len(pts) == 0:
        raise InputError(f"{path}: no finite points")
    return pts


def write_cloud(path: Path, pts: np.ndarray) -> None:
    """Write (N, 3) points to .npy (float64) or binary .ply (float32) atomically."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in CLOUD_SUFFIXES:
        raise OutputError(f"{path}: write the completion as .npy or .ply")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise OutputError(f"{path.parent}: cannot create folder ({e.strerror})") from None
    pts = np.asarray(pts, dtype=np.float64)
    with atomic_open(path) as f:
        if suffix == ".npy":
            np.save(f, pts)
        else:
            import trimesh

            f.write(cast(bytes, trimesh.PointCloud(pts).export(file_type="ply")))
