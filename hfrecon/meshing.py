"""Surface extraction: marching cubes on an occupancy grid at an iso level (scikit-image), in
world coordinates, cleaned with open3d (duplicates, degenerate and small components removed,
optional Taubin smoothing and quadric decimation), and a binary PLY writer."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import open3d as o3d
from skimage.measure import marching_cubes as _skimage_marching_cubes

from hfrecon.io.atomic import write_bytes
from hfrecon.types import GridSpec, Mesh


def empty_mesh() -> Mesh:
    """A mesh with no vertices and no faces."""
    return Mesh(np.zeros((0, 3), np.float64), np.zeros((0, 3), np.int64))


@dataclass(frozen=True)
class Mesher:
    """Marching cubes at `level` plus open3d cleaning; `from_config(cfg.meshing)` builds it."""

    level: float = 0.5
    min_component_faces: int = 20
    smooth_iterations: int = 0
    decimate_faces: int = 0

    @classmethod
    def from_config(cls, cfg) -> Mesher:
        """Unpack a MeshConfig."""
        return cls(
            level=cfg.level,
            min_component_faces=cfg.min_component_faces,
            smooth_iterations=cfg.smooth_iterations,
            decimate_faces=cfg.decimate_faces,
        )

    def __call__(self, grid: np.ndarray, spec: GridSpec) -> Mesh:
        """Extract and clean the `level` iso-surface of `grid` (nx, ny, nz) laid out by `spec`."""
        mesh = marching_cubes(grid, spec, self.level)
        if len(mesh.faces) == 0:
            return mesh
        return clean(mesh, self.min_component_faces, self.smooth_iterations, self.decimate_faces)


def marching_cubes(grid: np.ndarray, spec: GridSpec, level: float) -> Mesh:
    """Raw iso-surface of `grid` at `level`, vertices in world metres; empty when not crossed."""
    grid = np.asarray(grid, dtype=np.float32)
    if min(grid.shape) < 2 or not (grid.min() < level < grid.max()):
        return empty_mesh()
    verts, faces, _, _ = _skimage_marching_cubes(grid, level=level, spacing=(spec.resolution,) * 3)
    verts = verts.astype(np.float64) + np.asarray(spec.origin, np.float64)
    # scikit-image winds triangles towards rising values; flip so normals face free space
    return Mesh(verts, np.ascontiguousarray(faces[:, ::-1], dtype=np.int64))


def clean(mesh: Mesh, min_component_faces: int, smooth_iterations: int, decimate: int) -> Mesh:
    """Merge duplicates, drop degenerate triangles and components with fewer than
    `min_component_faces` faces, then optionally Taubin-smooth and decimate."""
    m = o3d.geometry.TriangleMesh(
        o3d.utility.Vector3dVector(mesh.vertices), o3d.utility.Vector3iVector(mesh.faces)
    )
    m.remove_duplicated_vertices()
    m.remove_degenerate_triangles()
    m.remove_duplicated_triangles()
    if min_component_faces > 0 and len(m.triangles):
        labels, counts, _ = m.cluster_connected_triangles()
        counts = np.asarray(counts)
        small = counts[np.asarray(labels)] < min_component_faces
        m.remove_triangles_by_mask(small)
    m.remove_unreferenced_vertices()
    if smooth_iterations > 0 and len(m.triangles):
        m = m.filter_smooth_taubin(number_of_iterations=smooth_iterations)
    if decimate > 0 and len(m.triangles) > decimate:
        m = m.simplify_quadric_decimation(target_number_of_triangles=decimate)
        m.remove_unreferenced_vertices()
    return Mesh(np.asarray(m.vertices, np.float64), np.asarray(m.triangles, np.int64))


def ply_bytes(mesh: Mesh) -> bytes:
    """Binary little-endian PLY of `mesh` (float32 vertices, int32 indices)."""
    header = (
        "ply\nformat binary_little_endian 1.0\ncomment hfrecon fused occupancy iso-surface\n"
        f"element vertex {len(mesh.vertices)}\nproperty float x\nproperty float y\n"
        f"property float z\nelement face {len(mesh.faces)}\n"
        "property list uchar int vertex_indices\nend_header\n"
    ).encode("ascii")
    verts = np.ascontiguousarray(mesh.vertices, dtype="<f4").tobytes()
    faces = np.zeros(len(mesh.faces), dtype=[("n", "u1"), ("idx", "<i4", (3,))])
    faces["n"] = 3
    faces["idx"] = mesh.faces
    return header + verts + faces.tobytes()


def write_ply(path: Path, mesh: Mesh) -> None:
    """Write `mesh` as binary PLY atomically (an empty mesh gives a valid, empty PLY)."""
    write_bytes(path, ply_bytes(mesh))
