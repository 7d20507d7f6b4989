"""The FLS ray caster: hits on the mesh, occlusion, field of view, noise bounds, seen flags."""

from __future__ import annotations

import numpy as np
import open3d as o3d
import pytest

from hfrecon.geometry import make_T, rpy_matrix
from hfrecon.sim.sonar import SEABED_ID, TARGET_ID, SonarModel, SonarSimulator
from hfrecon.sim.targets import make_seabed
from hfrecon.sim.truth import SeenTracker, sample_surface
from hfrecon.types import Mesh


def box(lo, hi) -> Mesh:
    m = o3d.geometry.TriangleMesh.create_box(*(np.asarray(hi) - np.asarray(lo)))
    return Mesh(np.asarray(m.vertices) + np.asarray(lo), np.asarray(m.triangles).astype(np.int64))


def sphere(centre, radius) -> Mesh:
    m = o3d.geometry.TriangleMesh.create_sphere(radius, resolution=12)
    return Mesh(np.asarray(m.vertices) + centre, np.asarray(m.triangles).astype(np.int64))


def concat(*meshes: Mesh) -> Mesh:
    off = np.cumsum([0] + [len(m.vertices) for m in meshes])
    return Mesh(
        np.concatenate([m.vertices for m in meshes]),
        np.concatenate([m.faces + o for m, o in zip(meshes, off, strict=False)]),
    )


# sensor 1.5 m above the origin looking along +x, tilted 15 deg down
T_WS = make_T(rpy_matrix([0, 15, 0]), [0.0, 0.0, 1.5])
NOISY = SonarModel(
    beams=64,
    elevation_samples=8,
    min_range=0.5,
    max_range=6.0,
    range_noise=0.05,
    azimuth_noise=np.radians(0.3),
    elevation_noise=np.radians(1.5),
    outlier_rate=0.05,
)
CLEAN = SonarModel(beams=64, elevation_samples=8, min_range=0.5, max_range=6.0)


def distance_to(mesh: Mesh, points_world: np.ndarray) -> np.ndarray:
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        o3d.core.Tensor(mesh.vertices.astype(np.float32)),
        o3d.core.Tensor(mesh.faces.astype(np.uint32)),
    )
    return scene.compute_distance(o3d.core.Tensor(points_world.astype(np.float32))).numpy()


def to_world(p):
    return p @ T_WS[:3, :3].T + T_WS[:3, 3]


def spherical(p):
    r = np.linalg.norm(p, axis=1)
    return np.arctan2(p[:, 1], p[:, 0]), np.arcsin(p[:, 2] / r), r


@pytest.fixture(scope="module")
def scene():
    target = concat(box([2.5, -0.6, 0.0], [3.5, 0.6, 1.2]), sphere([3.0, 1.6, 0.6], 0.5))
    seabed = make_seabed(20.0, 1.0, 0.0, 0)
    return target, seabed


def test_zero_noise_hits_lie_on_the_mesh(scene):
    target, seabed = scene
    ping = SonarSimulator(target, seabed, CLEAN).ping(T_WS, np.random.default_rng(1))
    on_t = ping.geometry == TARGET_ID
    assert on_t.sum() > 100 and (ping.geometry == SEABED_ID).sum() > 100
    np.testing.assert_array_equal(ping.points, ping.true_points)
    assert distance_to(target, to_world(ping.points[on_t])).max() < 1e-6
    # the flat seabed is z = 0: check it exactly in float64
    assert np.abs(to_world(ping.points[~on_t])[:, 2]).max() < 1e-9
    # box faces in float64: each box hit has one coordinate on a face plane
    pw = to_world(ping.points[on_t])
    in_box = pw[:, 0] < 3.5 + 1e-9
    in_box &= np.abs(pw[:, 1]) <= 0.6 + 1e-9
    faces = np.abs(pw[in_box][:, [0, 1, 1, 2]] - [2.5, 0.6, -0.6, 1.2]).min(1)
    assert faces.max() < 1e-9


def test_no_hit_behind_a_surface():
    # a small box hidden exactly behind a larger one, seen from a sensor at the origin
    front = box([3.0, -1.5, -1.5], [3.2, 1.5, 1.5])
    hidden = box([5.0, -0.5, -0.5], [5.5, 0.5, 0.5])
    model = SonarModel(beams=128, elevation_samples=16, azimuth_fov=np.radians(60))
    sim = SonarSimulator(concat(front, hidden), None, model)
    ping = sim.ping(np.eye(4), np.random.default_rng(2))
    assert len(ping.points) > 500
    assert ping.points[:, 0].max() < 3.0 + 1e-9  # nothing beyond the front face
    # and along every ray nothing lies closer than the reported hit
    pts = ping.points
    r = np.linalg.norm(pts, axis=1)
    # rays with the hit as their direction vector: t = 1 is the hit, so [0, 1 - 1e-5] is clear
    rays = np.hstack([np.zeros_like(pts), pts]).astype(np.float32)
    occluded = sim.scene.test_occlusions(o3d.core.Tensor(rays), tnear=0.0, tfar=1 - 1e-5)
    assert not occluded.numpy().any()
    unit = np.hstack([np.zeros_like(pts), pts / r[:, None]]).astype(np.float32)
    first = sim.scene.cast_rays(o3d.core.Tensor(unit))["t_hit"].numpy()
    np.testing.assert_allclose(first, r, atol=1e-5)


def test_every_hit_inside_fov_and_range(scene):
    target, seabed = scene
    ping = SonarSimulator(target, seabed, CLEAN).ping(T_WS, np.random.default_rng(3))
    az, el, r = spherical(ping.points)
    eps = 1e-9
    assert np.abs(az).max() <= CLEAN.azimuth_fov / 2 + eps
    assert np.abs(el).max() <= CLEAN.elevation_fov / 2 + eps
    assert r.min() >= CLEAN.min_range - eps and r.max() <= CLEAN.max_range + eps


def test_noise_within_stated_bounds(scene):
    target, seabed = scene
    ping = SonarSimulator(target, seabed, NOISY).ping(T_WS, np.random.default_rng(4))
    good = ~ping.outlier
    assert 0.02 < ping.outlier.mean() < 0.09
    assert np.isnan(ping.true_points[ping.outlier]).all()
    r_true = np.linalg.norm(ping.true_points[good], axis=1)
    err = np.linalg.norm(ping.points[good] - ping.true_points[good], axis=1)
    assert (err <= NOISY.max_displacement(r_true) + 1e-9).all()
    assert err.mean() > 0.01  # the noise is really there
    # range error alone is clipped at noise_clip stds
    dr = np.linalg.norm(ping.points[good], axis=1) - r_true
    assert np.abs(dr).max() <= NOISY.noise_clip * NOISY.range_noise + 1e-9
    # outliers are inside the field of view and range
    az, el, r = spherical(ping.points[ping.outlier])
    assert np.abs(az).max() <= NOISY.azimuth_fov / 2
    assert np.abs(el).max() <= NOISY.elevation_fov / 2
    assert r.min() >= NOISY.min_range and r.max() <= NOISY.max_range
    assert ping.intensity.dtype == np.float32
    assert ping.intensity.min() >= 0 and ping.intensity.max() <= 1


def test_same_generator_state_same_ping(scene):
    target, seabed = scene
    sim = SonarSimulator(target, seabed, NOISY)
    a = sim.ping(T_WS, np.random.default_rng(5))
    b = sim.ping(T_WS, np.random.default_rng(5))
    np.testing.assert_array_equal(a.points, b.points)
    np.testing.assert_array_equal(a.intensity, b.intensity)


def test_seen_flags_match_brute_force(scene):
    target, _ = scene
    rng = np.random.default_rng(6)
    pts, normals = sample_surface(target, rng, density=200.0)
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0)
    assert distance_to(target, pts).max() < 1e-5
    tracker = SeenTracker(pts, 0.1)
    hits = [rng.uniform([2.4, -0.7, 0], [3.6, 2.2, 1.3], (50, 3)) for _ in range(3)]
    for h in hits:
        tracker.add(h)
    all_hits = np.concatenate(hits)
    d = np.linalg.norm(pts[:, None] - all_hits[None], axis=2).min(1)
    np.testing.assert_array_equal(tracker.seen, d <= 0.1)
    assert 0 < tracker.seen.sum() < len(pts)


def test_surface_samples_area_weighted():
    # a 1 x 1 x 1 box has area 6: density 100 gives 600 samples, 100 per face on average
    cube = box([0, 0, 0], [1, 1, 1])
    pts, normals = sample_surface(cube, np.random.default_rng(7), density=100.0)
    assert len(pts) == 600
    per_face = [np.sum(np.isclose(pts[:, a], v)) for a in range(3) for v in (0, 1)]
    assert sum(per_face) >= 600 and min(per_face) > 60
    pts2, _ = sample_surface(cube, np.random.default_rng(7), count=50)
    assert len(pts2) == 50
