"""A tiny synthetic truth + run folder for the evaluation and mirror tests (no simulator needed).

Target: an axis-aligned box 2.0 x 1.0 x 0.6 m centred at CENTRE, faces on cell boundaries of a
0.1 m grid; the -y half of its surface is "seen" (a side pass from -y)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, cast

import numpy as np
import trimesh

from hfrecon.geometry import make_T
from hfrecon.types import GridSpec

CENTRE = np.array([5.0, 0.0, 1.0])
SIZE = np.array([2.0, 1.0, 0.6])
RES = 0.1
MARGIN = 0.5


def box_mesh(centre=CENTRE, size=SIZE) -> trimesh.Trimesh:
    """The true target mesh (world frame)."""
    m = trimesh.creation.box(extents=size)
    m.apply_translation(centre)
    return m


def grid_spec() -> GridSpec:
    """A grid over the target box + MARGIN whose cell boundaries hold the box faces."""
    lower = CENTRE - SIZE / 2 - MARGIN
    nx, ny, nz = (int(round(s)) for s in (SIZE + 2 * MARGIN) / RES)
    return GridSpec(lower + RES / 2, RES, (nx, ny, nz))


def truth_arrays(n: int = 20000, seed: int = 0, mesh=None) -> dict[str, Any]:
    """The truth.npz contents for the box target (seabed: a plane just under the box)."""
    mesh = box_mesh() if mesh is None else mesh
    pts, face = trimesh.sample.sample_surface_even(mesh, n, seed=seed)
    normals = mesh.face_normals[face]
    seen = pts[:, 1] < CENTRE[1] - 1e-9
    z0 = CENTRE[2] - SIZE[2] / 2 - 0.3
    sv = np.array([[0, -5, z0], [10, -5, z0], [10, 5, z0], [0, 5, z0]], float)
    sf = np.array([[0, 1, 2], [0, 2, 3]])
    return {
        "target_vertices": mesh.vertices, "target_faces": mesh.faces,
        "seabed_vertices": sv, "seabed_faces": sf,
        "surface_points": pts, "surface_normals": normals, "seen": seen,
        "seen_radius": np.float64(0.1), "T_world_target": make_T(np.eye(3), CENTRE),
        "target_size": SIZE, "stamps_ns": np.zeros(0, np.int64),
        "T_world_base_true": np.zeros((0, 4, 4)), "T_world_base_logged": np.zeros((0, 4, 4)),
        "meta": np.array(json.dumps({"source": "synthetic box"})),
    }  # fmt: skip


def solid_grid(spec: GridSpec, centre=CENTRE, size=SIZE, inside=0.9, outside=0.1) -> np.ndarray:
    """P = inside within the box, outside elsewhere: marching cubes recovers the box faces."""
    c = spec.centres()
    ins = np.all(np.abs(c - centre) <= size / 2, axis=1)
    return np.where(ins, inside, outside).astype(np.float32).reshape(spec.shape)


def band_grid(spec: GridSpec, inside=0.9, outside=0.1, mesh=None) -> np.ndarray:
    """P = inside within one cell of the true surface, outside elsewhere (a perfect shell)."""
    from hfrecon.evaluation import MeshDistance
    from hfrecon.types import Mesh

    m = box_mesh() if mesh is None else mesh
    d = MeshDistance(Mesh(m.vertices, m.faces))(spec.centres())
    return np.where(d <= spec.resolution, inside, outside).astype(np.float32).reshape(spec.shape)


def target_mask(spec: GridSpec) -> np.ndarray:
    """Cells in the target box grown by MARGIN (here: the whole grid but the outer layer)."""
    c = spec.centres()
    return np.all(np.abs(c - CENTRE) <= SIZE / 2 + MARGIN - RES, axis=1).reshape(spec.shape)


def write_run(folder: Path, grids: dict[str, np.ndarray], stem: str = "synth",
              log: Path | None = None, truth: bool = True) -> Path:  # fmt: skip
    """A run folder as `hfrecon process` writes it (npz + summary), plus truth beside the log."""
    folder.mkdir(parents=True, exist_ok=True)
    spec = grid_spec()
    log = log or folder / f"{stem}.mcap"
    np.savez(
        folder / f"{stem}.fused.npz", origin=spec.origin, resolution=spec.resolution,
        shape=np.array(spec.shape), target_mask=target_mask(spec),
        T_world_target=make_T(np.eye(3), CENTRE), target_size=SIZE, allow_pickle=False, **grids,
    )  # fmt: skip
    summary = {"input": {"log": str(log)}, "config": {}, "counts": {}, "timings_s": {}}
    (folder / f"{stem}.summary.json").write_text(json.dumps(summary))
    if truth:
        np.savez(
            log.with_name(log.name.rsplit(".", 1)[0] + ".truth.npz"),
            allow_pickle=False,
            **truth_arrays(),
        )
    return folder


def asymmetric_mesh() -> trimesh.Trimesh:
    """The box plus a 0.6 x 0.3 x 0.3 m block on its seen (-y) side only: not mirror-symmetric."""
    block = trimesh.creation.box(extents=(0.6, 0.3, 0.3))
    block.apply_translation(CENTRE + np.array([0.3, -0.65, 0.0]))
    return cast(trimesh.Trimesh, trimesh.util.concatenate([box_mesh(), block]))


class GridMap:
    """A Hilbert-map stand-in: trilinear look-up in a grid, exactly 0.5 outside it."""

    def __init__(self, spec: GridSpec, grid: np.ndarray):
        from scipy.interpolate import RegularGridInterpolator

        axes = [spec.origin[a] + spec.resolution * np.arange(spec.shape[a]) for a in range(3)]
        self._f = RegularGridInterpolator(axes, grid, bounds_error=False, fill_value=0.5)

    def query(self, points: np.ndarray) -> np.ndarray:
        """(M, 3) world points -> (M,) P in [0, 1]."""
        return self._f(points).astype(np.float64)
