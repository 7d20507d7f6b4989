"""`hfrecon.reconstruct` and `hfrecon process` on bad input (issues 12, 13, 14): what a run
returns, which target it uses, and that a bad config, a failed run or a hostile output name
leaves one line on stderr, exit 1 and nothing written."""

import json
import logging
import shutil
from pathlib import Path

import numpy as np
import pytest
from mcap_factory import write_ros2_log
from pipeline_fakes import side_pass

import hfrecon
from hfrecon.cli import run
from hfrecon.config import load_config
from hfrecon.errors import ConfigError, OutputError
from hfrecon.geometry import TargetFrame
from hfrecon.workspace import Workspace, check_memory

ROOT = Path(__file__).parents[1]
CI = ROOT / "pipelines" / "ci.toml"
TINY = ROOT / "sample_logs" / "tiny.mcap"
FAST = [
    'fusion.experts=["hilbert", "mirror"]',  # no prior: these tests are about the run, not it
    "output.rerun=false",
    "output.mcap=false",
]


def _cfg(*extra, target=True):
    files = ([TINY.with_suffix(".target.toml")] if target else []) + [CI]
    return load_config(files, [*FAST, *extra])


def _one_line_error(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert err.startswith("error:") and "\n" not in err and "Traceback" not in err, err
    return err


def test_reconstruct_returns_the_run(tmp_path):
    out = tmp_path / "run"
    r = hfrecon.reconstruct(TINY, _cfg("max_frames=4"), out)
    assert isinstance(r, hfrecon.RunSummary) and r.folder == out and r.stem == "tiny"
    assert set(r.outputs) == {"npz", "ply", "scene_ply", "config", "summary"}
    assert all(p.is_file() and p.parent == out for p in r.outputs.values())
    assert r.summary == json.loads(r.outputs["summary"].read_text())
    assert r.summary["counts"]["frames"] == 4 and r.summary["target"] == {"file": None}


def test_a_log_without_a_target_takes_the_file_beside_it(tmp_path, capsys):
    log = tmp_path / "dive.mcap"
    shutil.copy(TINY, log)
    shutil.copy(TINY.with_suffix(".target.toml"), log.with_suffix(".target.toml"))
    sets = [a for s in [*FAST, "max_frames=3"] for a in ("--set", s)]
    assert run(["process", str(log), "-p", str(CI), *sets, "--out", str(tmp_path / "o")]) == 0
    assert "dive.target.toml" in capsys.readouterr().out  # the results table says so
    s = json.loads((tmp_path / "o" / "dive.summary.json").read_text())
    assert s["target"]["file"] == str(log.with_suffix(".target.toml"))
    want = load_config([TINY.with_suffix(".target.toml")]).target
    assert tuple(s["config"]["target"]["center"]) == want.center


def test_no_target_anywhere_is_one_line_saying_how_to_give_one(tmp_path, capsys):
    log = tmp_path / "lonely.mcap"
    shutil.copy(TINY, log)
    assert run(["process", str(log), "--out", str(tmp_path / "o")]) == 1
    err = _one_line_error(capsys)
    assert "--pipeline lonely.target.toml" in err and "--set target.center=" in err
    assert not (tmp_path / "o").exists()


BAD = [
    ("target.size=[-1, 1, 1]", "target.size.0"),
    ("target.size=[0, 0, 0]", "target.size.0"),
    ("target.center=[nan, 0, 0]", "finite number"),
    ("target.rpy_deg=[0, inf, 0]", "finite number"),
    ("seed=-1", "seed"),
    ("hilbert.length_scale_full=[[1, 0, 0], [0, 1], [0, 0, 1]]", "3x3 matrix"),
    ("workspace.resolution=inf", "finite number"),
    ("workspace.min_range=50", "min_range 50.0 must be below max_range"),
    ("output.every=true", "output.every"),
    ('output.name="../escape"', "not a file stem"),
    ('output.name="/tmp/abs"', "not a file stem"),
    ('output.name=".."', "not a file stem"),
    ("prior.enabled=false", "fusion.experts"),
    ("mirror.enabled=false", "fusion.experts"),
    ("workspace.resolution=0.0001", "over workspace.max_memory_gb"),
    ("target.size=[1e6, 1e6, 1e6]", "over workspace.max_memory_gb"),
]


@pytest.mark.parametrize("override, match", BAD, ids=[b[0] for b in BAD])
def test_bad_config_values_exit_1_with_one_line_and_write_nothing(
    tmp_path, capsys, override, match
):
    out = tmp_path / "out"
    argv = ["process", str(TINY), "-p", str(TINY.with_suffix(".target.toml"))]
    assert run([*argv, "--set", override, "--out", str(out)]) == 1
    assert match in _one_line_error(capsys)
    assert list(tmp_path.iterdir()) == []  # no folder, nothing beside it


def test_memory_budget_is_a_config_key_that_set_raises():
    cfg = _cfg("workspace.resolution=0.05")
    t = cfg.target
    ws = Workspace.from_config(TargetFrame.from_pose(t.center, t.rpy_deg, t.size), cfg.workspace)
    need = check_memory(ws, cfg.fusion, 1e3)
    assert 0 < need < cfg.workspace.max_memory_gb / 10  # the sample logs pass with a wide margin
    with pytest.raises(ConfigError, match=r"need ~.* GB .* cells at 0.05 m.*max_memory_gb"):
        check_memory(ws, cfg.fusion, need / 2)
    raised = _cfg("workspace.resolution=0.05", f"workspace.max_memory_gb={need * 2}")
    assert check_memory(ws, raised.fusion, raised.workspace.max_memory_gb) == need


def test_pipeline_folder_and_out_under_a_file_are_one_line(tmp_path, capsys):
    target = str(TINY.with_suffix(".target.toml"))
    assert run(["process", str(TINY), "-p", str(tmp_path), "--out", str(tmp_path / "o")]) == 1
    assert "is a folder, not a pipeline file" in _one_line_error(capsys)
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    assert run(["process", str(TINY), "-p", target, "--out", str(blocker / "sub")]) == 1
    assert "is a file" in _one_line_error(capsys)
    assert run(["process", str(TINY), "-p", target, "--out", str(blocker)]) == 1
    assert "not a folder" in _one_line_error(capsys)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file"]


def test_a_named_run_into_a_used_folder_needs_force(tmp_path):
    out = tmp_path / "o"
    out.mkdir()
    (out / "keep.fused.npz").write_bytes(b"earlier run")
    with pytest.raises(OutputError, match="not empty"):
        hfrecon.reconstruct(TINY, _cfg('output.name="keep"', "max_frames=2"), out)
    assert (out / "keep.fused.npz").read_bytes() == b"earlier run"


def _log_with_empty_clouds(tmp_path: Path) -> Path:
    frames = side_pass(10, 300)
    clouds = [(f.stamp_ns, f.points if i % 2 else np.zeros((0, 3))) for i, f in enumerate(frames)]
    poses = [(f.stamp_ns, f.T_world_sensor) for f in frames]
    poses = [(poses[0][0] - 10**8, poses[0][1]), *poses, (poses[-1][0] + 10**8, poses[-1][1])]
    path = write_ros2_log(tmp_path / "gaps.mcap", clouds, poses)
    path.with_suffix(".target.toml").write_text(
        "[target]\ncenter = [0.0, 0.0, 0.0]\nsize = [2.5, 2.5, 2.5]\n"
    )
    return path


def test_max_frames_keeps_the_sources_warnings(tmp_path, caplog):
    log = _log_with_empty_clouds(tmp_path)
    cfg = load_config([CI], [*FAST, "max_frames=2"])
    with caplog.at_level(logging.WARNING):
        s = hfrecon.reconstruct(log, cfg, tmp_path / "o").summary
    assert s["counts"]["frames"] == 2
    assert any("empty cloud(s) skipped" in w for w in s["warnings"]), s["warnings"]
    assert s["input"]["source"]["warnings"] == s["warnings"]
    assert any("empty cloud(s) skipped" in r.getMessage() for r in caplog.records)


def test_numeric_warnings_are_counted_not_printed(tmp_path, monkeypatch, capsys):
    from hfrecon import pipeline

    real = pipeline.fusion.fuse

    def noisy(*args, **kw):
        np.divide(np.zeros(2), np.zeros(2))  # 0/0: numpy's "invalid value" RuntimeWarning
        return real(*args, **kw)

    monkeypatch.setattr(pipeline.fusion, "fuse", noisy)
    s = hfrecon.reconstruct(TINY, _cfg("max_frames=2"), tmp_path / "o").summary
    assert any("numeric warning(s): invalid value encountered" in w for w in s["warnings"])
    assert "RuntimeWarning" not in capsys.readouterr().err


@pytest.mark.parametrize("existing", [False, True])
def test_a_failed_run_leaves_no_final_file(tmp_path, monkeypatch, existing):
    from hfrecon.io import sinks

    def disk_full(self, final):
        raise OutputError(f"{self.npz_path}: cannot write (No space left on device)")

    out = tmp_path / "o"
    if existing:
        out.mkdir()
    monkeypatch.setattr(sinks.GridFileSink, "finish", disk_full)
    cfg = _cfg("max_frames=3", "output.rerun=true")  # the .rrd is finished before the grids
    with pytest.raises(OutputError, match="No space left"):
        hfrecon.reconstruct(TINY, cfg, out)
    assert (list(out.iterdir()) == []) if existing else not out.exists()
    monkeypatch.undo()
    r = hfrecon.reconstruct(TINY, _cfg("max_frames=3"), out)  # a rerun needs no --force
    assert r.outputs["summary"].is_file()


def test_reconstruct_runs_in_a_worker_thread(tmp_path):
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(1) as pool:
        r = pool.submit(hfrecon.reconstruct, TINY, _cfg("max_frames=2"), tmp_path / "o").result()
    assert r.summary["counts"]["frames"] == 2 and r.outputs["npz"].is_file()
