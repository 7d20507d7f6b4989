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
    mesh = Mesher.from_config(MeshConfig(level=0.5, min_component_faces=20, ridge=False))(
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
        mesh = Mesher.from_config(MeshConfig(level=0.5, ridge=False))(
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


def _thick_shell(res=0.05, n=41, r=0.5, width=0.15):
    """P > 0.6 over a shell 5 cells thick around the sphere of radius r (a fat Hilbert shell:
    P peaks on the surface, falls off parabolically), 0 far inside and outside it."""
    spec = GridSpec(np.full(3, -1.0), res, (n, n, n))
    d = np.linalg.norm(spec.centres(), axis=1).reshape(spec.shape)
    p = np.maximum(0.0, 0.95 - 0.35 * ((d - r) / width) ** 2)
    return p.astype(np.float32), spec, d


def test_ridge_thin_puts_a_thin_surface_on_the_shells_centre():
    from hfrecon.meshing import ridge_thin

    grid, spec, d = _thick_shell()
    out = ridge_thin(grid, level=0.6, sigma=0.7)
    before, after = grid > 0.6 + 1e-6, out > 0.6 + 1e-6
    # along a ray from the centre: 5 cells above the level before (|d - r| < width), the
    # ridge cell(s) after
    ray = slice(20, 41), 20, 20
    assert before[ray].sum() == 5 and 1 <= after[ray].sum() <= 2
    assert np.all(np.abs(d[after] - 0.5) <= 0.05)  # within a cell of the true radius
    assert after.sum() < 0.35 * before.sum() and not (after & ~before).any()
    # cells at or below 0.5 are untouched, the others stay above 0.5 in the same order
    np.testing.assert_array_equal(out[grid <= 0.5], grid[grid <= 0.5])
    assert np.all(out[grid > 0.5] > 0.5)
    col = out[ray][grid[ray] > 0.5]
    side = np.diff(col[np.argmax(col) :])
    assert np.all(side <= 0)
    # the mesh at the level: one thin sheet at r = 0.5 instead of an inner and an outer one
    r_before = np.linalg.norm(marching_cubes(grid, spec, 0.6).vertices, axis=1)
    r_after = np.linalg.norm(marching_cubes(out, spec, 0.6).vertices, axis=1)
    # measured 0.149 -> 0.045 m: the mesh wraps the one-cell sheet, its vertices within a cell
    assert np.abs(r_before - 0.5).mean() > 0.1
    assert np.abs(r_after - 0.5).mean() < spec.resolution


def test_mesher_ridge_option_thins_only_when_set():
    from hfrecon.errors import ConfigError
    from hfrecon.meshing import ridge_thin

    grid, _, _ = _thick_shell(n=21, res=0.1)
    assert Mesher.from_config(MeshConfig(ridge=False)).surface_grid(grid) is grid
    assert MeshConfig().ridge  # on by default (issue 16)
    thin = Mesher.from_config(
        MeshConfig(ridge=True, ridge_sigma=0.7, level=0.6, ridge_space="p")
    ).surface_grid(grid)
    np.testing.assert_array_equal(thin, ridge_thin(grid, 0.6, 0.7))
    from hfrecon.config import load_config

    with pytest.raises(ConfigError, match="ridge needs level"):
        load_config(overrides=["meshing.level=0.5"])
    assert load_config(overrides=["meshing.level=0.5", "meshing.ridge=false"]).meshing.level == 0.5
    with pytest.raises(ConfigError, match="meshing.level"):
        ridge_thin(grid, 0.5, 0.7)
    low = np.full((3, 3, 3), 0.4, np.float32)
    np.testing.assert_array_equal(ridge_thin(low, 0.6, 0.7), low)  # nothing above 0.5


def _ridge_reference(p, level, sigma):
    """ridge_thin as first written: every step on the whole grid (the reference for the crop)."""
    from scipy.ndimage import gaussian_filter, map_coordinates

    cand = np.argwhere(p > 0.5)
    s = gaussian_filter(p.astype(np.float64), sigma)
    grad = np.gradient(s)
    at = tuple(cand.T)
    H = np.empty((len(cand), 3, 3))
    for i in range(3):
        gi = np.gradient(grad[i])
        for j in range(3):
            H[:, i, j] = gi[j][at]
    val, vec = np.linalg.eigh(0.5 * (H + H.transpose(0, 2, 1)))
    n = vec[:, :, 0]
    here = s[at]
    ahead = map_coordinates(s, (cand + n).T, order=1, mode="nearest")
    behind = map_coordinates(s, (cand - n).T, order=1, mode="nearest")
    off = ~((val[:, 0] < 0) & (here >= ahead) & (here >= behind))
    out = p.copy()
    idx = tuple(cand[off].T)
    out[idx] = 0.5 + (level - 0.5) * (out[idx] - 0.5) / 0.5
    return out


def test_ridge_thin_on_its_crop_gives_the_whole_grids_values_and_keeps_outside_a_region():
    from scipy.ndimage import gaussian_filter

    from hfrecon.meshing import ridge_thin

    rng = np.random.default_rng(3)
    grid = gaussian_filter(rng.random((70, 60, 40)), 2.0)
    grid = ((grid - grid.min()) / (grid.max() - grid.min())).astype(np.float32)
    grid[:, :, :8] = 0.2  # cells above 0.5 away from one face: the crop is interior there
    want = _ridge_reference(grid, 0.6, 0.7)
    np.testing.assert_array_equal(ridge_thin(grid, 0.6, 0.7), want)
    region = np.zeros(grid.shape, bool)
    region[20:50, 10:40, 12:30] = True
    got = ridge_thin(grid, 0.6, 0.7, region)
    np.testing.assert_array_equal(got[region], want[region])
    np.testing.assert_array_equal(got[~region], grid[~region])
    assert not np.array_equal(want[region], grid[region])  # something was thinned in there
