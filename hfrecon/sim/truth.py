"""Ground truth of a simulated dive: dense area-weighted samples of the true target surface with
normals, and which of them some noise-free target hit came within `seen_radius` of (`seen`).

File `<stem>.truth.npz` (read and written by `hfrecon.truth.Truth`):
  target_vertices (V,3) float64, target_faces (F,3) int64, seabed_vertices, seabed_faces,
  surface_points (M,3) float32, surface_normals (M,3) float32 (outward where the mesh is
  consistently wound), seen (M,) bool, seen_radius float, T_world_target (4,4),
  target_size (3,), T_base_sensor (4,4), stamps_ns (K,) int64 (one per sonar frame),
  T_world_base_true (K,4,4), T_world_base_logged (K,4,4), meta (JSON string)."""

from __future__ import annotations

import numpy as np
from scipy.spatial import KDTree

from hfrecon import meshes
from hfrecon.types import Mesh


def sample_surface(
    mesh: Mesh, rng: np.random.Generator, *, density: float = 40.0, count: int | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Area-weighted uniform samples of a mesh surface: points (M, 3) and face normals (M, 3);
    M = count, or round(density * area)."""
    tri = mesh.vertices[mesh.faces]
    area2 = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    area2 = area2[area2 > 0]  # summed as before, so M stays what existing truth files hold
    m = count if count is not None else max(1, int(round(density * area2.sum() / 2)))
    pts, face = meshes.sample_surface(mesh, m, rng)
    return pts, meshes.face_normals(mesh, face)


class SeenTracker:
    """Marks surface samples within `radius` of any hit (fed frame by frame)."""

    def __init__(self, surface_points: np.ndarray, radius: float):
        self.tree = KDTree(surface_points)
        self.radius = radius
        self.seen = np.zeros(len(surface_points), bool)

    def add(self, hits_world: np.ndarray) -> None:
        """Mark the samples near these (K, 3) noise-free hits."""
        if len(hits_world) == 0:
            return
        d, _ = KDTree(hits_world).query(
            self.tree.data, distance_upper_bound=self.radius * (1 + 1e-12)
        )
        self.seen |= d <= self.radius
