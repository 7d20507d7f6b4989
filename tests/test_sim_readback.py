"""hfrecon's own frame source reads simulated dives back: the logged poses and the points."""

from __future__ import annotations

import numpy as np
import pytest

from hfrecon.sim import SimParams, simulate_dive
from hfrecon.sim.picture import read_clouds
from hfrecon.truth import Truth
from hfrecon.types import Mesh

mcap_source = pytest.importorskip("hfrecon.io.mcap_source")


def test_open_frames_reads_logged_poses_and_points(tmp_path):
    import trimesh

    b = trimesh.creation.box(extents=(4.0, 2.0, 1.5))
    params = SimParams(
        length=4.0, beams=24, elevation_samples=3, duration=3.0, seabed_size=30.0,
        seabed_resolution=2.0, standoff=4.0, altitude=2.0, drift_xy=0.2, drift_yaw_deg=1.0,
    )  # fmt: skip
    s = simulate_dive(
        Mesh(np.asarray(b.vertices), np.asarray(b.faces)), params, tmp_path / "d.mcap"
    )
    truth = Truth.load(s.truth).arrays()
    src = mcap_source.open_frames(s.mcap)
    frames = list(src)
    assert len(frames) == s.frames == len(truth["stamps_ns"])
    assert src.stats.frames == s.frames and src.stats.skipped_no_pose == 0
    assert src.start_ns == truth["stamps_ns"][0]
    np.testing.assert_array_equal([f.stamp_ns for f in frames], truth["stamps_ns"])
    clouds = read_clouds(s.mcap)
    for k, f in enumerate(frames):
        logged = truth["T_world_base_logged"][k] @ truth["T_base_sensor"]
        np.testing.assert_allclose(f.T_world_sensor, logged, atol=1e-9)
        np.testing.assert_array_equal(f.points, clouds[k][1])
    # /odom carries the same navigation solution as /tf
    via_odom = list(mcap_source.open_frames(s.mcap, pose_topic="/odom"))
    for f, g in zip(frames, via_odom, strict=True):
        np.testing.assert_allclose(g.T_world_sensor, f.T_world_sensor, atol=1e-9)
    # the logged poses really differ from the true ones (drift), and the reader follows the log
    true_last = truth["T_world_base_true"][-1] @ truth["T_base_sensor"]
    assert np.linalg.norm(frames[-1].T_world_sensor[:3, 3] - true_last[:3, 3]) > 1e-3
