"""The display MCAP is posed in the frame the frame source picked (the summary's
input.source.fixed_frame), not a fixed "map": a log whose TF tree is rooted at "odom"."""

import json

from bad_input_corpus import dive
from mcap.reader import make_reader

import hfrecon
from hfrecon.config import load_config

TARGET = ["target.center=[0.0, 0.0, 0.0]", "target.size=[2.5, 2.5, 2.5]"]


def test_display_mcap_uses_the_sources_fixed_frame(tmp_path):
    log = dive(tmp_path / "odom.mcap", chain=("odom", "base_link"))
    cfg = load_config(
        overrides=[
            *TARGET,
            'fusion.experts=["hilbert", "mirror"]',
            "output.rerun=false",
            "output.mcap=true",
            "max_frames=3",
        ]
    )
    assert cfg.input.fixed_frame is None  # the source picks the root of the TF tree
    r = hfrecon.reconstruct(log, cfg, tmp_path / "out")
    assert r.summary["input"]["source"]["fixed_frame"] == "odom"
    frames = set()
    with open(r.outputs["mcap"], "rb") as f:
        for _, channel, message in make_reader(f).iter_messages():
            if channel.topic.endswith("measurements") or "tf" in channel.topic:
                frames.add(message.data)
    data = b"".join(frames)
    assert b"odom" in data and b"map" not in data
    assert json.loads(r.outputs["summary"].read_text()) == r.summary  # written once, complete
