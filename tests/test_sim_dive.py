"""Simulated dives end to end: MCAP layout, truth file, determinism, the CLI, trajectories."""

from __future__ import annotations

import json
from typing import Any

import numpy as np
import pytest
from scipy.spatial import KDTree

from hfrecon.cli import run
from hfrecon.config import load_config
from hfrecon.geometry import TargetFrame
from hfrecon.sim import SimParams, simulate_dive
from hfrecon.sim.dive import drift, sonar_mount
from hfrecon.sim.picture import read_clouds
from hfrecon.sim.trajectory import follow_path, lawnmower_path, orbit_path
from hfrecon.truth import Truth
from hfrecon.types import Mesh

TRUTH_KEYS = {
    "target_vertices", "target_faces", "seabed_vertices", "seabed_faces", "surface_points",
    "surface_normals", "seen", "seen_radius", "T_world_target", "target_size", "stamps_ns",
    "T_world_base_true", "T_world_base_logged", "meta",
}  # fmt: skip


def box_mesh(size=(4.0, 2.0, 1.5)) -> Mesh:
    import trimesh

    b = trimesh.creation.box(extents=size)
    return Mesh(np.asarray(b.vertices, float), np.asarray(b.faces, np.int64))


SMALL = dict(
    length=4.0,
    beams=32,
    elevation_samples=4,
    duration=2.0,
    pose_rate=10.0,
    seabed_size=40.0,
    seabed_resolution=2.0,
    standoff=4.0,
    altitude=2.0,
    surface_density=30.0,
)


def dive(tmp_path, name="d", **kw):
    params = SimParams(**{**SMALL, **kw})
    return simulate_dive(box_mesh(), params, tmp_path / f"{name}.mcap"), params


def mcap_messages(path):
    from mcap.reader import make_reader

    with open(path, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        assert summary is not None
        msgs = [(ch.topic, m.log_time, sc and sc.name) for sc, ch, m in reader.iter_messages()]
    return summary, msgs


def test_log_layout_like_a_vehicle(tmp_path):
    s, p = dive(tmp_path)
    assert s.frames == 11 and s.duration_s == pytest.approx(2.0)
    summary, msgs = mcap_messages(s.mcap)
    topics = {ch.topic: ch for ch in summary.channels.values()}
    schemas = {ch.topic: summary.schemas[ch.schema_id].name for ch in topics.values()}
    assert schemas == {
        "/sonar/points": "sensor_msgs/msg/PointCloud2",
        "/tf": "tf2_msgs/msg/TFMessage",
        "/tf_static": "tf2_msgs/msg/TFMessage",
        "/odom": "nav_msgs/msg/Odometry",
    }
    assert "durability: 1" in topics["/tf_static"].metadata["offered_qos_profiles"]
    assert all(c.compression == "zstd" for c in summary.chunk_indexes)
    count = lambda t: sum(1 for m in msgs if m[0] == t)  # noqa: E731
    assert (count("/sonar/points"), count("/tf"), count("/odom"), count("/tf_static")) == (
        11,
        21,
        21,
        1,
    )
    times = [m[1] for m in msgs]
    assert times == sorted(times)
    # header stamp == log time, frames and fields as a driver writes them
    from mcap.reader import make_reader
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    with open(s.mcap, "rb") as fh:
        for _, ch, m in make_reader(fh).iter_messages():
            msg = ts.deserialize_cdr(m.data, summary.schemas[ch.schema_id].name)
            if ch.topic == "/sonar/points":
                assert msg.header.frame_id == "sonar_link"
                assert [f.name for f in msg.fields] == ["x", "y", "z", "intensity"]
                assert [f.datatype for f in msg.fields] == [7] * 4
                assert msg.point_step == 16 and msg.row_step == 16 * msg.width
                hdr = msg.header.stamp
            elif ch.topic in ("/tf", "/tf_static"):
                (tf,) = msg.transforms
                hdr = tf.header.stamp
                parent = "map" if ch.topic == "/tf" else "base_link"
                child = "base_link" if ch.topic == "/tf" else "sonar_link"
                assert (tf.header.frame_id, tf.child_frame_id) == (parent, child)
            else:
                assert (msg.header.frame_id, msg.child_frame_id) == ("map", "base_link")
                hdr = msg.header.stamp
            assert hdr.sec * 10**9 + hdr.nanosec == m.log_time


def test_truth_file_contract(tmp_path):
    s, p = dive(tmp_path)
    t = Truth.load(s.truth).arrays()
    assert TRUTH_KEYS <= set(t)
    K = s.frames
    assert t["stamps_ns"].shape == (K,) and t["T_world_base_true"].shape == (K, 4, 4)
    assert t["T_world_base_logged"].shape == (K, 4, 4)
    M = len(t["surface_points"])
    assert t["surface_normals"].shape == (M, 3) and t["seen"].shape == (M,)
    assert M == round(30.0 * 2 * (4 * 2 + 4 * 1.5 + 2 * 1.5))  # area-weighted density
    np.testing.assert_allclose(t["target_size"], [4.0, 2.0, 1.5])
    # the target rests on the seabed (its lowest point at ground level, no burial)
    ground = t["seabed_vertices"][np.argmin(np.linalg.norm(t["seabed_vertices"][:, :2], axis=1))]
    assert t["target_vertices"][:, 2].min() == pytest.approx(ground[2], abs=0.2)
    target = TargetFrame(t["T_world_target"], t["target_size"])
    assert target.inside(t["target_vertices"], margin=1e-9).all()
    assert 0 < t["seen"].mean() < 1
    meta = json.loads(str(t["meta"]))
    assert meta["seed"] == 0 and meta["params"]["beams"] == 32
    # the stamps are those of the clouds in the log
    np.testing.assert_array_equal([c[0] for c in read_clouds(s.mcap)], t["stamps_ns"])


def test_seen_flags_match_logged_hits(tmp_path):
    # no noise, no outliers, no drift: the logged points are the noise-free hits
    zero: dict[str, Any] = dict(
        range_noise=0, azimuth_noise_deg=0, elevation_noise_deg=0, outlier_rate=0
    )
    s, _ = dive(tmp_path, drift_xy=0, drift_z=0, drift_yaw_deg=0, **zero)
    t = Truth.load(s.truth).arrays()
    T_bs = t["T_base_sensor"]
    hits = []
    for k, (_, p) in enumerate(read_clouds(s.mcap)):
        T = t["T_world_base_true"][k] @ T_bs
        hits.append(p @ T[:3, :3].T + T[:3, 3])
    hits = np.concatenate(hits)
    target = TargetFrame(t["T_world_target"], t["target_size"])
    on_target = target.inside(hits, margin=1e-4) & (
        hits[:, 2] > t["target_vertices"][:, 2].min() + 1e-3
    )
    d, _ = KDTree(hits[on_target]).query(t["surface_points"].astype(float))
    r = float(t["seen_radius"])
    clear = np.abs(d - r) > 1e-4  # float32 rounding of the logged points
    np.testing.assert_array_equal(t["seen"][clear], (d <= r)[clear])
    assert t["seen"].sum() > 20


def test_same_seed_same_bytes(tmp_path):
    a, _ = dive(tmp_path, "a", seed=3)
    b, _ = dive(tmp_path, "b", seed=3)
    c, _ = dive(tmp_path, "c", seed=4)
    assert a.mcap.read_bytes() == b.mcap.read_bytes()
    assert a.mcap.read_bytes() != c.mcap.read_bytes()
    ta, tb = Truth.load(a.truth).arrays(), Truth.load(b.truth).arrays()
    for key in TRUTH_KEYS - {"meta"}:
        np.testing.assert_array_equal(ta[key], tb[key])
    assert a.target_toml.read_text() == b.target_toml.read_text()


def test_drift_is_a_random_walk_from_the_true_pose(tmp_path):
    s, p = dive(tmp_path, duration=4.0, drift_xy=0.5, drift_yaw_deg=2.0)
    t = Truth.load(s.truth).arrays()
    np.testing.assert_array_equal(t["T_world_base_logged"][0], t["T_world_base_true"][0])
    err = np.linalg.norm(
        t["T_world_base_logged"][:, :3, 3] - t["T_world_base_true"][:, :3, 3], axis=1
    )
    assert err[-1] > 0.05 and err.max() < 5 * 0.5 * np.sqrt(4.0) * np.sqrt(2)
    still = drift(
        follow_path(orbit_path(5.0), z=1, speed=1, rate=10, start_ns=0, duration=3),
        SimParams(drift_xy=0, drift_z=0, drift_yaw_deg=0),
        np.random.default_rng(0),
    )
    assert np.isfinite(still).all()


def test_trajectories():
    orbit = follow_path(orbit_path(7.0), z=3.0, speed=1.0, rate=5.0, start_ns=10)
    xyz = orbit.T_world_base[:, :3, 3]
    np.testing.assert_allclose(np.linalg.norm(xyz[:, :2], axis=1), 7.0, rtol=1e-3)
    np.testing.assert_allclose(xyz[:, 2], 3.0)
    assert orbit.duration_s == pytest.approx(2 * np.pi * 7.0, abs=0.2)
    # heading along the direction of travel
    fwd = orbit.T_world_base[:-1, :3, 0]
    step = np.diff(xyz, axis=0)
    cosang = np.einsum("ij,ij->i", fwd, step) / np.linalg.norm(step, axis=1)
    assert cosang.min() > 0.99
    mower = lawnmower_path(20.0, 3, 6.0, 4.0)
    assert mower[0].tolist() == [-10.0, -4.0] and mower[-1].tolist() == [10.0, 8.0]
    T_bs = sonar_mount(SimParams(trajectory="orbit", sonar_tilt_deg=20))
    # the orbit is counter-clockwise, so the sonar looks left (+y of base_link), 20 deg down
    np.testing.assert_allclose(
        T_bs[:3, 0], [0, np.cos(np.radians(20)), -np.sin(np.radians(20))], atol=1e-12
    )


def test_cli_writes_three_files_and_refuses_to_overwrite(tmp_path, capsys):
    import trimesh

    mesh = tmp_path / "box.ply"
    trimesh.creation.box(extents=(4, 2, 1.5)).export(mesh)
    out = tmp_path / "dives" / "x.mcap"
    args = ["simulate", str(mesh), "--out", str(out), "--length", "4", "--beams", "16",
            "--elevation-samples", "2", "--duration", "1", "--seabed-size", "30",
            "--trajectory", "orbit", "--radius", "6",
            "--sonar-offset", "0.5", "0", "-0.1"]  # fmt: skip
    assert run(args) == 0
    files = sorted(f.name for f in out.parent.iterdir())
    assert files == ["x.mcap", "x.target.toml", "x.truth.npz"]
    t = Truth.load(out.with_name("x.truth.npz")).arrays()
    cfg = load_config([out.with_name("x.target.toml")])
    assert cfg.target.center is not None and cfg.target.size is not None
    np.testing.assert_allclose(cfg.target.center, t["T_world_target"][:3, 3], atol=1e-6)
    np.testing.assert_allclose(cfg.target.size, t["target_size"], atol=1e-6)
    np.testing.assert_allclose(t["T_base_sensor"][:3, 3], [0.5, 0, -0.1])
    meta = json.loads(str(t["meta"]))
    assert "--trajectory orbit" in meta["command"] and "--radius 6" in meta["command"]
    before = out.read_bytes()
    capsys.readouterr()
    assert run(args) == 1
    assert "--force" in capsys.readouterr().err
    assert out.read_bytes() == before
    assert run(args + ["--force", "--seed", "1"]) == 0
    assert out.read_bytes() != before
    assert not [f for f in out.parent.iterdir() if f.name.startswith(".")]  # no temp files left
    assert run(args + ["--force", "--pose-rate", "7"]) == 1
    assert run(["simulate", str(tmp_path / "missing.ply"), "--out", str(out)]) == 1


def test_tilted_buried_wreck(tmp_path):
    s, _ = dive(
        tmp_path, target_roll_deg=20.0, target_pitch_deg=-5.0, burial=0.3, seabed_roughness=0
    )
    t = Truth.load(s.truth).arrays()
    assert t["target_vertices"][:, 2].min() == pytest.approx(-0.3)
    cfg = load_config([s.target_toml])
    assert cfg.target.rpy_deg == (20.0, -5.0, 0.0)
    target = TargetFrame.from_pose(cfg.target.center, cfg.target.rpy_deg, cfg.target.size)
    assert target.inside(t["target_vertices"], margin=1e-6).all()
