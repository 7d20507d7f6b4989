"""The MCAP frame source: ROS 2 and Foxglove logs, source detection, bad input."""

from __future__ import annotations

import numpy as np
import pytest
from mcap_factory import Ros2LogWriter, write_foxglove_log, write_ros2_log
from scipy.spatial.transform import Rotation, Slerp

from hfrecon.config import InputConfig
from hfrecon.errors import AmbiguousSourceError, InputError
from hfrecon.geometry import make_T
from hfrecon.io.mcap_source import FrameSource, open_frames

S = 1_000_000_000
T0 = 1_700_000_000 * S  # a realistic epoch stamp: exercises int64 nanoseconds


def pose(k: float) -> np.ndarray:
    """T_map_base_link along a curved path, exact at float precision."""
    R = Rotation.from_euler("xyz", [5 * k, -3 * k, 20 * k], degrees=True).as_matrix()
    return make_T(R, [2.0 * k, np.sin(k), -10.0 + 0.1 * k])


T_BS = make_T(Rotation.from_euler("y", 30, degrees=True).as_matrix(), [0.5, 0.0, -0.2])


def cloud(seed: int, n: int = 40) -> np.ndarray:
    """Points exactly representable in float32."""
    return (np.random.default_rng(seed).normal(size=(n, 3)) * 5).astype(np.float32).astype(float)


def expected_T(t_s: float, poses_s: list[float]) -> np.ndarray:
    """Reference pose of the sensor: scipy Slerp + lerp between the bracketing samples."""
    i = int(np.searchsorted(poses_s, t_s))
    if poses_s[i] == t_s:
        return pose(t_s) @ T_BS
    a, b = poses_s[i - 1], poses_s[i]
    u = (t_s - a) / (b - a)
    Ta, Tb = pose(a), pose(b)
    R = Slerp([0, 1], Rotation.from_matrix(np.stack([Ta[:3, :3], Tb[:3, :3]])))(u).as_matrix()
    return make_T(R, (1 - u) * Ta[:3, 3] + u * Tb[:3, 3]) @ T_BS


POSES_S = [0.2 * k for k in range(16)]  # 0 .. 3 s at 5 Hz
CLOUDS_S = [0.5, 0.77, 1.0, 1.9, 2.55]


def dive(path, pose_source="tf+odom", **kw):
    clouds = [(T0 + int(round(t * S)), cloud(i)) for i, t in enumerate(CLOUDS_S)]
    poses = [(T0 + int(round(t * S)), pose(t)) for t in POSES_S]
    return write_ros2_log(path, clouds, poses, T_base_sensor=T_BS, pose_source=pose_source, **kw)


def check_frames(frames, atol=1e-9):
    assert [f.stamp_ns for f in frames] == [T0 + int(round(t * S)) for t in CLOUDS_S]
    for i, (f, t) in enumerate(zip(frames, CLOUDS_S, strict=True)):
        np.testing.assert_array_equal(f.points, cloud(i))
        assert f.points.dtype == np.float64
        np.testing.assert_allclose(f.T_world_sensor, expected_T(t, POSES_S), atol=atol)


# ---- layouts and schemas ----


@pytest.mark.parametrize("pose_source", ["tf+odom", "tf", "odom", "pose"])
def test_ros2_pose_sources(tmp_path, pose_source):
    src = open_frames(dive(tmp_path / "d.mcap", pose_source))
    frames = list(src)
    check_frames(frames)
    assert src.fixed_frame == "map" and src.sensor_frame == "sonar_link"
    assert src.stats.frames == 5 and src.stats.warnings == []
    assert src.choice.pose_mode == ("tf" if "tf" in pose_source else "topic")


def test_simulator_layout_prefers_tf_and_reports_why(tmp_path):
    src = open_frames(dive(tmp_path / "d.mcap", "tf+odom"))
    assert src.choice.points_topic == "/sonar/points"
    assert src.choice.pose_mode == "tf" and "/odom" in src.choice.why


@pytest.mark.parametrize("layout", ["xyzi", "pcl_xyzi", "xyz64", "shuffled"])
def test_cloud_layouts_through_the_source(tmp_path, layout):
    check_frames(list(open_frames(dive(tmp_path / "d.mcap", "tf", layout=layout))))


def test_known_span_before_iteration(tmp_path):
    src = open_frames(dive(tmp_path / "d.mcap"))
    assert src.start_ns == T0 and src.end_ns == T0 + int(round(3.0 * S))
    assert src.duration_s == pytest.approx(3.0)


def test_from_config(tmp_path):
    cfg = InputConfig(fixed_frame="map", max_pose_gap_s=0.5)
    src = FrameSource.from_config(dive(tmp_path / "d.mcap"), cfg)
    check_frames(list(src))


@pytest.mark.parametrize("pose_source", ["tf", "pose"])
def test_foxglove_logs(tmp_path, pose_source):
    clouds = [(T0 + int(round(t * S)), cloud(i)) for i, t in enumerate(CLOUDS_S)]
    poses = [(T0 + int(round(t * S)), pose(t)) for t in POSES_S]
    path = write_foxglove_log(
        tmp_path / "f.mcap", clouds, poses, T_base_sensor=T_BS, pose_source=pose_source
    )
    src = open_frames(path)
    check_frames(list(src))
    assert src.fixed_frame == "map"


def test_foxglove_cloud_pose_is_applied(tmp_path):
    T_c = make_T(Rotation.from_euler("z", 90, degrees=True).as_matrix(), [1.0, 2.0, 3.0])
    clouds = [(T0 + S, cloud(0))]
    poses = [(T0, pose(0)), (T0 + 2 * S, pose(2))]
    path = write_foxglove_log(tmp_path / "f.mcap", clouds, poses, cloud_pose=T_c)
    (frame,) = list(open_frames(path, max_pose_gap_s=3))
    np.testing.assert_allclose(frame.points, cloud(0) @ T_c[:3, :3].T + T_c[:3, 3], atol=1e-12)


def test_chain_map_odom_base_sonar_at_different_rates(tmp_path):
    path = tmp_path / "chain.mcap"
    T_mo = lambda k: make_T(Rotation.from_euler("z", 2 * k, degrees=True).as_matrix(), [k, 0, 0])  # noqa: E731
    with Ros2LogWriter(path) as w:
        w.write_tf(T0, [("base_link", "sonar_link", T_BS)], static=True)
        for k in range(11):  # map->odom at 1 Hz, odom->base_link at 5 Hz
            t = T0 + k * S
            w.write_tf(t, [("map", "odom", T_mo(k))])
            for j in range(5):
                ts = t + j * S // 5
                w.write_tf(ts, [("odom", "base_link", pose((ts - T0) / S))])
                if k < 10 and j == 2:
                    w.write_cloud("/sonar/points", ts + 1, cloud(k), log_time_ns=ts + 2)
    src = open_frames(path, max_pose_gap_s=1.5)
    frames = list(src)
    assert len(frames) == 10 and src.fixed_frame == "map"
    for f in (frames[0], frames[3], frames[9]):
        t_s = (f.stamp_ns - T0) / S
        k = int(t_s)
        u = t_s - k
        rots = Rotation.from_matrix(np.stack([T_mo(k)[:3, :3], T_mo(k + 1)[:3, :3]]))
        T_mo_t = make_T(Slerp([0, 1], rots)(u).as_matrix(), [k + u, 0, 0])
        T_ob_s = expected_T(t_s, [0.2 * j for j in range(51)])  # odom->base->sonar
        np.testing.assert_allclose(f.T_world_sensor, T_mo_t @ T_ob_s, atol=1e-9)
    odom = list(open_frames(path, fixed_frame="odom", max_pose_gap_s=1.5))
    t_s = (odom[3].stamp_ns - T0) / S
    np.testing.assert_allclose(
        odom[3].T_world_sensor, expected_T(t_s, [0.2 * j for j in range(51)]), atol=1e-9
    )


# ---- choosing sources ----


def two_cloud_topics(path):
    with Ros2LogWriter(path) as w:
        w.write_tf(T0, [("map", "sonar_link", np.eye(4))], static=True)
        w.write_cloud("/sonar/points", T0, cloud(0))
        w.write_cloud("/lidar/points", T0, cloud(1), frame_id="lidar")
    return path


def test_several_cloud_topics_are_ambiguous_and_listed(tmp_path):
    path = two_cloud_topics(tmp_path / "two.mcap")
    with pytest.raises(AmbiguousSourceError, match="/lidar/points.*/sonar/points.*--points-topic"):
        open_frames(path)
    (frame,) = list(open_frames(path, points_topic="/sonar/points"))
    np.testing.assert_array_equal(frame.points, cloud(0))
    with pytest.raises(InputError, match="not a point-cloud topic"):
        open_frames(path, points_topic="/nope")


def test_several_pose_topics_without_tf_are_ambiguous(tmp_path):
    path = tmp_path / "p.mcap"
    with Ros2LogWriter(path) as w:
        for k in range(3):
            w.write_pose("/pose_a", T0 + k * S, "map", pose(k))
            w.write_odometry("/odom", T0 + k * S, "map", "sonar_link", pose(k))
        w.write_cloud("/sonar/points", T0 + S, cloud(0))
    with pytest.raises(AmbiguousSourceError, match="/odom.*/pose_a.*--pose-topic"):
        open_frames(path)
    (frame,) = list(open_frames(path, pose_topic="/odom"))
    np.testing.assert_allclose(frame.T_world_sensor, pose(1), atol=1e-12)


def test_static_only_tf_poses_a_fixed_sensor(tmp_path):
    path = two_cloud_topics(tmp_path / "two.mcap")
    (frame,) = list(open_frames(path, points_topic="/sonar/points"))
    np.testing.assert_array_equal(frame.T_world_sensor, np.eye(4))


# ---- bad input ----


def test_not_an_mcap_file(tmp_path):
    bad = tmp_path / "x.mcap"
    bad.write_text("hello, not a log\n")
    with pytest.raises(InputError, match="not an MCAP file"):
        open_frames(bad)
    with pytest.raises(InputError, match="no such file"):
        open_frames(tmp_path / "missing.mcap")
    (tmp_path / "empty.mcap").write_bytes(b"")
    with pytest.raises(InputError, match="not an MCAP file"):
        open_frames(tmp_path / "empty.mcap")


def test_truncated_file_reads_the_intact_part_and_says_where(tmp_path):
    path = dive(tmp_path / "d.mcap", "tf", chunk_size=2000)
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    src = open_frames(cut)
    frames = list(src)
    assert 0 < len(frames) < 5
    check_frames_prefix = [T0 + int(round(t * S)) for t in CLOUDS_S][: len(frames)]
    assert [f.stamp_ns for f in frames] == check_frames_prefix
    assert src.stats.truncated and "stopped at byte" in src.stats.truncated
    assert any("stopped at byte" in w for w in src.stats.warnings)
    (tmp_path / "head.mcap").write_bytes(data[:30])
    with pytest.raises(InputError, match="no readable messages"):
        open_frames(tmp_path / "head.mcap")


def test_no_point_clouds_or_no_poses(tmp_path):
    path = tmp_path / "nocloud.mcap"
    with Ros2LogWriter(path) as w:
        w.write_tf(T0, [("map", "base_link", np.eye(4))])
    with pytest.raises(InputError, match="no point-cloud topic"):
        open_frames(path)
    path = tmp_path / "nopose.mcap"
    with Ros2LogWriter(path) as w:
        w.write_cloud("/sonar/points", T0, cloud(0))
    with pytest.raises(InputError, match="no poses"):
        open_frames(path)


def test_unknown_encoding_of_the_cloud_topic(tmp_path):
    path = tmp_path / "json.mcap"
    with Ros2LogWriter(path) as w:
        w.write_tf(T0, [("map", "sonar_link", np.eye(4))], static=True)
        w.write_raw(
            "/sonar/points",
            "sensor_msgs/msg/PointCloud2",
            b"{}",
            T0,
            message_encoding="json",
            schema_encoding="jsonschema",
            schema_data=b"{}",
        )
    with pytest.raises(InputError, match="message encoding 'json'"):
        open_frames(path)


def test_ros1_messages_in_an_mcap_are_read(tmp_path):
    """`mcap convert` of a ROS 1 bag keeps the ros1 encoding: deserialised by rosbags."""
    from bag_factory import _Msgs

    m = _Msgs("ros1")
    path = tmp_path / "ros1.mcap"
    kw = {"message_encoding": "ros1", "schema_encoding": "ros1msg", "schema_data": b"x"}
    with Ros2LogWriter(path) as w:
        tf = m.tf(T0, "map", "sonar_link", T_BS)
        data = m.serialise(tf, "tf2_msgs/msg/TFMessage")
        w.write_raw("/tf_static", "tf2_msgs/TFMessage", data, T0, **kw)
        for i, t in enumerate(CLOUDS_S):
            stamp = T0 + int(round(t * S))
            data = m.serialise(m.cloud(stamp, cloud(i)), "sensor_msgs/msg/PointCloud2")
            w.write_raw("/points", "sensor_msgs/PointCloud2", data, stamp, **kw)
        w.write_raw("/points", "sensor_msgs/PointCloud2", b"\0" * 8, T0 + 9 * S, **kw)
    src = open_frames(path)
    frames = list(src)
    assert [f.stamp_ns for f in frames] == [T0 + int(round(t * S)) for t in CLOUDS_S]
    for i, f in enumerate(frames):
        np.testing.assert_array_equal(f.points, cloud(i))
        np.testing.assert_allclose(f.T_world_sensor, T_BS, atol=1e-12)
    assert src.stats.malformed_messages == 1  # the 8 zero bytes: one counted message


def per_message_log(path):
    """Clouds with NaNs, an empty one, a duplicate stamp, a reordered one, a late one, one
    before the poses and one in a gap of the poses, and a malformed message."""
    pts = cloud(0)
    nan = pts.copy()
    nan[[1, 4], 0] = np.nan
    nan[7, 2] = np.inf
    at = T0 + 5 * S // 2  # log time of the middle batch: poses up to 2.5 s have arrived
    with Ros2LogWriter(path) as w:
        w.write_tf(T0, [("base_link", "sonar_link", T_BS)], static=True)
        w.write_cloud("/sonar/points", T0 - S, pts, log_time_ns=T0)  # before the poses
        for k in range(6):
            w.write_tf(T0 + k * S // 2, [("map", "base_link", pose(k / 2))])
        w.write_cloud("/sonar/points", T0 + S, nan, log_time_ns=at)
        w.write_cloud("/sonar/points", T0 + S, pts, log_time_ns=at)  # duplicate
        w.write_cloud("/sonar/points", T0 + 2 * S, np.full((5, 3), np.nan), log_time_ns=at)
        w.write_cloud("/sonar/points", T0 + 3 * S, np.empty((0, 3)), log_time_ns=at)
        w.write_cloud("/sonar/points", T0 + 4 * S, pts, log_time_ns=at)
        w.write_cloud("/sonar/points", T0 + 3 * S + 1, pts, log_time_ns=at)  # reordered
        for k in range(6, 11):
            w.write_tf(T0 + k * S // 2, [("map", "base_link", pose(k / 2))])
        w.write_cloud("/sonar/points", T0 + 9 * S, pts, log_time_ns=T0 + 9 * S)  # in a gap
        w.write_raw("/sonar/points", "sensor_msgs/msg/PointCloud2", b"\0\1\0\0\1", T0 + 9 * S)
        w.write_tf(T0 + 10 * S, [("map", "base_link", pose(10))])
        w.write_cloud("/sonar/points", T0 + 3 * S - 1, pts, log_time_ns=T0 + 10 * S)  # too late


def test_per_message_problems_are_counted_not_fatal(tmp_path):
    path = tmp_path / "bad.mcap"
    per_message_log(path)
    src = open_frames(path, max_pose_gap_s=0.6)
    frames = list(src)
    st = src.stats
    assert [f.stamp_ns - T0 for f in frames] == [S, 3 * S + 1, 4 * S]
    np.testing.assert_array_equal(frames[0].points, np.delete(cloud(0), [1, 4, 7], axis=0))
    assert st.nonfinite_points == 3 + 5 and st.nonfinite_clouds == 2
    assert st.empty_clouds == 2  # the empty cloud and the all-NaN one
    assert st.duplicate_stamps == 1
    assert st.out_of_order_stamps == 2 and st.dropped_late == 1
    assert st.skipped_no_pose == 2  # before the first pose, and inside the 5 s .. 10 s gap
    assert st.malformed_messages == 1
    assert st.frames == 3 and st.clouds == 9
    assert len(st.warnings) == 7 and all("\n" not in w for w in st.warnings)
    before = list(st.warnings)
    st.summarise()
    assert st.warnings == before  # summing up again changes nothing


def test_a_pass_cut_short_can_still_sum_up(tmp_path):
    """--max-frames leaves the source before its end: summarise() gives the warnings so far."""
    path = dive(tmp_path / "d.mcap", "tf", chunk_size=1500, compression="none")
    data = bytearray(path.read_bytes())
    data[len(data) // 4] ^= 0x10  # an early chunk fails its CRC
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    src = open_frames(bad)
    for _ in zip(range(1), src, strict=False):
        pass
    src.stats.summarise()
    assert src.stats.bad_chunks == 1
    assert any("damaged MCAP chunk" in w for w in src.stats.warnings)


def test_clouds_that_can_never_be_posed_are_an_input_error(tmp_path):
    path = tmp_path / "unposed.mcap"
    with Ros2LogWriter(path) as w:
        for k in range(3):
            w.write_tf(T0 + k * S, [("map", "base_link", pose(k))])
            w.write_cloud("/sonar/points", T0 + k * S, cloud(k), frame_id="camera")
    with pytest.raises(InputError, match="'camera' has no transform.*map->base_link"):
        list(open_frames(path))


def test_memory_is_bounded_on_a_long_log(tmp_path):
    path = tmp_path / "long.mcap"
    with Ros2LogWriter(path) as w:
        w.write_tf(T0, [("base_link", "sonar_link", T_BS)], static=True)
        for k in range(3000):  # 100 Hz poses for 30 s, a cloud every second
            t = T0 + k * S // 100
            w.write_tf(t, [("map", "base_link", pose(k / 100))])
            if k % 100 == 50:
                w.write_cloud("/sonar/points", t, cloud(k, n=3))
    src = open_frames(path)
    peak = 0
    for _ in src:
        peak = max(peak, src._buf.num_samples())
    assert src.stats.frames == 30
    assert peak < 250  # ~1 s of history, not 3000 samples


def test_damaged_middle_of_an_indexed_file_is_no_traceback(tmp_path):
    path = dive(tmp_path / "d.mcap", "tf", chunk_size=1500, compression="none")
    data = bytearray(path.read_bytes())
    mid = len(data) // 3
    data[mid : mid + 64] = b"\xff" * 64  # garbage over a record header inside a chunk
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    src = open_frames(bad)
    frames = list(src)
    assert len(frames) < 5
    st = src.stats
    assert st.bad_chunks == 1 and "CRC" in (st.bad_chunk_reason or "")  # skipped, not misread
    assert any("1 damaged MCAP chunk(s) skipped" in w for w in st.warnings)
    assert all("\n" not in w for w in st.warnings)


def test_pose_topic_and_fixed_frame_flags(tmp_path):
    path = dive(tmp_path / "d.mcap", "tf+odom")
    assert open_frames(path, pose_topic="/tf").choice.pose_mode == "tf"
    via_odom = open_frames(path, pose_topic="/odom")
    assert via_odom.choice.pose_mode == "topic" and via_odom.choice.pose_topic == "/odom"
    check_frames(list(via_odom))
    with pytest.raises(InputError, match="--pose-topic /nope.*candidates: /odom"):
        open_frames(path, pose_topic="/nope")
    with pytest.raises(InputError, match="no transform to 'world'|no transform to world"):
        list(open_frames(path, fixed_frame="world"))
    base = list(open_frames(path, fixed_frame="base_link"))
    np.testing.assert_allclose(base[0].T_world_sensor, T_BS, atol=1e-12)
