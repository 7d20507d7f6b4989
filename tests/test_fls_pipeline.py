"""FLS images end to end (issue 19): `simulate --images` -> `info` -> `process` from the images,
a malformed ping counted, and the arcs' weights reaching the map."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from mcap_factory import Ros2LogWriter
from test_fls import STORE, TYPE, encode, fan
from test_sim_dive import SMALL, box_mesh

from hfrecon.cli import run
from hfrecon.io.mcap_log import open_log
from hfrecon.io.mcap_source import FrameSource
from hfrecon.io.sonar_image import decode_projected_sonar_image
from hfrecon.sim import SimParams, simulate_dive
from hfrecon.sim.fls import ImageModel
from hfrecon.sim.writer import IMAGE_TOPIC, POINTS_TOPIC

ROOT = Path(__file__).parents[1]
CI = ROOT / "pipelines" / "ci.toml"
WEIGHTS = ROOT / "hfrecon" / "prior" / "weights" / "aircraft.pt"


@pytest.fixture(scope="module")
def dive(tmp_path_factory):
    out = tmp_path_factory.mktemp("fls") / "d.mcap"
    params = SimParams(**{**SMALL, "beams": 48, "duration": 3.0})
    simulate_dive(box_mesh(), params, out, images=ImageModel(pixel_type="uint16"))
    return out, params


def test_images_lie_beside_the_clouds_one_per_ping(dive):
    out, params = dive
    log = open_log(out)
    assert log.topics[IMAGE_TOPIC].schema == "marine_acoustic_msgs/msg/ProjectedSonarImage"
    stamps: dict[str, list[int]] = {IMAGE_TOPIC: [], POINTS_TOPIC: []}
    first = None
    for topic, t, data in log.messages([IMAGE_TOPIC, POINTS_TOPIC]):
        stamps[topic].append(t)
        if topic == IMAGE_TOPIC and first is None:
            first = decode_projected_sonar_image(data)
    assert stamps[IMAGE_TOPIC] == stamps[POINTS_TOPIC] and len(stamps[IMAGE_TOPIC]) > 5
    assert first is not None and first.beams == params.beams
    assert first.intensity.dtype == np.dtype("<u2") and first.frame_id == "sonar_link"
    np.testing.assert_allclose(first.tx_beamwidths, np.radians(params.elevation_fov_deg))
    assert first.ranges[0] >= params.min_range and first.ranges[-1] <= params.max_range


def test_same_seed_same_clouds_with_or_without_images(dive, tmp_path):
    out, params = dive
    plain = tmp_path / "plain.mcap"
    simulate_dive(box_mesh(), params, plain)

    def clouds(path):
        return [bytes(d) for _, _, d in open_log(path).messages([POINTS_TOPIC])]

    assert clouds(plain) == clouds(out)


def test_the_front_end_finds_the_target_where_the_clouds_hit_it(dive):
    """First returns of the images against the clouds of the same pings (same ray caster)."""
    out, _ = dive
    arcs = list(FrameSource(out, points_topic=IMAGE_TOPIC))
    clouds = list(FrameSource(out))
    assert len(arcs) == len(clouds) and all(a.weights is not None for a in arcs)
    near = []
    for a, c in zip(arcs, clouds, strict=True):
        assert a.weights is not None
        np.testing.assert_allclose(a.T_world_sensor, c.T_world_sensor)
        if len(a.points) == 0:
            continue
        r_arc = np.linalg.norm(a.points, axis=1)
        r_cloud = np.linalg.norm(c.points, axis=1)
        # every arc lies at the range of some logged hit (range noise and bins: 0.15 m)
        d = np.abs(r_arc[:, None] - r_cloud[None, :]).min(axis=1)
        near.append(np.mean(d < 0.15))
    assert near and np.mean(near) > 0.9, near


def test_info_shows_the_image_topic(dive, capsys):
    out, params = dive
    assert run(["info", str(out), "--points-topic", IMAGE_TOPIC]) == 0
    text = capsys.readouterr().out
    assert f"{params.beams} beams x" in text and "20.0 deg vertical" in text
    assert "uint16" in text


def test_process_from_images(dive, tmp_path):
    out, _ = dive
    prior = [] if WEIGHTS.exists() else ["--set", 'fusion.experts=["hilbert", "mirror"]']
    args = ["process", str(out), "-p", str(out.with_suffix(".target.toml")), "-p", str(CI),
            "--points-topic", IMAGE_TOPIC, "--out", str(tmp_path / "run"), "--no-rerun",
            "--no-mcap", "--set", "sonar.arc_samples=4", *prior]  # fmt: skip
    assert run(args) == 0
    summary = json.loads((tmp_path / "run" / "d.summary.json").read_text())
    text = json.dumps(summary)
    assert IMAGE_TOPIC in text
    fused = np.load(tmp_path / "run" / "d.fused.npz")
    assert any(np.nanmax(fused[k]) > 0.6 for k in fused.files if fused[k].ndim == 3)


def test_a_malformed_ping_is_counted_not_raised(tmp_path):
    path = tmp_path / "bad.mcap"
    T = np.eye(4)
    px = np.zeros((200, 8), np.uint8)
    px[100:104] = 250  # a return at 6 m in every beam
    ranges = 1.0 + 0.05 * np.arange(200)
    schema = STORE.generate_msgdef(TYPE, ros_version=2)[0].encode()
    with Ros2LogWriter(path) as w:
        w.write_tf(0, [("base_link", "sonar", T)], static=True)
        for i in range(6):
            stamp = 10**9 + i * 10**8
            w.write_tf(stamp - 10**7, [("map", "base_link", T)])
            w.write_tf(stamp + 10**7, [("map", "base_link", T)])
            buf = encode(px, code=0, directions=fan(8), ranges=ranges, stamp_ns=stamp)
            data = buf[:-50] if i == 2 else buf
            w.write_raw("/oculus/image", TYPE, data, stamp, schema_data=schema)
    src = FrameSource(path)
    frames = list(src)
    assert len(frames) == 5 and src.stats.malformed_messages == 1
    assert any("cut off" in w or "runs past" in w for w in src.stats.warnings)
    for f in frames:
        assert f.weights is not None and f.weights.sum() == pytest.approx(8.0)  # 8 beams
        np.testing.assert_allclose(np.linalg.norm(f.points, axis=1), 1.0 + 0.05 * 100, atol=0.06)
