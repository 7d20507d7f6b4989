"""`hfrecon info`: topics, detected sources, TF tree; bad input is one line and exit 1."""

from __future__ import annotations

import numpy as np
from mcap_factory import Ros2LogWriter, write_foxglove_log, write_ros2_log

from hfrecon.cli import run

S = 1_000_000_000


def small_dive(path, pose_source="tf+odom"):
    clouds = [(k * S // 2 + S // 4, np.ones((3, 3)) * k) for k in range(4)]
    poses = [(k * S // 4, np.eye(4)) for k in range(10)]
    return write_ros2_log(path, clouds, poses, pose_source=pose_source)


def test_info_lists_topics_sources_and_tf_tree(tmp_path, capsys):
    path = small_dive(tmp_path / "dive.mcap")
    assert run(["info", str(path)]) == 0
    out = capsys.readouterr().out
    for text in ("/sonar/points", "/tf_static", "/odom", "cdr", "sensor_frame", "fixed frame"):
        assert text.replace("_", " ") in out or text in out
    rows = {r[0]: r for line in out.splitlines() if len(r := line.split()) == 6}
    assert rows["/odom"][1:3] == ["nav_msgs/msg/Odometry", "cdr"]
    assert rows["/tf"][3:] == ["10", "4.00", "2.25"]  # messages, rate Hz, span s
    assert rows["/sonar/points"][1] == "sensor_msgs/msg/PointCloud2"
    assert rows["/sonar/points"][3:] == ["4", "2.00", "1.50"]
    assert "map" in out and "base_link" in out and "static" in out and "dynamic" in out
    assert "preferred over /odom" in out  # the detected pose source and why
    assert "sonar_link" in out


def test_info_on_foxglove_log(tmp_path, capsys):
    path = write_foxglove_log(
        tmp_path / "f.mcap", [(S, np.zeros((2, 3)))], [(0, np.eye(4)), (2 * S, np.eye(4))]
    )
    assert run(["info", str(path)]) == 0
    out = capsys.readouterr().out
    assert "foxglove.PointCloud" in out and "protobuf" in out and "foxglove.FrameTransforms" in out


def test_info_shows_ambiguity_and_a_flag_resolves_it(tmp_path, capsys):
    path = tmp_path / "two.mcap"
    with Ros2LogWriter(path) as w:
        w.write_tf(0, [("map", "sonar_link", np.eye(4))], static=True)
        w.write_cloud("/a/points", 0, np.zeros((1, 3)))
        w.write_cloud("/b/points", 0, np.zeros((1, 3)))
    assert run(["info", str(path)]) == 0
    out = capsys.readouterr().out
    assert "several point-cloud topics" in out and "--points-topic" in out
    assert run(["info", str(path), "--points-topic", "/b/points"]) == 0
    out = capsys.readouterr().out
    assert "/b/points" in out and "several" not in out
    assert run(["info", str(path), "--points-topic", "/nope"]) == 1
    assert "not a point-cloud topic" in capsys.readouterr().err


def test_info_bad_files_exit_1_with_one_line(tmp_path, capsys):
    bad = tmp_path / "notes.mcap"
    bad.write_text("not a log")
    assert run(["info", str(bad)]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("error:") and "not an MCAP file" in err and "\n" not in err
    assert run(["info", str(tmp_path / "missing.mcap")]) == 1
    assert "no such file" in capsys.readouterr().err


def test_info_truncated_file_warns_where_it_stopped(tmp_path, capsys):
    path = small_dive(tmp_path / "dive.mcap")
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])
    assert run(["info", str(cut)]) == 0
    captured = capsys.readouterr()
    assert "warning:" in captured.err and "stopped at byte" in captured.err
    assert "/sonar/points" in captured.out


def test_info_and_process_agree_on_the_fixed_frame(tmp_path):
    from hfrecon.io.log_info import summarise_log
    from hfrecon.io.mcap_source import open_frames

    for source in ("tf+odom", "tf", "odom", "pose"):
        path = small_dive(tmp_path / f"{source}.mcap", source)
        src = open_frames(path)
        list(src)
        assert summarise_log(path).fixed_frame == src.fixed_frame == src.stats.fixed_frame
    chain = tmp_path / "chain.mcap"  # map -> odom -> base_link: the root, not the parent
    with Ros2LogWriter(chain) as w:
        w.write_tf(0, [("base_link", "sonar_link", np.eye(4))], static=True)
        for k in range(5):
            w.write_tf(k * S // 4, [("map", "odom", np.eye(4)), ("odom", "base_link", np.eye(4))])
            w.write_cloud("/sonar/points", k * S // 4, np.ones((2, 3)))
    src = open_frames(chain)
    list(src)
    assert summarise_log(chain).fixed_frame == src.fixed_frame == "map"
