import json

import numpy as np
import pytest
from synthetic_truth import CENTRE, band_grid, grid_spec, solid_grid, truth_arrays, write_run

from hfrecon import evaluation as E
from hfrecon.cli import run
from hfrecon.config import MeshConfig
from hfrecon.meshing import Mesher
from hfrecon.types import Frame, GridSpec, Mesh

MESHER = Mesher.from_config(MeshConfig())  # the config's meshing, as a run has it


def _half(grid, spec, value=0.5):
    """The grid with its +y half (the unseen side) replaced by `value`."""
    out = grid.copy()
    out[spec.centres()[:, 1].reshape(spec.shape) > CENTRE[1]] = value
    return out


def test_occupancy_scores_exact():
    labels = np.array([0, 0, 1, 1], bool)
    s = E.occupancy_scores(np.array([0.1, 0.4, 0.35, 0.8]), labels)
    assert s["roc_auc"] == pytest.approx(0.75)
    assert s["best_f1"] == pytest.approx(0.8)
    assert s["best_f1_threshold"] == pytest.approx(0.35)
    assert s["f1_at_level"] == pytest.approx(2 / 3)  # only 0.8 is above 0.5: P=1, R=1/2
    assert E.occupancy_scores(np.ones(3), np.ones(3, bool))["roc_auc"] is None


def test_surface_band_uses_mesh_distance_and_ignores_seabed():
    spec = grid_spec()
    truth = _truth()
    mask = np.ones(spec.shape, bool)
    occ, ign = E.surface_band(truth, spec, mask)
    d = E.MeshDistance(truth.target)(spec.centres()).reshape(spec.shape)
    assert np.array_equal(occ, d <= spec.resolution)
    # the seabed plane is 0.3 m under the box: its nearest cell layer is ignored, not negative
    z = spec.centres()[:, 2].reshape(spec.shape)
    z0 = CENTRE[2] - 0.3 - 0.3
    assert ign[np.abs(z - z0) < 0.06].all() and not (ign & occ).any()
    assert not ign[np.abs(z - z0) > 0.11].any()


def _truth():
    a = truth_arrays()
    return E.Truth(
        target=Mesh(a["target_vertices"], a["target_faces"]),
        seabed=Mesh(a["seabed_vertices"], a["seabed_faces"]),
        surface_points=a["surface_points"], seen=a["seen"],
        T_world_target=a["T_world_target"], target_size=a["target_size"],
    )  # fmt: skip


def test_solid_box_grid_recovers_the_surface_exactly():
    spec = grid_spec()
    index = E.TruthIndex.build(_truth())
    mesh = E.extract_surface(solid_grid(spec), spec, np.ones(spec.shape, bool), E.LEVEL, MESHER)
    m = E.surface_metrics(mesh, index, tau=0.1, spacing=0.05)
    assert m["precision"] > 0.999 and m["recall"] > 0.999
    assert m["chamfer_m"] < 0.01
    assert m["seen"]["fscore"] > 0.999 and m["unseen"]["fscore"] > 0.999


def test_half_seen_grid_splits_recall_by_seen_flag():
    spec = grid_spec()
    index = E.TruthIndex.build(_truth())
    mesh = E.extract_surface(
        _half(solid_grid(spec), spec, 0.1), spec, np.ones(spec.shape, bool), E.LEVEL, MESHER
    )
    m = E.surface_metrics(mesh, index, tau=0.1, spacing=0.05)
    assert m["seen"]["recall"] > 0.95
    assert m["unseen"]["recall"] < 0.15  # only the strip along the cut plane is within 0.1 m
    assert m["unseen"]["completeness_m"] > 0.2


def test_empty_and_unknown_grids_have_no_surface():
    spec = grid_spec()
    index = E.TruthIndex.build(_truth())
    for value in (0.1, 0.5):  # all free, all unknown: 0.5 is not occupied
        mesh = E.extract_surface(np.full(spec.shape, value, np.float32), spec,
                                 np.ones(spec.shape, bool), E.LEVEL, MESHER)  # fmt: skip
        m = E.surface_metrics(mesh, index, tau=0.1, spacing=0.05)
        assert len(mesh.faces) == 0
        assert (m["recall"], m["fscore"], m["precision"], m["chamfer_m"]) == (0.0, 0.0, None, None)


def test_observed_mask_marks_ray_cells_and_hit_neighbours_exactly():
    spec = GridSpec(np.array([0.5, 0.5, 0.5]), 1.0, (10, 3, 3))
    T = np.eye(4)
    T[:3, 3] = [-5.0, 1.5, 1.5]
    frame = Frame(0, T, np.array([[11.5, 0.0, 0.0], [0.2, 0.0, 0.0]]))  # hit in cell 6; too near
    obs = E.observed_mask([frame], spec, min_range=0.5)
    expect = np.zeros(spec.shape, bool)
    expect[:7, 1, 1] = True  # the ray up to its hit cell
    expect[5:8, :, :] = True  # every cell within one cell of the hit
    assert np.array_equal(obs, expect)


def test_occluded_false_positives_exact_counts():
    grid = np.array([0.9, 0.9, 0.5, 0.2, 0.9, 0.7]).reshape(6, 1, 1).astype(np.float32)
    occluded = np.array([1, 1, 1, 1, 0, 1], bool).reshape(6, 1, 1)
    occupied = np.array([1, 0, 0, 0, 0, 0], bool).reshape(6, 1, 1)
    ignored = np.array([0, 0, 0, 0, 0, 1], bool).reshape(6, 1, 1)
    r = E.occluded_false_positives(grid, occluded, occupied, ignored, 0.5)
    assert r["fp_cells"] == 1 and r["occluded_free_cells"] == 3
    assert r["fp_rate"] == pytest.approx(1 / 3)
    assert r["fp_volume_m3"] == pytest.approx(0.125)


def _synth_run(tmp_path, stem="synth"):
    spec = grid_spec()
    solid = solid_grid(spec)
    hilbert = _half(band_grid(spec), spec)
    # overconfident just behind the seen side, as the seed's Hilbert map is
    c = spec.centres().reshape(*spec.shape, 3)
    behind = (np.abs(c[..., 1] - 0.2) < 0.06) & (np.abs(c[..., 0] - CENTRE[0]) < 0.8)
    hilbert[behind & (np.abs(c[..., 2] - CENTRE[2]) < 0.2)] = 0.8
    grids = {"hilbert": hilbert, "prior": solid, "fused": band_grid(spec),
             "mirror": np.full(spec.shape, 0.5, np.float32)}  # fmt: skip
    return write_run(tmp_path / stem, grids, stem=stem)


def test_cli_single_run_writes_report_table_and_plots(tmp_path, capsys):
    d = _synth_run(tmp_path)
    assert run(["evaluate", str(d)]) == 0
    out = capsys.readouterr().out
    assert "Hilbert-only" in out and "fused" in out
    report = json.loads((d / "synth.eval.json").read_text())
    assert report["format"] == E.REPORT_FORMAT
    assert report["settings"]["observed_from"] == "hilbert"  # no log here to ray-cast
    assert report["methods"]["mirror"] == {"skipped": "constant grid (0.5)"}
    assert report["methods"]["prior"]["surface"]["fscore"] > 0.99
    assert report["methods"]["fused"]["occupancy"]["roc_auc"] == pytest.approx(1.0)
    # without rays, "observed" = Hilbert map not 0.5, so its own overconfidence is not caught
    assert report["methods"]["hilbert"]["occluded"]["fp_cells"] == 0
    md = (d / "synth.eval.md").read_text()
    assert "| fused |" in md and "Not scored: mirror" in md
    for kind in ("roc", "fscore", "slices"):
        assert (d / f"synth.{kind}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not list(d.glob(".*tmp*"))


def test_evaluation_is_deterministic(tmp_path):
    d = _synth_run(tmp_path)
    a = E.evaluate_run(d).report
    b = E.evaluate_run(d).report
    assert json.dumps(a) == json.dumps(b)


def test_observed_cells_come_from_the_log_when_present(tmp_path, monkeypatch):
    d = _synth_run(tmp_path)
    (d / "synth.mcap").write_bytes(b"")
    spec = grid_spec()
    T = np.eye(4)
    T[:3, 3] = [CENTRE[0], -3.0, CENTRE[2]]
    frame = Frame(0, T, np.array([[0.0, 2.5, 0.0]]))  # one ray to the -y face's centre
    monkeypatch.setattr(E.runs, "log_frames", lambda log, cfg: iter([frame]))
    ev = E.evaluate_run(d)
    assert ev.report["settings"]["observed_from"] == "rays"
    obs = ev.report["counts"]["observed_cells"]
    assert 0 < obs < 40 and ev.report["counts"]["occluded_cells"] + obs == int(
        ev.run.target_mask.sum()
    )
    assert spec.shape == ev.run.spec.shape
    # the 16 x 2 x 4 overconfident Hilbert cells behind the seen face are occluded false positives
    assert ev.report["methods"]["hilbert"]["occluded"]["fp_cells"] == 128
    assert ev.report["methods"]["fused"]["occluded"]["fp_cells"] == 0


def test_cli_folder_of_runs_prints_one_table(tmp_path, capsys):
    _synth_run(tmp_path / "all", "a")
    _synth_run(tmp_path / "all", "b")
    assert run(["evaluate", str(tmp_path / "all"), "--no-plots"]) == 0
    out = capsys.readouterr().out
    assert out.count("Hilbert-only") == 2
    md = (tmp_path / "all" / "evaluation.md").read_text()
    assert "## a" in md and "## b" in md
    assert set(json.loads((tmp_path / "all" / "evaluation.json").read_text())) == {"a", "b"}
    assert not list((tmp_path / "all" / "a").glob("*.png"))


@pytest.mark.parametrize(
    "setup, match",
    [
        (lambda p: p / "missing", "not a folder"),
        (lambda p: p, "no run folders"),
        (lambda p: write_run(p / "r", {"hilbert": solid_grid(grid_spec())}, truth=False),
         "no such truth file"),
    ],
)  # fmt: skip
def test_cli_errors_are_one_line(tmp_path, capsys, setup, match):
    path = setup(tmp_path)
    assert run(["evaluate", str(path)]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("error:") and match in err and "\n" not in err


def test_bad_truth_file_is_an_input_error(tmp_path):
    bad = tmp_path / "bad.truth.npz"
    np.savez(bad, surface_points=np.zeros((3, 3)))
    with pytest.raises(E.InputError, match="not a truth file"):
        E.Truth.load(bad)


def test_lookup_dotted_paths():
    r = {"methods": {"fused": {"surface": {"fscore": 0.5}}}}
    assert E.lookup(r, "methods.fused.surface.fscore") == 0.5
    assert E.lookup(r, "methods.prior.surface.fscore") is None


def test_check_floors_fails_below_floor_above_ceiling_and_when_missing():
    report = {"methods": {"fused": {"surface": {"fscore": 0.6}, "occluded": {"fp_rate": 0.2}},
                          "hilbert": {"surface": {"fscore": 0.6}}}}  # fmt: skip
    floors = {
        "side-pass": {
            "min": {"fused.surface.fscore": 0.5, "fused.occupancy.roc_auc": 0.5},
            "max": {"fused.occluded.fp_rate": 0.1},
            "above": {"fused.surface.fscore": "hilbert.surface.fscore"},
            "log": "side_pass",
        },
        "orbit": {"min": {"fused.surface.fscore": 0.1}},
    }
    rows = {(r[0], r[2].split()[0]): r for r in E.check_floors({"side-pass": report}, floors)}
    assert rows[("side-pass.fused.surface.fscore", ">=")][3] is True
    assert rows[("side-pass.fused.occupancy.roc_auc", ">=")][3] is False  # not measured
    assert rows[("side-pass.fused.occluded.fp_rate", "<=")][3] is False  # 0.2 > 0.1
    assert rows[("orbit.fused.surface.fscore", ">=")][3] is False  # run missing
    assert len(rows) == 5 and rows[("side-pass.fused.surface.fscore", ">")][3] is False  # equal
    assert "hilbert.surface.fscore" in rows[("side-pass.fused.surface.fscore", ">")][2]
    better = {"methods": {**report["methods"], "hilbert": {"surface": {"fscore": 0.5}}}}
    above = {"s": {"above": {"fused.surface.fscore": "hilbert.surface.fscore"}}}
    assert E.check_floors({"s": better}, above)[0][3] is True
    assert E.check_floors({"s": report}, above)[0][3] is False  # equal is not better
    assert E.check_floors(
        {"side-pass": report}, {"side-pass": {"min": {"fused.surface.fscore": 0.6}}}
    )[0][3]


def test_surfaces_are_scored_at_the_runs_meshing_level(tmp_path):
    d = _synth_run(tmp_path)
    summary = json.loads((d / "synth.summary.json").read_text())
    summary["config"] = {"meshing": {"level": 0.85}}
    (d / "synth.summary.json").write_text(json.dumps(summary))
    ev = E.evaluate_run(d)
    assert ev.report["settings"]["level"] == 0.85
    # the solid prior grid is 0.9 inside: still a surface at 0.85; the 0.8 Hilbert cells are not
    assert ev.report["methods"]["prior"]["surface"]["fscore"] > 0.99
    assert E.evaluate_run(d, level=0.95).report["methods"]["prior"]["surface"]["mesh_faces"] == 0


def test_cli_folder_keys_runs_by_folder_when_stems_repeat(tmp_path, capsys):
    spec = grid_spec()
    for name in ("default", "mirror"):  # one log, two presets: same stem, two folders
        write_run(tmp_path / "runs" / name, {"hilbert": solid_grid(spec)}, stem="side_pass")
    assert run(["evaluate", str(tmp_path / "runs"), "--no-plots"]) == 0
    combined = json.loads((tmp_path / "runs" / "evaluation.json").read_text())
    assert set(combined) == {"default", "mirror"}
    assert "default" in capsys.readouterr().out
