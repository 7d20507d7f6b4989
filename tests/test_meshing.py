import numpy as np
import pytest
import trimesh

from hfrecon.config import MeshConfig
from hfrecon.io.ply import ply_bytes, write_ply
from hfrecon.meshing import Mesher, marching_cubes
from hfrecon.types import GridSpec, Mesh


def _ball_grid(origin=(-1.0, -1.0, -1.0), res=0.05, n=41, r=0.5):
    spec = GridSpec(np.asarray(origin, float), res, (n, n, n))
    centre = np.asarray(origin) + 0.5 * (n - 1) * res
    d = np.linalg.norm(spec.centres() - centre, axis=1).reshape(spec.shape)
    return (1.0 / (1.0 + np.exp((d - r) / 0.05))).astype(np.float32), spec, centre


def test_sphere_mesh_is_closed_outward_and_in_world_coordinates():
    grid, spec, centre = _ball_grid(origin=(10.0, -4.0, 2.0))
    mesh = Mesher.from_config(MeshConfig(level=0.5, min_component_faces=20))(
        grid, spec
    )  # the ball has P = 0.5 at r
    radii = np.linalg.norm(mesh.vertices - centre, axis=1)
    assert radii.min() > 0.47 and radii.max() < 0.53
    tm = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False)
    assert tm.is_watertight
    assert tm.volume == pytest.approx(4 / 3 * np.pi * 0.5**3, rel=0.03)  # > 0: outward normals


def test_level_moves_the_surface():
    grid, spec, centre = _ball_grid()
    # P = 1 / (1 + exp((d - r) / s)) = level  <=>  d = r + s log(1 / level - 1)
    mesh = marching_cubes(grid, spec, 0.2)
    want = 0.5 + 0.05 * np.log(1 / 0.2 - 1)
    assert np.median(np.linalg.norm(mesh.vertices - centre, axis=1)) == pytest.approx(
        want, abs=0.01
    )


def test_grid_that_never_crosses_the_level_gives_an_empty_mesh():
    spec = GridSpec(np.zeros(3), 0.1, (5, 5, 5))
    for value in (0.0, 0.5, 0.3):
        mesh = Mesher.from_config(MeshConfig(level=0.5))(
            np.full(spec.shape, value, np.float32), spec
        )
        assert mesh.vertices.shape == (0, 3) and mesh.faces.shape == (0, 3)


def test_small_components_are_removed():
    grid, spec, _ = _ball_grid()
    grid[1:3, 1:3, 1:3] = 1.0  # a speck in a corner: a few dozen faces
    raw = marching_cubes(grid, spec, 0.5)
    kept = Mesher.from_config(MeshConfig(min_component_faces=200))(grid, spec)
    assert len(kept.faces) < len(raw.faces)
    assert np.all(kept.vertices > -0.6)  # the speck near (-0.95, -0.95, -0.95) is gone
    assert (
        Mesher.from_config(MeshConfig(min_component_faces=0))(grid, spec).vertices.min() < -0.9
    )  # kept when 0


def test_smoothing_and_decimation():
    grid, spec, _ = _ball_grid()
    mesh = Mesher.from_config(MeshConfig(smooth_iterations=5, decimate_faces=400))(grid, spec)
    assert 0 < len(mesh.faces) <= 400


def test_ply_round_trip(tmp_path):
    grid, spec, _ = _ball_grid()
    mesh = Mesher.from_config(MeshConfig())(grid, spec)
    path = tmp_path / "m.ply"
    write_ply(path, mesh)
    assert list(tmp_path.iterdir()) == [path]
    back = trimesh.load_mesh(path, process=False)
    np.testing.assert_allclose(back.vertices, mesh.vertices, atol=1e-5)
    np.testing.assert_array_equal(back.faces, mesh.faces)


def test_empty_ply_is_valid():
    data = ply_bytes(Mesh(np.zeros((0, 3)), np.zeros((0, 3), np.int64)))
    assert b"element vertex 0" in data and b"element face 0" in data
    assert data.endswith(b"end_header\n")
