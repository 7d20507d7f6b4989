"""OctoMap, the incumbent baseline, through octomap-python: same frames in, a P(occupied) grid out.

`octomap_tree` inserts each frame with `OcTree.insertPointCloud(points, origin)` (full ray
casting, free cells along each beam, occupied end cells); `tree_to_grid` samples the tree's leaf
occupancies at a GridSpec's cell centres, with never-observed cells at 0.5.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np

from hfrecon.errors import InputError
from hfrecon.types import Frame, GridSpec


def _pairs(frames: Iterable[Any]) -> Iterable[tuple[np.ndarray, np.ndarray]]:
    """(origin (3,), points_world (N,3)) from Frames or from such pairs."""
    for f in frames:
        if isinstance(f, Frame):
            yield np.asarray(f.origin_world, dtype=np.float64), f.points_world()
        else:
            o, p = f
            yield np.asarray(o, dtype=np.float64).reshape(3), np.asarray(p, dtype=np.float64)


def octomap_tree(frames: Iterable[Any], resolution: float):
    """An `octomap.OcTree(resolution)` with every frame inserted, in order."""
    import octomap

    if not resolution > 0:
        raise InputError(f"octomap resolution must be > 0, got {resolution}")
    tree = octomap.OcTree(float(resolution))
    for origin, points in _pairs(frames):
        if points.ndim != 2 or points.shape[1] != 3 or not np.all(np.isfinite(points)):
            raise InputError("octomap frame: expected finite (N, 3) points in the world frame")
        if len(points):
            tree.insertPointCloud(np.ascontiguousarray(points), np.ascontiguousarray(origin))
    return tree


def tree_to_grid(tree: Any, spec: GridSpec) -> np.ndarray:
    """P(occupied) (nx,ny,nz) float32 at the cell centres of `spec`; unknown cells = 0.5."""
    grid = np.full(spec.shape, 0.5, dtype=np.float32)
    shape = np.asarray(spec.shape)
    lo, hi = spec.lower, spec.upper
    centres, sizes, occ = [], [], []
    for leaf in tree.begin_leafs_bbx(np.asarray(lo, float), np.asarray(hi, float)):
        centres.append(leaf.getCoordinate())
        sizes.append(leaf.getSize())
        occ.append(leaf.getOccupancy())
    if not centres:
        return grid
    c = np.asarray(centres, dtype=np.float64)
    h = np.asarray(sizes, dtype=np.float64)[:, None]
    p = np.asarray(occ, dtype=np.float32)
    # grid cells whose centre lies in the leaf's cube [c - h/2, c + h/2)
    first = np.ceil((c - h / 2 - spec.origin) / spec.resolution - 1e-9).astype(np.int64)
    last = np.ceil((c + h / 2 - spec.origin) / spec.resolution - 1e-9).astype(np.int64) - 1
    first = np.clip(first, 0, shape)
    last = np.clip(last, -1, shape - 1)
    single = np.all(first == last, axis=1)
    i = first[single]
    grid[i[:, 0], i[:, 1], i[:, 2]] = p[single]
    for a, b, v in zip(first[~single], last[~single], p[~single], strict=True):
        if np.all(b >= a):
            grid[a[0] : b[0] + 1, a[1] : b[1] + 1, a[2] : b[2] + 1] = v
    return grid


def octomap_grid(frames: Iterable[Any], spec: GridSpec, resolution: float) -> np.ndarray:
    """OctoMap P(occupied) (nx,ny,nz) float32 on `spec` from Frames or (origin, points) pairs."""
    return tree_to_grid(octomap_tree(frames, resolution), spec)
