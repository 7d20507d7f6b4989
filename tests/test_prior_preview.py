"""Preview prior runs (issue 18, fifteenth pass; `prior.preview`): the runs before the final one
feed only the live view, so they evaluate P_g on a coarser lattice and gate with fewer encoder
draws, while the final result (the files) is the same bits as with every run in full."""

import json
from pathlib import Path

import numpy as np
import pytest
from pipeline_fakes import FakeHilbert, FakePrior, side_pass
from tiny_scene import TINY_SCENE

from hfrecon.cli import run
from hfrecon.config import load_config
from hfrecon.io.sinks import CompositeSink, NullSink
from hfrecon.pipeline import ReconPipeline
from hfrecon.pipeline_parts import PriorSchedule
from hfrecon.prior.gate import PriorGate
from hfrecon.prior_runs import preview_parts

ROOT = Path(__file__).parents[1]
TINY = ROOT / "sample_logs" / "tiny.mcap"
WEIGHTS = ROOT / "hfrecon" / "prior" / "weights" / "aircraft.pt"
# tiny.mcap's 31 frames: output frames 0, 10, 20, 30 and a run on each that grew the cloud, the
# last on the last frame
AGAIN = ["output.every=10", "prior.regrow_fraction=0"]
SMALL = [
    *TINY_SCENE,
    "prior.regrow_fraction=0.5",
    "fusion.prior_resolution=0.25",
    "prior.preview_resolution=0.5",
    'fusion.experts=["hilbert", "prior"]',
    "output.every=1",
]


class CountingPrior(FakePrior):
    """FakePrior that records the cells of every P_g lattice it is asked for."""

    def __init__(self) -> None:
        self.cells: list[int] = []

    def occupancy_grid(self, latent, spec, target) -> np.ndarray:
        self.cells.append(int(np.prod(spec.shape)))
        return super().occupancy_grid(latent, spec, target)


class FinalSink(NullSink):
    """Keeps the final result."""

    final = None

    def finish(self, final) -> None:
        self.final = final


class Calibrated(CountingPrior):
    calibration_samples = 512  # as a ShapePrior's


def _run(frames, *extra, threads: bool = False):
    """(pipeline, prior, the frames' results, then the final result) of a run of `frames`."""
    cfg = load_config(overrides=[*SMALL, f"output.threads={str(threads).lower()}", *extra])
    prior = CountingPrior()
    pipe = ReconPipeline.from_config(cfg, hilbert=FakeHilbert(), prior=prior)
    results: list = []
    sink = FinalSink()
    pipe.run(frames, CompositeSink({"final": sink}), on_frame=results.append)
    assert sink.final is not None
    return pipe, prior, [*results, sink.final]


def _final(pipe):
    state = pipe.prior_state
    assert state is not None
    return state


@pytest.mark.parametrize("threads", [False, True])
def test_previews_evaluate_a_coarser_lattice_and_the_final_run_is_full(threads):
    pipe, prior, results = _run(side_pass(9), threads=threads)
    runs, previews = pipe.counts["prior_runs"], pipe.counts["prior_previews"]
    assert runs >= 3 and previews == runs - 1 and pipe.counts["prior_rerun"] == 0
    assert len(prior.cells) == runs
    assert max(prior.cells[:-1]) < prior.cells[-1]  # every preview's lattice below the final's
    assert 4 * max(prior.cells[:-1]) <= prior.cells[-1]  # 0.5 m against 0.25 m: ~8x fewer
    assert not _final(pipe).preview
    assert [("preview" in r) for r in pipe.gate_runs] == [True] * previews + [False]
    assert pipe.gate_runs[0]["preview"]["resolution_m"] == 0.5
    lines = [r.prior_gate for r in results[:-1] if r.prior_ran and r.prior_gate]
    assert lines and all("preview: P_g on a 0.5 m lattice" in line for line in lines)
    assert results[-1].prior_gate and "preview" not in results[-1].prior_gate


@pytest.mark.parametrize("threads", [False, True])
def test_the_final_result_is_the_same_bits_with_and_without_previews(threads):
    _, off_prior, off = _run(side_pass(9), "prior.preview=false", threads=threads)
    pipe, _, on = _run(side_pass(9), threads=threads)
    assert len(set(off_prior.cells)) == 1  # without previews every run is full
    a, b = off[-1], on[-1]  # the final results
    assert a.grids is not None and b.grids is not None and set(a.grids) == set(b.grids)
    for k in a.grids:
        np.testing.assert_array_equal(a.grids[k], b.grids[k])
    np.testing.assert_array_equal(a.completion_world, b.completion_world)
    mid = [(x, y) for x, y in zip(off[:-1], on[:-1], strict=True) if x.prior_ran]
    assert mid and any(  # the live view did see the coarser previews
        not np.array_equal(x.grids["prior"], y.grids["prior"]) for x, y in mid
    )
    assert pipe.counts["prior_previews"] >= 1


@pytest.mark.parametrize("threads", [False, True])
def test_a_last_preview_the_cloud_did_not_outgrow_runs_again_in_full(threads):
    frames = side_pass(9)
    frames += [frames[-1]] * 3  # the same hits again: the target cloud does not grow
    again = "prior.regrow_fraction=0"  # a run on every frame that grew the cloud: the last too
    off_pipe, off_prior, off = _run(frames, again, "prior.preview=false", threads=threads)
    pipe, prior, on = _run(frames, again, threads=threads)
    assert off_pipe.counts["prior_rerun"] == 0 and pipe.counts["prior_rerun"] == 1
    assert pipe.counts["prior_runs"] == off_pipe.counts["prior_runs"]  # one index, run twice
    assert len(prior.cells) == len(off_prior.cells) + 1
    assert prior.cells[-1] == off_prior.cells[-1] > prior.cells[-2]
    assert _final(pipe).runs == _final(off_pipe).runs and not _final(pipe).preview
    a, b = off[-1], on[-1]
    assert a.grids is not None and b.grids is not None
    for k in a.grids:
        np.testing.assert_array_equal(a.grids[k], b.grids[k])
    np.testing.assert_array_equal(a.completion_world, b.completion_world)
    assert pipe.gate_runs[-1] | {"target_points": 0} == off_pipe.gate_runs[-1] | {
        "target_points": 0
    }


def test_a_preview_gate_draws_fewer_encoder_draws_and_calibrates_on_fewer_samples():
    cfg = load_config(overrides=["prior.preview_gate_draws=1", "prior.gate_draws=3"])
    schedule = PriorSchedule.from_config(cfg.prior, cfg.fusion)
    gate = PriorGate(enabled=True, points=64, trim=0.1, encoder_points=16, range_=None, draws=3)
    prior = Calibrated()
    view, one = preview_parts(prior, gate, schedule)
    assert one is not gate and one.draws == 1 and gate.draws == 3
    assert isinstance(view, Calibrated) and view is not prior and view.calibration_samples == 128
    assert prior.calibration_samples == 512  # the final run's prior is untouched
    few = PriorGate(enabled=True, points=64, trim=0.1, encoder_points=16, range_=None, draws=1)
    assert preview_parts(None, few, schedule) == (None, few)  # never more than the final's
    assert preview_parts(FakePrior, None, schedule) == (FakePrior, None)


@pytest.mark.skipif(not (TINY.exists() and WEIGHTS.exists()), reason="needs the sample log")
@pytest.mark.parametrize("sets", [["prior.regrow_fraction=1.0"], AGAIN])
def test_tiny_log_writes_the_same_files_with_and_without_previews(tmp_path, sets):
    """The shipped prior with its calibrated gate, the .rrd and .mcap on (previews run); with
    AGAIN the last run is due on the last frame, whose outputs the viewers replace with the
    final result's (tests/test_last_frame.py): it is not made as a preview, but kept for the
    end, where it runs once, in full, under its own index."""
    digests, summaries = {}, {}
    for name, preview in (("on", "true"), ("off", "false")):
        out = tmp_path / name
        args = ["process", str(TINY), "-p", str(TINY.with_suffix(".target.toml"))]
        args += ["-p", str(ROOT / "pipelines" / "ci.toml"), "--out", str(out)]
        for s in [*sets, f"prior.preview={preview}"]:
            args += ["--set", s]
        assert run(args) == 0
        digests[name] = {p.name: p.read_bytes() for p in out.iterdir() if "fused" in p.name}
        summaries[name] = json.loads((out / "tiny.summary.json").read_text())
    assert {"tiny.fused.npz", "tiny.fused.ply"} <= set(digests["on"])
    assert digests["on"] == digests["off"]
    on, off = summaries["on"]["counts"], summaries["off"]["counts"]
    assert on["prior_previews"] >= 1 and off["prior_previews"] == 0
    assert on["prior_rerun"] == off["prior_rerun"] == 0 and on["prior_skipped"] == 0
    assert on["prior_runs"] == off["prior_runs"]  # the same index at the end
    gate_runs = summaries["on"]["prior_gate"]["runs"]
    assert gate_runs[0]["preview"] and gate_runs[0]["draws"] <= 1
    assert gate_runs[0]["preview"]["calibration_samples"] == 128
    assert summaries["on"]["prior_gate"]["final"] == summaries["off"]["prior_gate"]["final"]
