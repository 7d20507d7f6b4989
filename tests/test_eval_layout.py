"""The truth file, the run-folder layout, the one marching cubes / sampler, the target and scene
meshes, the hit-count baselines and the cell metric (issues 12, 13, 15, 16), on exact inputs."""

import json

import numpy as np
import pytest
import trimesh
from synthetic_truth import (
    CENTRE,
    SIZE,
    grid_spec,
    solid_grid,
    target_mask,
    truth_arrays,
    write_run,
)

from hfrecon import evaluation as E
from hfrecon.config import MeshConfig
from hfrecon.errors import ConfigError, InputError, OutputError
from hfrecon.evaluation import baselines, cells
from hfrecon.geometry import TargetFrame
from hfrecon.io.run_folder import RunPaths
from hfrecon.io.sinks import GridFileSink
from hfrecon.meshes import sample_surface
from hfrecon.meshing import Mesher, marching_cubes
from hfrecon.truth import Truth
from hfrecon.types import Frame, FrameResult, GridSpec, Mesh
from hfrecon.workspace import Workspace


def test_truth_round_trips_arrays_dtypes_and_key_order(tmp_path):
    src = tmp_path / "a.truth.npz"
    a = truth_arrays()
    np.savez(src, allow_pickle=False, **a)
    t = Truth.load(src)
    t.save(tmp_path / "b.truth.npz")
    back = Truth.load(tmp_path / "b.truth.npz")
    np.testing.assert_array_equal(back.surface_points, np.float32(a["surface_points"]))
    assert back.meta == t.meta and json.loads(back.meta)["source"] == "synthetic box"
    with np.load(tmp_path / "b.truth.npz") as z:
        assert z.files[:5] == [
            "target_vertices", "target_faces", "seabed_vertices", "seabed_faces", "surface_points"
        ]  # fmt: skip
        assert z["surface_points"].dtype == np.float32 and z["seen"].dtype == bool
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".partial")]


def test_truth_faces_out_of_range_is_an_input_error(tmp_path):
    a = truth_arrays()
    a["target_faces"] = a["target_faces"] + 10_000
    np.savez(tmp_path / "x.npz", allow_pickle=False, **a)
    with pytest.raises(InputError, match="malformed truth"):
        Truth.load(tmp_path / "x.npz")


@pytest.mark.parametrize("stem", ["../x", "a/b", ".hidden", "a..b", ""])
def test_run_paths_refuse_stems_that_leave_the_folder(tmp_path, stem):
    with pytest.raises(OutputError):
        RunPaths(tmp_path, stem)


def test_run_paths_find_and_layout(tmp_path):
    (tmp_path / "dive.fused.npz").write_bytes(b"")
    p = RunPaths.find(tmp_path)
    assert p.stem == "dive" and p.scene_ply.name == "dive.scene.ply"
    assert set(p.outputs(rerun=False, mcap=True)) == {"npz", "ply", "scene_ply", "config", "mcap"}
    (tmp_path / "other.fused.npz").write_bytes(b"")
    with pytest.raises(InputError, match="several runs"):
        RunPaths.find(tmp_path)


def test_run_config_that_cannot_be_read_is_an_error(tmp_path):
    d = write_run(tmp_path / "r", {"hilbert": solid_grid(grid_spec())})
    summary = json.loads((d / "synth.summary.json").read_text())
    summary["config"] = {"meshing": {"level": 7.0}}  # out of range
    (d / "synth.summary.json").write_text(json.dumps(summary))
    with pytest.raises(ConfigError, match="meshing.level"):
        E.run_config(E.load_run(d))
    del summary["config"]  # and none at all (no config.toml either)
    (d / "synth.summary.json").write_text(json.dumps(summary))
    with pytest.raises(ConfigError, match="records no config"):
        E.run_config(E.load_run(d))


def test_one_sampler_keeps_the_simulators_draws():
    mesh = trimesh.creation.box(extents=(2.0, 1.0, 0.5))
    m = Mesh(np.asarray(mesh.vertices), np.asarray(mesh.faces))
    pts, face = sample_surface(m, 500, np.random.default_rng(3))
    # the draws the simulator always made: choice over faces by area, then all u, then all v
    rng = np.random.default_rng(3)
    tri = m.vertices[m.faces]
    area2 = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    f = rng.choice(len(tri), size=500, p=area2 / area2.sum())
    u, v = rng.random(500), rng.random(500)
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    t = tri[f]
    np.testing.assert_array_equal(face, f)
    np.testing.assert_array_equal(
        pts, t[:, 0] + u[:, None] * (t[:, 1] - t[:, 0]) + v[:, None] * (t[:, 2] - t[:, 0])
    )


def test_masked_marching_cubes_keeps_vertices_between_mask_cells():
    spec = grid_spec()
    grid = solid_grid(spec)
    mask = target_mask(spec)
    mesh = marching_cubes(grid, spec, 0.5, mask)
    centres = spec.centres()[mask.ravel()]
    assert len(mesh.faces) > 0
    assert np.all(mesh.vertices >= centres.min(0) - 1e-9)
    assert np.all(mesh.vertices <= centres.max(0) + 1e-9)
    # same winding as the unmasked surface: a closed box with outward normals has volume > 0
    full = marching_cubes(grid, spec, 0.5)
    tm = trimesh.Trimesh(full.vertices, full.faces, process=False)
    assert tm.is_watertight and tm.volume == pytest.approx(np.prod(SIZE), rel=0.02)


def test_evaluate_scores_the_mesh_process_writes():
    spec = grid_spec()
    grid = solid_grid(spec)
    mask = target_mask(spec)
    scored = E.extract_surface(grid, spec, mask, 0.6, Mesher.from_config(MeshConfig(level=0.6)))
    written = Mesher.from_config(MeshConfig(level=0.6)).target(grid, spec, mask)
    np.testing.assert_array_equal(scored.vertices, written.vertices)
    np.testing.assert_array_equal(scored.faces, written.faces)


def _sink_result(res=0.1):
    target = TargetFrame.from_pose((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (2.0, 1.0, 1.0))
    ws = Workspace(target=target, resolution=res, margin=0.3, scene_padding=2.0)
    ws.observe(np.array([[-3.0, -3.0, -1.5], [3.0, 3.0, 1.5]]))
    spec = ws.spec()
    c = spec.centres()
    inside = np.all(np.abs(c) <= [0.8, 0.35, 0.35], axis=1)  # the target, in the box
    seabed = np.abs(c[:, 2] + 0.9) < 0.15  # a slab through the whole scene
    speck = np.all(np.abs(c - [0.0, 0.0, 0.7]) < 0.5 * res, axis=1)  # one cell: a tiny piece
    fused = np.where(inside | seabed | speck, 0.9, 0.1).astype(np.float32).reshape(spec.shape)
    mesher = Mesher.from_config(MeshConfig(level=0.6, min_component_faces=20))
    frame = Frame(0, np.eye(4), np.zeros((0, 3)))
    final = FrameResult(0, frame, np.zeros((0, 3)), grids={"fused": fused}, grid=spec,
                        mesh=mesher(fused, spec))  # fmt: skip
    return ws, mesher, final


def test_fused_ply_is_the_target_with_normals_and_the_scene_is_apart(tmp_path):
    ws, mesher, final = _sink_result(res=0.05)
    GridFileSink(tmp_path / "d.fused.npz", tmp_path / "d.fused.ply", ws, mesher=mesher).finish(
        final
    )
    tm = trimesh.load_mesh(tmp_path / "d.fused.ply", process=False)
    header = (tmp_path / "d.fused.ply").read_bytes()[:400]
    assert b"property float nx" in header
    assert np.all(ws.target.inside(np.asarray(tm.vertices), ws.margin + 1e-6))
    n = np.asarray(tm.vertex_normals)
    assert np.allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-4)
    assert np.asarray(tm.vertices)[:, 2].max() < 0.5  # the speck (8 faces) is dropped
    scene = trimesh.load_mesh(tmp_path / "d.scene.ply", process=False)
    assert len(scene.faces) > 0
    assert scene.vertices[:, 2].min() < -1.0  # the seabed beyond the box is in the scene
    assert not np.all(ws.target.inside(np.asarray(scene.vertices), ws.margin), axis=0).all()


def test_hit_counts_and_their_mirror_image_exactly():
    spec = GridSpec(np.array([0.5, 0.5, 0.5]), 1.0, (4, 4, 1))
    T = np.eye(4)
    T[:3, 3] = [2.0, 2.0, 0.5]  # target centre between cells 1 and 2 along y
    cfg = type("T", (), {"size": (4.0, 4.0, 1.0), "symmetry_normal": (0, 1, 0),
                         "symmetry_offset": 0.0})()  # fmt: skip
    counter = baselines.HitCounter(spec, baselines.symmetry_transform(T, cfg))
    hits = np.array([[0.5, 0.5, 0.5]] * 3 + [[3.5, 1.5, 0.5]])  # 3 hits in (0,0), 1 in (3,1)
    list(counter.watch([Frame(0, np.eye(4), hits)]))
    g = counter.grids()
    expect = np.zeros((4, 4, 1))
    expect[0, 0], expect[3, 1] = 1 - np.exp(-1.0), 1 - np.exp(-1 / 3)
    np.testing.assert_allclose(g["hit_counts"], expect, rtol=1e-6)
    expect[0, 3], expect[3, 2] = 1 - np.exp(-1.0), 1 - np.exp(-1 / 3)  # y -> 4 - y
    np.testing.assert_allclose(g["hits_mirror"], expect, rtol=1e-6)


def test_cropping_matches_the_pipelines_range_limits():
    f = Frame(0, np.eye(4), np.array([[0.2, 0, 0], [1.0, 0, 0], [50.0, 0, 0]]))
    (out,) = baselines.cropped([f], 0.5, 40.0)
    np.testing.assert_array_equal(out.points, [[1.0, 0, 0]])


def test_cell_metric_exact_on_a_shell():
    spec = grid_spec()
    a = truth_arrays()
    truth = Truth(Mesh(a["target_vertices"], a["target_faces"]), Mesh(np.zeros((0, 3)),
                  np.zeros((0, 3), np.int64)), a["surface_points"], a["seen"],
                  a["T_world_target"], a["target_size"])  # fmt: skip
    index = E.TruthIndex.build(truth)
    mask = target_mask(spec)
    ci = cells.CellIndex.build(index, spec, mask)
    assert ci.tau == pytest.approx(max(2 * spec.resolution, 0.02 * SIZE.max()))
    d = E.MeshDistance(truth.target)(spec.centres()).reshape(spec.shape)
    shell = np.where(d <= spec.resolution, 0.8, 0.02).astype(np.float32)
    s = cells.cell_scores(shell, ci)
    assert (s["precision"], s["recall"], s["fscore"]) == (1.0, 1.0, 1.0)
    assert s["threshold"] == 0.05  # the first threshold: it keeps only the shell
    # half the shell gone (+y): recall = share of surface samples within tau of the -y half
    half = shell.copy()
    half[spec.centres()[:, 1].reshape(spec.shape) > CENTRE[1] + 0.3] = 0.02
    s = cells.cell_scores(half, ci)
    kept = np.argwhere((half > 0.5) & mask)
    centres = spec.origin + kept * spec.resolution
    from scipy.spatial import KDTree

    dd, _ = KDTree(centres).query(truth.surface_points)
    assert s["precision"] == 1.0 and s["recall"] == pytest.approx(float((dd <= ci.tau).mean()))


def test_evaluate_reports_baselines_and_cell_metric_from_the_log(tmp_path, monkeypatch):
    from test_evaluation import _synth_run

    d = _synth_run(tmp_path)
    (d / "synth.mcap").write_bytes(b"")
    T = np.eye(4)
    T[:3, 3] = [CENTRE[0], -3.0, CENTRE[2]]
    frame = Frame(0, T, np.array([[0.0, 2.5, 0.0]] * 5))  # 5 hits on the -y face's centre
    monkeypatch.setattr(E.runs, "log_frames", lambda log, cfg: iter([frame]))
    r = E.evaluate_run(d).report
    assert {"hit_counts", "hits_mirror"} <= set(r["methods"])
    for name in ("hilbert", "fused", "hit_counts"):
        m = r["methods"][name]
        assert 0 <= m["cell"]["fscore"] <= 1 and m["cell"]["roc_auc"] == m["occupancy"]["roc_auc"]
    assert r["methods"]["fused"]["cell"]["fscore"] == pytest.approx(1.0)


def test_evaluate_reports_progress_per_phase(tmp_path, monkeypatch):
    from test_evaluation import _synth_run

    d = _synth_run(tmp_path)
    (d / "synth.mcap").write_bytes(b"")
    frames = [Frame(i, np.eye(4), np.array([[CENTRE[0], 0.0, CENTRE[2]]])) for i in range(3)]
    monkeypatch.setattr(E.runs, "log_frames", lambda log, cfg: iter(frames))
    calls = []
    E.evaluate_run(d, progress=lambda phase, done, total: calls.append((phase, done)))
    assert [c for c in calls if c[0] == "log"] == [("log", 1), ("log", 2), ("log", 3)]
    scored = [c for c in calls if c[0] == "score"]
    # every method but octomap and the count expert (this run has no counts grid)
    assert scored[0] == ("score", 0) and scored[-1][1] == len(E.METHOD_ORDER) - 2


def test_evaluate_table_fits_120_columns(tmp_path, capsys):
    from test_evaluation import _synth_run

    from hfrecon.cli import run

    _synth_run(tmp_path / "all", "a_long_run_folder_name")
    _synth_run(tmp_path / "all", "b")
    assert run(["evaluate", str(tmp_path / "all"), "--no-plots"]) == 0
    out = capsys.readouterr().out
    table = out[: out.index("wrote")].splitlines()
    assert max(len(line) for line in table) <= 120
    assert "…" not in "\n".join(table) and "evaluation: a_long_run_folder_name" in out
    rows = [line for line in table if line.strip().startswith("fused")]
    assert len(rows) == 2 and all(len(r.split()) == 1 + len(E.TABLE_COLUMNS) for r in rows)
