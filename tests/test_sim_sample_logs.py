"""The committed sample logs: sizes, and hfrecon's reader gives back their logged poses."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from hfrecon.config import load_config
from hfrecon.geometry import TargetFrame
from hfrecon.truth import Truth

LOGS = Path(__file__).resolve().parents[1] / "sample_logs"
NAMES = ("side_pass", "orbit", "tiny")


def test_sample_logs_complete_and_small():
    sizes = 0
    for name in NAMES:
        for suffix in (".mcap", ".truth.npz", ".target.toml", ".png"):
            path = LOGS / f"{name}{suffix}"
            assert path.is_file(), path
            sizes += path.stat().st_size
    assert sizes <= 15 * 2**20
    assert (LOGS / "tiny.mcap").stat().st_size < 2**20


def test_tiny_log_reads_back_with_logged_poses():
    from hfrecon.io.mcap_source import open_frames
    from hfrecon.sim.picture import read_clouds

    truth = Truth.load(LOGS / "tiny.truth.npz").arrays()
    frames = list(open_frames(LOGS / "tiny.mcap"))
    assert len(frames) == len(truth["stamps_ns"]) == 31
    clouds = read_clouds(LOGS / "tiny.mcap")
    for k, f in enumerate(frames):
        assert f.stamp_ns == truth["stamps_ns"][k]
        expected = truth["T_world_base_logged"][k] @ truth["T_base_sensor"]
        np.testing.assert_allclose(f.T_world_sensor, expected, atol=1e-9)
        np.testing.assert_array_equal(f.points, clouds[k][1])
    cfg = load_config([LOGS / "tiny.target.toml"])
    target = TargetFrame.from_pose(cfg.target.center, cfg.target.rpy_deg, cfg.target.size)
    np.testing.assert_allclose(target.T_world_target, truth["T_world_target"], atol=1e-6)
    # a good share of the returns of a side pass lands on the target
    pts = np.concatenate([f.points_world() for f in frames])
    assert target.inside(pts, margin=0.3).mean() > 0.2
    meta = json.loads(str(truth["meta"]))
    assert "GPL-2.0-or-later" in meta["attribution"] and "DR400" in meta["attribution"]


@pytest.mark.parametrize("name", NAMES)
def test_truth_matches_preset(name):
    truth = Truth.load(LOGS / f"{name}.truth.npz").arrays()
    cfg = load_config([LOGS / f"{name}.target.toml"])
    assert cfg.target.size is not None
    np.testing.assert_allclose(cfg.target.size, truth["target_size"], atol=1e-5)
    target = TargetFrame(truth["T_world_target"], truth["target_size"])
    assert target.inside(truth["surface_points"].astype(float), margin=1e-4).all()
    assert 0.3 < truth["seen"].mean() < 1.0
