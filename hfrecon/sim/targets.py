"""The simulated scene: a target mesh posed on a seabed like a wreck (tilted, partly buried)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hfrecon.geometry import make_T, rpy_matrix, transform_points
from hfrecon.types import Mesh


@dataclass(frozen=True)
class Scene:
    """The target in the world and in its own frame, the seabed, and the target's a-priori box."""

    target_world: Mesh
    target_local: Mesh  # in the target frame (x fwd, y port, z up, centred on its box)
    seabed: Mesh | None
    T_world_target: np.ndarray  # (4, 4)
    target_size: np.ndarray  # (3,) full box extent in the target frame

    @property
    def center(self) -> np.ndarray:
        """Target box centre in the world, (3,)."""
        return self.T_world_target[:3, 3]


def seabed_height(xy: np.ndarray, roughness: float, seed: int) -> np.ndarray:
    """Smooth seeded seabed heights z(x, y) (std about `roughness`) at (N, 2) points."""
    if roughness == 0:
        return np.zeros(len(xy))
    rng = np.random.default_rng([seed, 7919])
    n = 12
    wavelength = rng.uniform(6.0, 30.0, n)  # gentle bumps, tens of metres
    theta = rng.uniform(0, 2 * np.pi, n)
    phase = rng.uniform(0, 2 * np.pi, n)
    k = (2 * np.pi / wavelength)[:, None] * np.stack([np.cos(theta), np.sin(theta)], 1)
    # a sum of n unit-amplitude cosines has std sqrt(n / 2)
    z = np.cos(xy @ k.T + phase).sum(1)
    return z * roughness / np.sqrt(n / 2)


def make_seabed(size: float, resolution: float, roughness: float, seed: int) -> Mesh:
    """A square height-field seabed centred on the world origin, mean height 0."""
    n = max(2, int(round(size / resolution)) + 1)
    axis = np.linspace(-size / 2, size / 2, n)
    gx, gy = np.meshgrid(axis, axis, indexing="ij")
    xy = np.stack([gx.ravel(), gy.ravel()], 1)
    v = np.column_stack([xy, seabed_height(xy, roughness, seed)])
    i, j = np.meshgrid(np.arange(n - 1), np.arange(n - 1), indexing="ij")
    a = (i * n + j).ravel()
    b, c, d = a + n, a + 1, a + n + 1
    # counter-clockwise seen from above, so the normals point up
    faces = np.concatenate([np.stack([a, b, d], 1), np.stack([a, d, c], 1)])
    return Mesh(v, faces.astype(np.int64))


def place_target(
    target_local: Mesh,
    *,
    yaw_deg: float = 0.0,
    roll_deg: float = 0.0,
    pitch_deg: float = 0.0,
    burial: float = 0.0,
    seabed: Mesh | None = None,
    ground_height: float = 0.0,
) -> Scene:
    """Pose a target-frame mesh so its lowest point lies `burial` below the ground at the world
    origin (horizontal position 0, 0), rotated by roll/pitch/yaw."""
    used = np.unique(target_local.faces)
    lo, hi = target_local.vertices[used].min(0), target_local.vertices[used].max(0)
    size = hi - lo
    R = rpy_matrix([roll_deg, pitch_deg, yaw_deg])
    box_centre = 0.5 * (lo + hi)
    rotated = (target_local.vertices[used] - box_centre) @ R.T
    z = ground_height - burial - rotated[:, 2].min()
    # the target frame's origin is its box centre (TargetFrame convention)
    T_world_target = make_T(R, np.array([0.0, 0.0, z]))
    local = Mesh(target_local.vertices - box_centre, target_local.faces)
    world = Mesh(transform_points(T_world_target, local.vertices), local.faces)
    return Scene(world, local, seabed, T_world_target, size)


def build_scene(
    target_local: Mesh,
    *,
    yaw_deg: float = 0.0,
    roll_deg: float = 0.0,
    pitch_deg: float = 0.0,
    burial: float = 0.0,
    seabed: bool = True,
    seabed_size: float = 120.0,
    seabed_resolution: float = 1.0,
    seabed_roughness: float = 0.0,
    seed: int = 0,
) -> Scene:
    """Target (already in the target frame, e.g. from `hfrecon.meshes.load_target`) on a seabed."""
    bed = make_seabed(seabed_size, seabed_resolution, seabed_roughness, seed) if seabed else None
    ground = float(seabed_height(np.zeros((1, 2)), seabed_roughness, seed)[0]) if seabed else 0.0
    return place_target(
        target_local,
        yaw_deg=yaw_deg,
        roll_deg=roll_deg,
        pitch_deg=pitch_deg,
        burial=burial,
        seabed=bed,
        ground_height=ground,
    )
