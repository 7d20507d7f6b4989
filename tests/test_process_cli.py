"""End-to-end `hfrecon process` runs on a tiny log with the ci preset."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import trimesh
from mcap_factory import write_ros2_log
from pipeline_fakes import side_pass

from hfrecon.cli import run
from hfrecon.io.run_folder import RunPaths, make_run_folder

ROOT = Path(__file__).parents[1]
CI = ROOT / "pipelines" / "ci.toml"
TINY = ROOT / "sample_logs" / "tiny.mcap"
WEIGHTS = ROOT / "hfrecon" / "prior" / "weights" / "aircraft.pt"


def _synthetic_log(path: Path, n: int) -> tuple[Path, list[str]]:
    frames = side_pass(n, 400)
    poses = [(f.stamp_ns, f.T_world_sensor) for f in frames]
    poses = [
        (frames[0].stamp_ns - 10**8, poses[0][1]),
        *poses,
        (frames[-1].stamp_ns + 10**8, poses[-1][1]),
    ]
    write_ros2_log(path, [(f.stamp_ns, f.points) for f in frames], poses)
    preset = path.with_suffix(".target.toml")
    preset.write_text("[target]\ncenter = [0.0, 0.0, 0.0]\nsize = [2.5, 2.5, 2.5]\n")
    return path, ["-p", str(preset)]


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    """(log path, preset args): the committed tiny sample log, else a synthetic side pass."""
    if TINY.exists():
        return TINY, ["-p", str(TINY.with_suffix(".target.toml"))]
    return _synthetic_log(tmp_path_factory.mktemp("log") / "tiny.mcap", 12)


def _args(log, out, *extra):
    path, preset = log
    prior = [] if WEIGHTS.exists() else ["--set", 'fusion.experts=["hilbert", "mirror"]']
    return ["process", str(path), "--out", str(out), *preset, "-p", str(CI), *prior, *extra]


@pytest.fixture(scope="module")
def first_run(log, tmp_path_factory):
    out = tmp_path_factory.mktemp("run1")
    assert run(_args(log, out)) == 0
    return RunPaths(out, log[0].stem)


def test_run_folder_holds_every_output(first_run):
    names = sorted(p.name for p in first_run.folder.iterdir())
    stem = first_run.stem
    suffixes = (".config.toml", ".fused.npz", ".fused.ply", ".mcap", ".rrd", ".scene.ply")
    want = [f"{stem}{s}" for s in (*suffixes, ".summary.json")]
    assert names == sorted(want)


def test_summary(first_run, log):
    s = json.loads(first_run.summary.read_text())
    assert s["input"]["log"] == str(log[0].resolve())
    assert s["config"]["workspace"]["resolution"] == 0.25
    assert s["counts"]["frames"] == s["input"]["source"]["frames"] > 0
    assert s["real_time_factor"] > 0 and s["cpu_real_time_factor"] > 0
    assert s["timings_s"]["hilbert_update"] > 0
    assert {"hfrecon", "torch", "rerun-sdk", "open3d"} <= set(s["versions"])
    assert first_run.config.read_text().count("resolution = 0.25") == 1


def test_npz_grids(first_run):
    z = np.load(first_run.npz)
    shape = tuple(int(n) for n in z["shape"])
    for key in ("hilbert", "prior", "fused"):
        assert z[key].shape == shape and z[key].dtype == np.float32
        assert 0.0 <= z[key].min() and z[key].max() <= 1.0
    assert z["target_mask"].shape == shape and 0 < z["target_mask"].sum() < z["target_mask"].size
    assert float(z["resolution"]) == 0.25
    assert z["T_world_target"].shape == (4, 4) and z["target_size"].shape == (3,)
    assert (z["fused"] > 0.5).any()


def test_mesh_is_non_empty_and_inside_the_workspace(first_run):
    z = np.load(first_run.npz)
    mesh = trimesh.load_mesh(first_run.ply, process=False)
    assert len(mesh.faces) > 0
    lo = z["origin"] - 0.5 * z["resolution"]
    hi = z["origin"] + (z["shape"] - 0.5) * z["resolution"]
    assert np.all(mesh.vertices >= lo - 1e-6) and np.all(mesh.vertices <= hi + 1e-6)


def test_fused_ply_is_the_target_with_normals(first_run):
    from hfrecon.geometry import TargetFrame

    z = np.load(first_run.npz)
    cfg = json.loads(first_run.summary.read_text())["config"]
    target = TargetFrame(z["T_world_target"], z["target_size"])
    mesh = trimesh.load_mesh(first_run.ply, process=False)
    assert b"property float nx" in first_run.ply.read_bytes()[:400]
    assert len(mesh.faces) > 0
    assert np.all(target.inside(np.asarray(mesh.vertices), cfg["workspace"]["margin"] + 1e-6))
    assert first_run.scene_ply.read_bytes().startswith(b"ply\n")


def test_rrd_has_the_entities_and_one_frame_per_processed_frame(first_run):
    from rerun.chunk import RrdReader

    n = json.loads(first_run.summary.read_text())["counts"]["frames"]
    ents, frames = set(), set()
    for chunk in RrdReader(first_run.rrd).store().stream().to_chunks():
        ents.add(chunk.entity_path)
        if "frame" in chunk.timeline_names:
            frames.update(chunk.to_record_batch().column("frame").to_pylist())
    for e in (
        "world",
        "world/sonar",
        "world/measurements/frame",
        "world/measurements/accumulated/0",  # the first chunk of the accumulated cloud
        "world/occupancy/hilbert",
        "world/occupancy/fused",
        "world/mesh/fused",
        "timings/hilbert_update",
    ):
        assert "/" + e in ents
    assert frames == set(range(n))


def test_mcap_has_the_topics_and_decodes(first_run):
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    from hfrecon.io.mcap_sink import OCCUPANCY_TOPIC, TOPICS

    counts = {}
    with open(first_run.mcap, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, _, msg in reader.iter_decoded_messages():
            assert schema is not None and schema.name.startswith("foxglove.") and msg is not None
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    n = json.loads(first_run.summary.read_text())["counts"]["frames"]
    assert counts["/tf"] == counts["/hfrecon/measurements"] == n
    assert counts["/hfrecon/occupancy/fused"] >= 2
    assert counts["/hfrecon/mesh"] == counts["/hfrecon/occupancy/fused"]  # every output frame
    grids = {OCCUPANCY_TOPIC.format(g) for g in ("hilbert", "prior", "mirror", "counts", "fused")}
    assert set(counts) <= set(TOPICS.values()) | grids
    assert counts[OCCUPANCY_TOPIC.format("mirror")] >= 2  # the default fuses the mirror expert


def test_same_input_twice_gives_identical_grids(first_run, log, tmp_path):
    assert run(_args(log, tmp_path / "again", "--no-rerun", "--no-mcap")) == 0
    a, b = np.load(first_run.npz), np.load(tmp_path / "again" / first_run.npz.name)
    for key in ("hilbert", "prior", "fused", "target_mask", "origin", "shape"):
        np.testing.assert_array_equal(a[key], b[key])
    assert not (tmp_path / "again" / first_run.rrd.name).exists()


def test_existing_non_empty_out_is_refused(first_run, log, capsys):
    assert run(_args(log, first_run.folder)) == 1
    assert "not empty" in capsys.readouterr().err


def test_missing_log_is_one_line(tmp_path, capsys):
    assert run(["process", str(tmp_path / "nope.mcap"), "--out", str(tmp_path / "o")]) == 1
    assert "no such file" in capsys.readouterr().err


def test_default_folder_is_new_per_run(tmp_path, monkeypatch):
    import datetime

    monkeypatch.chdir(tmp_path)
    now = datetime.datetime(2026, 1, 2, 3, 4, 5)
    a = make_run_folder(None, "dive", now=now)
    (a / "x").write_text("taken")
    b = make_run_folder(None, "dive", now=now)
    assert a == Path("runs/dive-20260102-030405") and b == Path("runs/dive-20260102-030405-2")


def _interrupted(log, tmp_path, sig):
    """Start a slow run in a subprocess, send `sig` once its streams are open; the folder."""
    path, preset = _synthetic_log(tmp_path / "long.mcap", 400)
    out = tmp_path / "out"
    args = [
        *_args((path, preset), out, "--every", "1", "--set", "workspace.resolution=0.1"),
        *(
            "--set",
            'fusion.experts=["hilbert", "mirror"]',
        ),  # about files, not the prior: start fast
    ]
    proc = subprocess.Popen(
        [sys.executable, "-m", "hfrecon", *args],
        env=dict(os.environ, PYTHONUNBUFFERED="1"),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        cwd=tmp_path,
        # a shell's background job inherits SIGINT ignored; Ctrl-C must reach this run
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    deadline = time.monotonic() + 60
    while not list(out.glob("*.rrd.partial")) and time.monotonic() < deadline:
        assert proc.poll() is None, proc.stderr.read().decode() if proc.stderr else ""
        time.sleep(0.05)
    time.sleep(1.0)  # mid-run
    proc.send_signal(sig)
    proc.wait(timeout=60)
    err = proc.stderr.read().decode() if proc.stderr else ""
    return out, proc.returncode, err[-4000:]


@pytest.mark.parametrize(("sig", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_ctrl_c_or_sigterm_leaves_only_complete_files(log, tmp_path, sig, code):
    out, returncode, err = _interrupted(log, tmp_path, sig)
    assert returncode == code, err  # 128 + the signal, as a shell reports it
    assert not out.exists()  # the run made the folder and left nothing in it: it is removed


def test_sigkill_leaves_only_partial_files_besides_complete_ones(log, tmp_path):
    out, code, _ = _interrupted(log, tmp_path, signal.SIGKILL)
    assert code == -signal.SIGKILL
    finals = [p.name for p in out.iterdir() if not p.name.endswith(".partial")]
    assert finals == []  # the config is written with the summary, at the end
    assert {p.name for p in out.glob("*.partial")} <= {"long.rrd.partial", "long.mcap.partial"}


def test_max_frames_and_every_flags(log, tmp_path):
    out = tmp_path / "short"
    args = _args(log, out, "--max-frames", "7", "--every", "3", "--no-rerun", "--no-mcap")
    # without viewers no sink reads a frame's grids: output frames only when asked for anyway
    keep = ["--set", "output.skip_unread_frames=false"]
    assert run([*args, "--set", 'fusion.experts=["hilbert", "mirror"]', *keep]) == 0
    s = json.loads((out / f"{log[0].stem}.summary.json").read_text())
    assert s["counts"]["frames"] == 7 and s["config"]["max_frames"] == 7
    assert s["counts"]["output_frames"] == 4  # frames 0, 3, 6 and the final result
    assert s["input"]["duration_s"] == pytest.approx(6 * 0.2, abs=1e-6)  # 5 Hz: 7 frames' span
    assert sorted(s["outputs"]) == ["config", "npz", "ply", "scene_ply"]
