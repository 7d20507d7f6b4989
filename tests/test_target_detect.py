"""Target detection: exact answers on synthetic clouds, `hfrecon target` and
`process --detect-target` on the tiny sample log."""

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
from mcap_factory import write_ros2_log

from hfrecon.cli import run
from hfrecon.config import DetectConfig, load_config
from hfrecon.errors import InputError
from hfrecon.geometry import rpy_matrix
from hfrecon.target_detect.detector import Detector
from hfrecon.target_detect.fit import azimuth_gap_deg, find_symmetry

detect_target = Detector.from_config(DetectConfig())  # the [detect] section's defaults

ROOT = Path(__file__).parents[1]
TINY = ROOT / "sample_logs" / "tiny.mcap"
CI = ROOT / "pipelines" / "ci.toml"


def _seabed(rng, tilt_deg=5.0, n=30000, half=20.0, noise=0.05):
    xy = rng.uniform(-half, half, (n, 2))
    z = math.tan(math.radians(tilt_deg)) * xy[:, 0] + rng.normal(0, noise, n)
    return np.column_stack([xy, z])


def _surface(rng, lo, hi, n):
    """Points on the surface of the axis-aligned box lo..hi (bottom face left out)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    p = rng.uniform(lo, hi, (n, 3))
    face = rng.integers(0, 5, n)  # x-, x+, y-, y+, z+
    for k, (axis, side) in enumerate(((0, lo), (0, hi), (1, lo), (1, hi), (2, hi))):
        p[face == k, axis] = side[axis]
    return p


def _body(rng, noise=0.03):
    """A hull 8 x 4 x 2 m with a fin at its stern: mirror-symmetric in y only."""
    hull = _surface(rng, (-4, -2, 0), (4, 2, 2), 20000)
    fin = _surface(rng, (2.5, -0.15, 2), (3.8, 0.15, 3.5), 3000)
    return np.concatenate([hull, fin]) + rng.normal(0, noise, (23000, 3))


def test_box_on_a_tilted_seabed():
    rng = np.random.default_rng(1)
    yaw, center_xy = 25.0, np.array([3.0, -2.0])
    body = _body(rng) @ rpy_matrix((0, 0, yaw)).T
    ground = math.tan(math.radians(5.0)) * center_xy[0]
    body += np.array([center_xy[0], center_xy[1], ground])
    points = np.concatenate([_seabed(rng), body])
    det = detect_target(points)
    tilt = math.degrees(math.acos(det.seabed_normal[2]))
    assert abs(tilt - 5.0) < 0.5
    assert np.linalg.norm(np.subtract(det.center[:2], center_xy)) < 0.3
    assert abs((det.rpy_deg[2] - yaw + 90) % 180 - 90) < 2.0
    assert abs(det.size[0] - 8.0) < 0.6 and abs(det.size[1] - 4.0) < 0.6
    assert det.confidence["symmetry"] > 0.3
    assert det.nose_tail == "ambiguous"


def test_mirror_symmetric_cloud_plane_found():
    rng = np.random.default_rng(2)
    half = rng.uniform((-5, 0.2, 0), (5, 4, 2), (4000, 3))
    half[:, 1] *= 1 + 0.5 * np.sin(half[:, 0])  # irregular, no other symmetry
    cloud = np.concatenate([half, half * (1, -1, 1)]) + (0, 0.7, 0)  # plane y = 0.7
    R = rpy_matrix((8.0, 0.0, 40.0))
    cloud = cloud @ R.T + (10.0, 5.0, 1.0)
    center = cloud.mean(axis=0)
    d = DetectConfig()
    yaw, roll, offset, _, margin = find_symmetry(
        cloud, center, max_roll_deg=d.max_roll_deg, cap=d.mirror_cap, sample=d.mirror_sample
    )
    n_true = R @ (0, 1, 0)
    n_found = rpy_matrix((math.degrees(roll), 0, math.degrees(yaw))) @ (0, 1, 0)
    assert math.degrees(math.acos(min(1.0, abs(n_true @ n_found)))) < 1.5
    assert abs(abs(offset) - abs(n_true @ ((0, 0.7, 0) @ R.T + (10.0, 5.0, 1.0)))) < 0.1
    assert margin > 0.3


def test_azimuth_gap():
    around = np.array([[math.cos(a), math.sin(a)] for a in np.radians(np.arange(0, 360, 20))])
    assert azimuth_gap_deg(around) <= 20.0
    one_side = around[around[:, 1] > 0.1]
    assert azimuth_gap_deg(one_side) >= 180.0


def test_no_target_above_a_flat_seabed():
    rng = np.random.default_rng(3)
    with pytest.raises(InputError, match="no target above the seabed"):
        detect_target(_seabed(rng, tilt_deg=0.0))


def test_cli_writes_a_target_file_that_process_reads(tmp_path, capsys):
    log = tmp_path / "tiny.mcap"
    shutil.copy(TINY, log)
    assert run(["target", str(log)]) == 0
    written = log.with_suffix(".target.toml")
    assert written.is_file() and written.with_suffix(".png").stat().st_size > 1000
    cfg = load_config([written], [])
    true = load_config([TINY.with_suffix(".target.toml")], [])
    assert cfg.target.center is not None and true.target.center is not None
    assert cfg.target.given
    assert np.linalg.norm(np.subtract(cfg.target.center, true.target.center)[:2]) < 2.5
    before = written.read_bytes()
    capsys.readouterr()
    assert run(["target", str(log)]) == 1  # never overwrites without --force
    err = capsys.readouterr().err
    assert "exists" in err and "--force" in err and len(err.strip().splitlines()) == 1
    assert written.read_bytes() == before
    assert run(["target", str(log), "--force", "--near", "0", "0", "--radius", "12"]) == 0


def test_cli_log_without_a_target(tmp_path, capsys):
    rng = np.random.default_rng(4)
    T = np.eye(4)
    T[2, 3] = 5.0
    clouds = []
    for i in range(5):
        xy = rng.uniform(-10, 10, (2000, 2))
        clouds.append((10**9 + i * 10**8, np.column_stack([xy, np.full(2000, -5.0)])))
    poses = [(10**9 + i * 10**8, T) for i in range(-1, 7)]
    log = write_ros2_log(tmp_path / "flat.mcap", clouds, poses)
    capsys.readouterr()
    assert run(["target", str(log), "--out", str(tmp_path / "t.toml")]) == 1
    err = capsys.readouterr().err.strip()
    assert "no target above the seabed" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "t.toml").exists() and not (tmp_path / "t.png").exists()


def test_process_detect_target(tmp_path, capsys):
    log = tmp_path / "tiny.mcap"
    shutil.copy(TINY, log)
    args = ["process", str(log), "-p", str(CI), "--no-rerun", "--no-mcap"]
    assert run([*args, "--out", str(tmp_path / "a")]) == 1
    err = capsys.readouterr().err
    assert "hfrecon target" in err and "--detect-target" in err
    assert run([*args, "--out", str(tmp_path / "b"), "--detect-target"]) == 0
    assert "detected in the log's points" in capsys.readouterr().out.replace("\n", " ")
    summary = json.loads((tmp_path / "b" / "tiny.summary.json").read_text())
    detected = summary["target"]["detected"]
    assert summary["target"]["file"] is None
    # the prior's likelihood of both headings, scored on the points the run's gate scores
    note = detected["nose_tail_note"]
    assert "scores (detected, turned)" in note and "gate weights" in note
    scores = note.split("scores (detected, turned) ")[1]
    s_det, s_turned = float(scores.split(",")[0]), float(scores.split(",")[1].split()[0])
    taper = float(note.split("; taper ")[1].split(";")[0].split()[0])
    # resolved only when the likelihood's gain and the taper both clear their margins and agree
    # (taper > 0: the nose as detected); on tiny the likelihood alone "resolved" it 174 deg off
    agree = (taper > 0) == (s_det > s_turned)
    clear = abs(s_det - s_turned) >= 0.2 and abs(taper) >= 0.05 and "left out" not in note
    assert detected["nose_tail"] == ("resolved" if clear and agree else "ambiguous")
    assert summary["config"]["target"]["center"] == detected["center"]
    assert set(detected["confidence"]) >= {"seabed", "cluster", "symmetry"}
