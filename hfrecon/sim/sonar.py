"""Forward-looking sonar by ray casting (open3d RaycastingScene): beams over the azimuth aperture,
jittered rays over the elevation aperture, first hits only (occlusion is real), then range,
azimuth and elevation noise and speckle outliers. Sensor frame `sonar_link`: x along the boresight,
y left, z up; azimuth is left-positive about z, elevation up-positive."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hfrecon.types import Mesh

TARGET_ID, SEABED_ID = 0, 1


@dataclass(frozen=True)
class SonarModel:
    """FLS geometry and noise (angles in radians, lengths in metres)."""

    azimuth_fov: float = np.radians(130.0)
    elevation_fov: float = np.radians(20.0)
    beams: int = 256
    elevation_samples: int = 6
    min_range: float = 1.0
    max_range: float = 30.0
    range_noise: float = 0.0
    azimuth_noise: float = 0.0
    elevation_noise: float = 0.0
    noise_clip: float = 3.0
    outlier_rate: float = 0.0

    def beam_azimuths(self) -> np.ndarray:
        """Centre azimuth of each beam, (beams,), spread evenly over the aperture."""
        half = self.azimuth_fov / 2
        return -half + (np.arange(self.beams) + 0.5) * self.azimuth_fov / self.beams

    def max_displacement(self, r: np.ndarray) -> np.ndarray:
        """Largest distance a noisy (non-outlier) return can lie from its true hit at range r."""
        c = self.noise_clip
        return c * self.range_noise + (r + c * self.range_noise) * c * (
            self.azimuth_noise + self.elevation_noise
        )


@dataclass(frozen=True)
class Ping:
    """One frame's returns in the sensor frame.

    points: (N, 3) float64 noisy returns (what is logged); intensity (N,) float32 in [0, 1];
    true_points: (N, 3) noise-free hits (NaN for outliers); geometry: (N,) int8 TARGET_ID /
    SEABED_ID / -1 (outlier); outlier: (N,) bool.
    """

    points: np.ndarray
    intensity: np.ndarray
    true_points: np.ndarray
    geometry: np.ndarray
    outlier: np.ndarray


def directions(azimuth: np.ndarray, elevation: np.ndarray) -> np.ndarray:
    """Unit vectors (N, 3) in the sensor frame for azimuth/elevation (N,) in radians."""
    ce = np.cos(elevation)
    return np.stack([ce * np.cos(azimuth), ce * np.sin(azimuth), np.sin(elevation)], 1)


class SonarSimulator:
    """Ray casts an FLS against a target mesh and an optional seabed mesh."""

    def __init__(self, target: Mesh, seabed: Mesh | None, model: SonarModel):
        import open3d as o3d

        self.model = model
        self.scene = o3d.t.geometry.RaycastingScene()
        self._meshes = [target] + ([seabed] if seabed is not None else [])
        self._ids = [self.scene.add_triangles(*_o3d_arrays(m)) for m in self._meshes]

    def ray_angles(self, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """(azimuth, elevation) of this frame's rays: every beam, stratified jittered elevations."""
        m = self.model
        az = np.repeat(m.beam_azimuths(), m.elevation_samples)
        k = np.tile(np.arange(m.elevation_samples), m.beams)
        u = rng.random(len(az))
        el = -m.elevation_fov / 2 + (k + u) * m.elevation_fov / m.elevation_samples
        return az, el

    def cast(self, T_world_sensor: np.ndarray, d_sensor: np.ndarray):
        """First hit of every ray (N, 3 sensor-frame directions): range (N,) float64 (inf for a
        miss), geometry kind (N,) int8, unit world normal of the hit triangle (N, 3)."""
        import open3d as o3d

        d_world = d_sensor @ T_world_sensor[:3, :3].T
        o_world = T_world_sensor[:3, 3]
        rays = np.hstack([np.broadcast_to(o_world, d_world.shape), d_world])
        out = self.scene.cast_rays(o3d.core.Tensor(rays.astype(np.float32)))
        t = out["t_hit"].numpy().astype(np.float64)
        gid = out["geometry_ids"].numpy().astype(np.int64)
        prim = out["primitive_ids"].numpy().astype(np.int64)
        kinds = np.full(len(t), -1, np.int8)
        normals = np.zeros((len(t), 3))
        for kind, (mesh, g) in enumerate(zip(self._meshes, self._ids, strict=True)):
            sel = np.isfinite(t) & (gid == g)
            # the float32 caster finds the triangle; the range is recomputed in float64 against
            # that triangle's plane so zero-noise hits lie on the mesh to rounding
            tri = mesh.vertices[mesh.faces[prim[sel]]]
            n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
            n /= np.linalg.norm(n, axis=1, keepdims=True) + 1e-300
            denom = np.einsum("ij,ij->i", n, d_world[sel])
            t_exact = np.einsum("ij,ij->i", n, tri[:, 0] - o_world) / np.where(
                np.abs(denom) > 1e-12, denom, 1e-12
            )
            t[sel] = np.where(np.abs(denom) > 1e-12, t_exact, t[sel])
            kinds[sel] = kind
            normals[sel] = n
        return t, kinds, normals, d_world

    def ping(self, T_world_sensor: np.ndarray, rng: np.random.Generator) -> Ping:
        """Simulate one frame: cast, gate by range, add noise and outliers."""
        m = self.model
        az, el = self.ray_angles(rng)
        t, kinds, normals, d_world = self.cast(T_world_sensor, directions(az, el))
        ok = np.isfinite(t) & (t >= m.min_range) & (t <= m.max_range)
        az, el, r, kinds = az[ok], el[ok], t[ok], kinds[ok]
        cos_inc = np.abs(np.einsum("ij,ij->i", normals[ok], d_world[ok]))
        true_pts = directions(az, el) * r[:, None]
        n = len(r)
        c = m.noise_clip
        r_n = r + np.clip(rng.normal(0, 1, n), -c, c) * m.range_noise
        az_n = az + np.clip(rng.normal(0, 1, n), -c, c) * m.azimuth_noise
        el_n = el + np.clip(rng.normal(0, 1, n), -c, c) * m.elevation_noise
        intensity = 0.2 + 0.8 * cos_inc * (1 - 0.5 * r / m.max_range)
        intensity = intensity + 0.05 * rng.normal(0, 1, n)
        outlier = rng.random(n) < m.outlier_rate
        k = int(outlier.sum())
        half_az, half_el = m.azimuth_fov / 2, m.elevation_fov / 2
        az_n[outlier] = rng.uniform(-half_az, half_az, k)
        el_n[outlier] = rng.uniform(-half_el, half_el, k)
        r_n[outlier] = rng.uniform(m.min_range, m.max_range, k)
        intensity[outlier] = rng.uniform(0.0, 0.3, k)
        points = directions(az_n, el_n) * r_n[:, None]
        true_pts[outlier] = np.nan
        kinds = kinds.copy()
        kinds[outlier] = -1
        return Ping(points, np.clip(intensity, 0, 1).astype(np.float32), true_pts, kinds, outlier)


def _o3d_arrays(mesh: Mesh):
    import open3d as o3d

    v = o3d.core.Tensor(np.ascontiguousarray(mesh.vertices, np.float32))
    f = o3d.core.Tensor(np.ascontiguousarray(mesh.faces, np.uint32))
    return v, f
