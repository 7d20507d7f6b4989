"""ROS 2 bag folders (mcap and sqlite3 storage) and ROS 1 .bag files: the same frames as the
MCAP log of the same dive; damaged or foreign bags are one-line InputErrors."""

from __future__ import annotations

import numpy as np
import pytest
from bag_factory import write_bag
from test_io_mcap_source import CLOUDS_S, POSES_S, T0, T_BS, S, check_frames, cloud, pose

from hfrecon.cli import run
from hfrecon.errors import InputError
from hfrecon.io.log_info import summarise_log
from hfrecon.io.mcap_source import open_frames

KINDS = [("ros2", "mcap", "dive_bag"), ("ros2", "sqlite3", "dive_db3"), ("ros1", "", "dive.bag")]


def bag(tmp_path, kind, storage, name):
    clouds = [(T0 + int(round(t * S)), cloud(i)) for i, t in enumerate(CLOUDS_S)]
    poses = [(T0 + int(round(t * S)), pose(t)) for t in POSES_S]
    return write_bag(tmp_path / name, clouds, poses, kind=kind, storage=storage, T_base_sensor=T_BS)


@pytest.mark.parametrize("kind, storage, name", KINDS)
def test_bags_give_the_frames_of_the_dive(tmp_path, kind, storage, name):
    src = open_frames(bag(tmp_path, kind, storage, name))
    check_frames(list(src))
    assert src.fixed_frame == "map" and src.stats.warnings == []
    assert src.start_ns == T0 and src.end_ns == T0 + int(round(POSES_S[-1] * S))
    enc = "ros1" if kind == "ros1" else "cdr"
    assert {t.message_encoding for t in src.log.topics.values()} == {enc}


@pytest.mark.parametrize("kind, storage, name", KINDS)
def test_info_on_bags(tmp_path, capsys, kind, storage, name):
    path = bag(tmp_path, kind, storage, name)
    s = summarise_log(path)
    assert s.fixed_frame == "map" and s.sensor_frame == "sonar_link"
    assert ("map", "base_link", False) in s.tf_edges
    counts = {t.topic: t.count for t in s.topics}
    assert counts == {"/sonar/points": 5, "/tf": 16, "/tf_static": 1}
    assert run(["info", str(path)]) == 0
    assert "/sonar/points" in capsys.readouterr().out


def test_metadata_yaml_names_its_folder(tmp_path):
    path = bag(tmp_path, "ros2", "mcap", "b")
    check_frames(list(open_frames(path / "metadata.yaml")))


def test_bad_folders_and_bags_are_one_line_errors(tmp_path):
    (tmp_path / "plain").mkdir()
    with pytest.raises(InputError, match="folder without metadata.yaml, not a log; pass an .mcap"):
        open_frames(tmp_path / "plain")
    path = bag(tmp_path, "ros2", "mcap", "b")
    for f in path.glob("*.mcap"):
        f.unlink()
    with pytest.raises(InputError, match="cannot read this ROS 2 bag folder") as e:
        open_frames(path)
    assert "\n" not in str(e.value)
    junk = tmp_path / "junk.bag"
    junk.write_bytes(b"#ROSBAG V2.0\n" + np.arange(200, dtype=np.uint8).tobytes())
    with pytest.raises(InputError, match="cannot read this ROS 1 bag"):
        open_frames(junk)
