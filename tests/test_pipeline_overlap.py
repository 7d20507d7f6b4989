"""The output frames' jobs on a worker thread (`hfrecon.pipeline_overlap`, `output.threads`):
every frame handed on in order with the same grids, meshes and prior answers as the inline run,
the prior and the fusion on the worker, a worker's error or an interrupt aborts the sinks and
leaves no worker behind."""

import hashlib
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from pipeline_fakes import FakeHilbert, FakePrior, side_pass
from tiny_scene import TINY_SCENE

from hfrecon.config import load_config
from hfrecon.errors import InputError
from hfrecon.pipeline import ReconPipeline
from hfrecon.pipeline_overlap import OutputQueue
from hfrecon.types import FrameResult

SMALL = [
    *TINY_SCENE,
    "prior.regrow_fraction=0.5",
    "output.every=2",
    'fusion.experts=["hilbert", "prior", "mirror", "counts"]',
]


def _digest(result: FrameResult) -> tuple:
    grids = None
    if result.grids is not None:
        h = hashlib.sha256()
        for name, g in result.grids.items():
            h.update(name.encode() + np.ascontiguousarray(g).tobytes())
        grids = h.hexdigest()
    mesh = None if result.mesh is None else hashlib.sha256(
        result.mesh.vertices.tobytes() + result.mesh.faces.tobytes()
    ).hexdigest()  # fmt: skip
    done = None if result.completion_world is None else result.completion_world.tobytes()
    return result.index, result.prior_ran, result.prior_gate, grids, mesh, done


class RecordingSink:
    def __init__(self):
        self.calls, self.threads = [], set()

    def write(self, result):
        self.threads.add(threading.get_ident())
        self.calls.append(("write", _digest(result)))

    def finish(self, final):
        self.calls.append(("finish", _digest(final)))

    def abort(self):
        self.calls.append(("abort",))


class ThreadPrior(FakePrior):
    """FakePrior that records the threads its grid ran on."""

    def __init__(self):
        super().__init__()
        self.on = set()

    def occupancy_grid(self, latent, spec, target):
        self.on.add(threading.get_ident())
        time.sleep(0.05)  # the loop gets ahead of the worker
        return super().occupancy_grid(latent, spec, target)


def _run(threads: bool, frames=16, **kw):
    cfg = load_config(overrides=[*SMALL, f"output.threads={str(threads).lower()}"])
    prior = ThreadPrior()
    pipe = ReconPipeline.from_config(cfg, hilbert=FakeHilbert(), prior=prior)
    sink, seen = RecordingSink(), []
    report = pipe.run(side_pass(frames), sink, on_frame=lambda r: seen.append(r.index), **kw)
    return pipe, prior, sink, seen, report


def test_the_worker_run_hands_on_every_frame_in_order_with_the_same_outputs():
    p0, prior0, inline, seen0, r0 = _run(False)
    p1, prior1, queued, seen1, r1 = _run(True)
    assert [c[0] for c in queued.calls] == ["write"] * 16 + ["finish"]
    assert queued.calls == inline.calls  # grids, meshes, completions, gate lines: the same
    assert seen1 == seen0 == list(range(16))
    assert queued.threads == {threading.get_ident()}  # the sinks on the caller's thread
    main = threading.get_ident()
    assert prior0.on == {main} and main not in prior1.on  # the prior ran on the worker
    assert r1.counts["prior_runs"] == r0.counts["prior_runs"] >= 2
    assert r1.counts["output_frames"] == r0.counts["output_frames"]
    assert p1.prior_state is not None and p0.prior_state is not None
    assert p1.prior_state.runs == p0.prior_state.runs
    assert not [t for t in threading.enumerate() if t.name.startswith("hfrecon-output")]


def test_max_frames_stops_the_worker_run_the_same_way():
    _, _, inline, _, r0 = _run(False, max_frames=7)
    _, _, queued, _, r1 = _run(True, max_frames=7)
    assert queued.calls == inline.calls and r1.frames == r0.frames == 7


@pytest.mark.parametrize("threads", [False, True])
def test_a_meshing_error_on_the_worker_aborts_the_run(threads):
    cfg = load_config(overrides=[*SMALL, f"output.threads={str(threads).lower()}"])
    pipe = ReconPipeline.from_config(cfg, hilbert=FakeHilbert(), prior=FakePrior())
    mesher, calls = pipe.mesher, []

    def failing(grid, spec):
        calls.append(threading.get_ident())
        if len(calls) == 3:
            raise InputError("meshing failed")
        return mesher(grid, spec)

    failing.surface_grid = mesher.surface_grid  # pyright: ignore[reportFunctionMemberAccess]
    pipe.mesher = failing  # pyright: ignore[reportAttributeAccessIssue]
    sink = RecordingSink()
    with pytest.raises(InputError, match="meshing failed"):
        pipe.run(side_pass(16), sink)
    assert sink.calls[-1] == ("abort",) and all(c[0] != "finish" for c in sink.calls)
    assert (calls[0] != threading.get_ident()) is threads
    writes = [c for c in sink.calls if c[0] == "write"]
    assert len(writes) <= 4  # no frame after the failed output frame reached the sink
    assert not [t for t in threading.enumerate() if t.name.startswith("hfrecon-output")]


def test_an_interrupt_in_on_frame_aborts_and_ends_the_worker():
    cfg = load_config(overrides=[*SMALL, "output.threads=true"])
    pipe = ReconPipeline.from_config(cfg, hilbert=FakeHilbert(), prior=ThreadPrior())
    sink = RecordingSink()

    def interrupt(result):
        if result.index == 5:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        pipe.run(side_pass(16), sink, on_frame=interrupt)
    assert sink.calls[-1] == ("abort",)
    assert not [t for t in threading.enumerate() if t.name.startswith("hfrecon-output")]


def _result(i: int) -> FrameResult:
    return FrameResult(i, None, np.zeros((0, 3)), {})  # pyright: ignore[reportArgumentType]


def test_the_queue_keeps_frame_order_and_bounds_the_jobs_in_flight():
    q = OutputQueue(depth=2)
    order = []

    def job(i, s):
        def run():
            time.sleep(s)
            order.append(i)

        return run

    try:
        q.submit(_result(0), [job(0, 0.2)])
        q.submit(_result(1), [])  # no job: waits for frame 0 all the same
        assert q.ready() == []
        q.submit(_result(2), [job(2, 0.0)])
        q.submit(_result(3), [job(3, 0.0)])  # a third job in flight: the oldest is waited for
        got = [r.index for r in q.ready()]
        assert got[:2] == [0, 1] and q.waits >= 1
        got += [r.index for r in q.ready(wait=True)]
        assert got == [0, 1, 2, 3] and order == [0, 2, 3]
        q.submit(_result(4), [lambda: (_ for _ in ()).throw(ValueError("job failed"))])
        with pytest.raises(ValueError, match="job failed"):
            q.ready(wait=True)
    finally:
        q.close()


TINY = Path(__file__).parents[1] / "sample_logs" / "tiny.mcap"


@pytest.mark.skipif(not TINY.exists(), reason="needs the sample log")
@pytest.mark.parametrize("where", ["on_frame", "meshing"])
def test_an_interrupted_threaded_run_leaves_no_output_and_no_worker(tmp_path, monkeypatch, where):
    from hfrecon.meshing import Mesher
    from hfrecon.run import reconstruct

    files = [TINY.with_suffix(".target.toml"), Path(__file__).parents[1] / "pipelines/ci.toml"]
    cfg = load_config(files, overrides=["output.threads=true", "output.every=2"])
    calls = []

    def interrupt(result):
        calls.append(result.index)
        if where == "on_frame" and len(calls) == 4:
            raise KeyboardInterrupt

    if where == "meshing":  # on the mesh worker, the second output frame
        mesh = Mesher.__call__

        def failing(self, grid, spec):
            calls.append("mesh")
            if calls.count("mesh") == 2:
                raise KeyboardInterrupt
            return mesh(self, grid, spec)

        monkeypatch.setattr(Mesher, "__call__", failing)
    out = tmp_path / "run"
    with pytest.raises(KeyboardInterrupt):
        reconstruct(TINY, cfg, out, on_frame=interrupt)
    assert not out.exists() or list(out.iterdir()) == []
    assert not [
        t for t in threading.enumerate() if t.name.startswith(("hfrecon-output", "hfrecon-mesh"))
    ]


def test_the_memory_budget_counts_the_queued_snapshots():
    # each output frame queued for the workers holds its own Hilbert, mirror, count and free
    # grids: the budget check counts them when the workers run (threads on), not otherwise
    import math

    from hfrecon.errors import ConfigError
    from hfrecon.geometry import TargetFrame
    from hfrecon.workspace import (
        SNAPSHOT_CELL_BYTES,
        TIE_AHEAD_CELL_BYTES,
        Workspace,
        check_memory,
    )

    cfg = load_config(overrides=SMALL)
    t = cfg.target
    ws = Workspace.from_config(TargetFrame.from_pose(t.center, t.rpy_deg, t.size), cfg.workspace)
    plain = check_memory(ws, cfg.fusion, 1e3)
    queued = check_memory(ws, cfg.fusion, 1e3, snapshots=OutputQueue.DEPTH)
    cells = math.prod(ws.largest_shape())
    assert queued - plain == pytest.approx(OutputQueue.DEPTH * cells * SNAPSHOT_CELL_BYTES / 1e9)
    # the tie order's distance transforms, made beside the final grid with the threads
    tied = check_memory(ws, cfg.fusion, 1e3, snapshots=OutputQueue.DEPTH, tie_ahead=True)
    tcells = math.prod(ws.target_shape())
    assert tied - queued == pytest.approx(tcells * TIE_AHEAD_CELL_BYTES / 1e9)
    budget = f"workspace.max_memory_gb={(plain + queued) / 2}"  # between the two estimates
    ReconPipeline.from_config(load_config(overrides=[*SMALL, budget, "output.threads=false"]))
    with pytest.raises(ConfigError, match="over workspace.max_memory_gb"):
        ReconPipeline.from_config(load_config(overrides=[*SMALL, budget, "output.threads=true"]))
