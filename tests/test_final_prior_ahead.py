"""The final prior run with `output.threads` (issue 18, the tail): it starts when the frame
loop ends, beside the last output frame's fusion, not queued behind it, and its answer is
applied in its place: every frame and the final result are the same as the inline run's."""

import threading

from pipeline_fakes import FakeHilbert, FakePrior, side_pass
from test_pipeline_overlap import SMALL, RecordingSink

from hfrecon import pipeline, prior_runs
from hfrecon.config import load_config
from hfrecon.pipeline import ReconPipeline

WAIT_S = 30.0  # how long the last output frame's fusion waits for the final run to start


def _run(monkeypatch, threads: bool, hold_fusion: int | None = None, frames: int = 16):
    """(the sink's calls, the events in order, the report); with `hold_fusion`, that output
    frame's fusion (counted from 1) waits for the loop's end and then for a final run."""
    cfg = load_config(overrides=[*SMALL, f"output.threads={str(threads).lower()}"])
    pipe = ReconPipeline.from_config(cfg, hilbert=FakeHilbert(), prior=FakePrior())
    ended, final_run = threading.Event(), threading.Event()
    events, fusions = [], []
    real_parts, real_fuse, real_final = (
        prior_runs.prior_parts,
        pipeline.fuse_taken,
        pipe._final_jobs,
    )

    def parts(*args, **kw):
        if ended.is_set():
            events.append("final run starts")
            final_run.set()
        return real_parts(*args, **kw)

    def fuse(*args, final: bool = False, **kw):
        if not final:
            fusions.append(None)
            if len(fusions) == hold_fusion:
                assert ended.wait(WAIT_S)
                final_run.wait(WAIT_S)
                events.append("last fusion")
        return real_fuse(*args, final=final, **kw)

    def final_jobs():
        ended.set()
        return real_final()

    monkeypatch.setattr(prior_runs, "prior_parts", parts)
    monkeypatch.setattr(pipeline, "fuse_taken", fuse)
    monkeypatch.setattr(pipe, "_final_jobs", final_jobs)
    sink = RecordingSink()
    report = pipe.run(side_pass(frames), sink)
    return sink.calls, events, report, len(fusions)


def test_the_final_prior_run_starts_beside_the_last_output_frames_fusion(monkeypatch):
    inline, events0, r0, fusions = _run(monkeypatch, threads=False)
    assert events0 == ["final run starts"]  # the log has a final run after the loop
    queued, events, r1, _ = _run(monkeypatch, threads=True, hold_fusion=fusions)
    assert events == ["final run starts", "last fusion"]  # not behind that fusion
    assert queued == inline  # every frame's grids, mesh, gate line and the final result
    assert r1.counts["prior_runs"] == r0.counts["prior_runs"]
    assert r1.counts["output_frames"] == r0.counts["output_frames"]
