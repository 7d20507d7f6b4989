"""Surface extraction: marching cubes on an occupancy grid at an iso level (scikit-image), in
world coordinates; cleaned (degenerate triangles and small components removed, optional open3d
Taubin smoothing and quadric decimation); and a binary PLY writer."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import open3d as o3d
from skimage.measure import marching_cubes as _skimage_marching_cubes

from hfrecon.config import MeshConfig
from hfrecon.io.atomic import write_bytes
from hfrecon.types import GridSpec, Mesh


def empty_mesh() -> Mesh:
    """A mesh with no vertices and no faces."""
    return Mesh(np.zeros((0, 3), np.float64), np.zeros((0, 3), np.int64))


@dataclass(frozen=True)
class Mesher:
    """Marching cubes at `level` plus open3d cleaning; `from_config(cfg.meshing)` builds it."""

    # defaults come from the config tree, the one place they live
    level: float = MeshConfig.model_fields["level"].default
    min_component_faces: int = MeshConfig.model_fields["min_component_faces"].default
    smooth_iterations: int = MeshConfig.model_fields["smooth_iterations"].default
    decimate_faces: int = MeshConfig.model_fields["decimate_faces"].default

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
    """Drop triangles with a repeated vertex and components of fewer than `min_component_faces`
    faces (scipy connected components: open3d's clustering is ~10x slower on survey-sized
    meshes), then optionally Taubin-smooth and quadric-decimate with open3d."""
    v, f = mesh.vertices, mesh.faces
    # zero-area triangles stay: marching cubes' slivers keep the surface closed
    f = f[(f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])]
    if min_component_faces > 0 and len(f):
        f = f[_component_sizes(len(v), f) >= min_component_faces]
    mesh = _compact(v, f)
    if (smooth_iterations > 0 or decimate > 0) and len(mesh.faces):
        mesh = _open3d_smooth_decimate(mesh, smooth_iterations, decimate)
    return mesh


def _component_sizes(n_vertices: int, faces: np.ndarray) -> np.ndarray:
    """For each face, the number of faces in its edge-connected component."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    rows = np.concatenate([faces[:, 0], faces[:, 1]])
    cols = np.concatenate([faces[:, 1], faces[:, 2]])
    graph = coo_matrix((np.ones(len(rows), np.int8), (rows, cols)), (n_vertices, n_vertices))
    _, labels = connected_components(graph, directed=False)
    face_label = labels[faces[:, 0]]
    return np.bincount(face_label)[face_label]


def _compact(vertices: np.ndarray, faces: np.ndarray) -> Mesh:
    """Drop unreferenced vertices and renumber the faces."""
    used = np.zeros(len(vertices), bool)
    used[faces.ravel()] = True
    new_index = np.cumsum(used) - 1
    return Mesh(vertices[used], new_index[faces].astype(np.int64))


def _open3d_smooth_decimate(mesh: Mesh, smooth_iterations: int, decimate: int) -> Mesh:
    m = o3d.geometry.TriangleMesh(
        o3d.utility.Vector3dVector(np.ascontiguousarray(mesh.vertices, np.float64)),
        o3d.utility.Vector3iVector(np.ascontiguousarray(mesh.faces, np.int32)),
    )
    if smooth_iterations > 0:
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
