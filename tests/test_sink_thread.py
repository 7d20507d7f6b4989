"""The viewer sinks' writer threads (issue 18): same calls in the same order on a thread of each
one's own, errors raised in the frame loop, abort stops the thread before the sinks' own abort."""

import threading
from pathlib import Path

import pytest
from pipeline_fakes import FakeHilbert, FakePrior, output_digests, side_pass

from hfrecon.cli import run
from hfrecon.config import load_config
from hfrecon.io.sinks import CompositeSink
from hfrecon.pipeline import ReconPipeline

ROOT = Path(__file__).parents[1]
TINY = ROOT / "sample_logs" / "tiny.mcap"
CFG = [
    "target.center=[0.0, 0.0, 0.0]",
    "target.size=[2.0, 2.0, 2.0]",
    "workspace.resolution=0.2",
    "workspace.scene_padding=1.0",
    "prior.min_points=50",
    "output.every=2",
]


def _results(n=6):
    pipe = ReconPipeline.from_config(
        load_config(overrides=CFG), hilbert=FakeHilbert(), prior=FakePrior()
    )
    results = [pipe.step(f) for f in side_pass(n)]
    return pipe, results, pipe.finish()


class _Rec:
    """Records (call, frame index, thread) of every call it gets."""

    def __init__(self, calls, *, fail_at=None, slow=None):
        self.calls, self.fail_at, self.slow = calls, fail_at, slow
        self.entered = threading.Event()

    def _log(self, what, index):
        self.calls.append((what, index, threading.get_ident()))

    def write(self, result):
        self.entered.set()
        if self.slow is not None:
            self.slow.wait(5.0)
        self._log("write", result.index)
        if result.index == self.fail_at:
            raise OSError("viewer disk full")

    def finish(self, final):
        self._log("finish", final.index)

    def abort(self):
        self._log("abort", None)


class _Behind(_Rec):
    write_behind = True


class _Beside(_Rec):
    finish_beside = True


def test_write_behind_sinks_get_every_call_in_order_on_one_other_thread():
    _, results, final = _results()
    here = threading.get_ident()
    got = {}
    for behind in (True, False):
        calls = {k: [] for k in ("rerun", "mcap", "files")}
        sink = CompositeSink(
            {"rerun": _Behind(calls["rerun"]), "mcap": _Behind(calls["mcap"]),
             "files": _Beside(calls["files"])},
            behind=behind,
        )  # fmt: skip
        for r in results:
            sink.write(r)
        sink.finish(final)
        got[behind] = {k: [c[:2] for c in v] for k, v in calls.items()}
        viewers = {c[2] for k in ("rerun", "mcap") for c in calls[k]}
        files = {c[2] for c in calls["files"]}
        if behind:
            assert here not in viewers and len({c[2] for c in calls["rerun"]}) == 1
            assert {c[2] for c in calls["rerun"]} != {c[2] for c in calls["mcap"]}  # one each
            assert files == {here}  # the grid files finish here while the writer finishes
            assert sink._writers and not any(w.thread.is_alive() for w in sink._writers.values())
        else:
            assert viewers == {here}
    expected = [("write", r.index) for r in results] + [("finish", final.index)]
    assert got[True]["rerun"] == got[True]["mcap"] == expected
    assert got[True] == got[False]


def test_a_writer_error_is_raised_in_the_frame_loop_and_abort_stops_the_writer_first():
    _, results, final = _results()
    calls, files = [], []
    sink = CompositeSink({"v": _Behind(calls, fail_at=1), "files": _Rec(files)})
    with pytest.raises(OSError, match="viewer disk full"):
        for r in results:
            sink.write(r)
        sink.finish(final)
    sink.abort()
    assert sink._writers and not any(w.thread.is_alive() for w in sink._writers.values())
    assert [c[:2] for c in calls[:2]] == [("write", 0), ("write", 1)]
    assert ("finish", final.index) not in [c[:2] for c in calls]  # nothing after the error
    assert calls[-1][:2] == ("abort", None) and calls[-1][2] == threading.get_ident()
    # an error in the last write surfaces at finish, after the grid files finished
    calls, files = [], []
    last = CompositeSink({"v": _Behind(calls, fail_at=results[-1].index), "files": _Rec(files)})
    with pytest.raises(OSError, match="viewer disk full"):
        for r in results:
            last.write(r)
        last.finish(final)
    assert [c[:2] for c in files][-1] == ("finish", final.index)


def test_abort_drops_what_is_queued_and_joins_before_the_sinks_abort():
    _, results, _ = _results()
    calls, gate = [], threading.Event()
    viewer = _Behind(calls, slow=gate)
    sink = CompositeSink({"v": viewer})
    for r in results[:4]:
        sink.write(r)
    assert viewer.entered.wait(5.0)  # the writer is held in its first write
    threading.Timer(0.3, gate.set).start()  # released while abort waits for the writer
    sink.abort()
    names = [c[0] for c in calls]
    assert names == ["write", "abort"]  # the queued frames were dropped, abort came after
    assert sink._writers and not any(w.thread.is_alive() for w in sink._writers.values())
    sink.abort()  # a second abort is harmless


def test_process_writes_the_same_bytes_with_and_without_the_writer_thread(tmp_path):
    outs = {}
    for on in ("true", "false"):
        out = tmp_path / on
        args = ["process", str(TINY), "-p", str(TINY.with_suffix(".target.toml"))]
        args += ["-p", str(ROOT / "pipelines" / "ci.toml"), "--out", str(out)]
        assert run([*args, "--set", f"output.sink_thread={on}"]) == 0
        outs[on] = output_digests(out)
    assert {"tiny.fused.npz", "tiny.mcap", "tiny.fused.ply"} <= set(outs["true"])
    assert outs["true"] == outs["false"]


def test_a_viewer_that_fails_in_a_run_leaves_no_file(tmp_path, monkeypatch):
    import hfrecon
    from hfrecon.errors import OutputError
    from hfrecon.io.mcap_sink import McapSink

    real = McapSink.write

    def failing(self, result):
        if result.index == 1:
            raise OutputError("viewer: cannot write (No space left on device)")
        real(self, result)

    monkeypatch.setattr(McapSink, "write", failing)
    cfg = load_config(
        [TINY.with_suffix(".target.toml"), ROOT / "pipelines" / "ci.toml"],
        overrides=["output.mcap=true", "output.sink_thread=true"],
    )
    out = tmp_path / "o"
    with pytest.raises(OutputError, match="No space left"):
        hfrecon.reconstruct(TINY, cfg, out)
    assert not out.exists()
