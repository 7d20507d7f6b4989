"""The last frame's outputs (issue 18, nineteenth session): the viewers hold an output frame's
outputs back until the next one and show the final result's in place of the last frame's, so
when every sink does (`replaces_last`) no outputs are made for the last frame (no fusion, no
meshing; its grids are empty; its prior run, if one is due, keeps its index and runs as the
final one). The files are the same bytes as when its outputs are made and dropped."""

from __future__ import annotations

import numpy as np
import pytest
from pipeline_fakes import FakeHilbert, FakePrior, grid_files, side_pass
from test_pipeline_overlap import SMALL

from hfrecon.config import load_config
from hfrecon.io.mcap_sink import McapSink
from hfrecon.io.rerun_sink import RerunSink
from hfrecon.io.sinks import CompositeSink, NullSink
from hfrecon.pipeline import ReconPipeline
from hfrecon.pipeline_parts import with_last

FRAMES = 13  # output.every 2 (SMALL): frames 0, 2, ..., 12 are output frames, the last one too


def _run(tmp_path, threads: bool, name: str, frames: int = FRAMES):
    """(the files' bytes but the .rrd's, the results the sinks were written, the pipeline) of a
    run into the viewers and the grid files."""
    cfg = load_config(overrides=[*SMALL, f"output.threads={str(threads).lower()}"])
    pipe = ReconPipeline.from_config(cfg, hilbert=FakeHilbert(), prior=FakePrior())
    out = tmp_path / name
    paths, files = grid_files(pipe, out)
    sinks = CompositeSink(
        {
            "rerun": RerunSink(out / "t.rrd", pipe.target, resolution=0.2),
            "mcap": McapSink(paths[3], pipe.target),
            "files": files,
        }
    )
    seen = []
    pipe.run(side_pass(frames), sinks, on_frame=seen.append)
    return [p.read_bytes() for p in paths], seen, pipe


@pytest.mark.parametrize("threads", [True, False])
def test_the_last_output_frame_is_not_made_and_the_files_are_the_same_bytes(
    tmp_path, monkeypatch, threads
):
    with monkeypatch.context() as m:  # as before: the last frame's outputs made, then dropped
        m.setattr(RerunSink, "replaces_last", False)
        m.setattr(McapSink, "replaces_last", False)
        want, seen0, pipe0 = _run(tmp_path, threads, "kept")
    assert seen0[-1].index == FRAMES - 1 and seen0[-1].grids is not None
    got, seen, pipe = _run(tmp_path, threads, "replaced")
    assert [r.index for r in seen] == list(range(FRAMES))
    assert seen[-1].grids == {} and seen[-1].mesh is None  # an output frame without outputs
    outputs = [r.grids is not None for r in seen]
    assert outputs == [r.grids is not None for r in seen0] and sum(outputs) >= 3
    assert pipe.counts["output_frames"] == pipe0.counts["output_frames"] - 1
    assert pipe.prior_state is not None and pipe0.prior_state is not None
    assert pipe.prior_state.runs == pipe0.prior_state.runs  # the same seed index at the end
    np.testing.assert_array_equal(pipe.prior_state.grid, pipe0.prior_state.grid)
    for a, b in zip(got, want, strict=True):  # npz, both PLYs, the .mcap
        assert a == b


def test_a_sink_that_shows_the_last_frame_keeps_its_outputs():
    class Shown(NullSink):  # reads every frame, replaces nothing
        def __init__(self):
            self.results = []

        def write(self, result):
            self.results.append(result)

    cfg = load_config(overrides=SMALL)
    for sinks in (Shown(), CompositeSink({"a": Shown(), "files": NullSink()})):
        pipe = ReconPipeline.from_config(cfg, hilbert=FakeHilbert(), prior=FakePrior())
        pipe.run(side_pass(FRAMES), sinks)
        shown = sinks if isinstance(sinks, Shown) else sinks.sinks["a"]
        assert isinstance(shown, Shown) and shown.results[-1].grids is not None
    viewers = {"viewer": _Viewer(), "files": _FinalOnly()}
    assert CompositeSink(viewers).replaces_last  # a sink reading no frames shows none
    assert not CompositeSink(viewers | {"n": NullSink()}).replaces_last


class _FinalOnly(NullSink):
    reads_frames = False


class _Viewer(NullSink):
    replaces_last = True


def test_with_last_marks_only_the_last_item():
    assert list(with_last([])) == []
    assert list(with_last("a")) == [("a", True)]
    assert list(with_last(iter("abc"))) == [("a", False), ("b", False), ("c", True)]
