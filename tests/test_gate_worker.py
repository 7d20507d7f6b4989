"""The prior's gate in a worker process (`output.gate_process`, `hfrecon.gate_worker`): the same
decisions and output bytes as in the frame loop, errors raised in the caller, a lost worker
falls back to the caller, and the child goes when the worker is dropped."""

import json
from pathlib import Path

import numpy as np
import pytest
from pipeline_fakes import output_digests

from hfrecon.cli import run
from hfrecon.config import load_config
from hfrecon.errors import InputError
from hfrecon.gate_worker import GateWorker

ROOT = Path(__file__).parents[1]
TINY = ROOT / "sample_logs" / "tiny.mcap"
WEIGHTS = ROOT / "hfrecon" / "prior" / "weights" / "aircraft.pt"


class ScoringGate:
    """A picklable gate whose decision depends on the cloud and on the generator's state."""

    enabled = True

    def __call__(self, prior, cloud, target, rng):
        if len(cloud) == 0:
            raise InputError("no points to gate")
        return float(np.asarray(cloud).sum() * prior["scale"] + rng.random())


def test_worker_decisions_equal_the_callers_and_errors_come_back():
    gate, prior = ScoringGate(), {"scale": 2.0}
    worker = GateWorker(gate, prior)
    try:
        cloud = np.arange(12.0).reshape(4, 3)
        for seed in range(3):
            got = worker.submit(prior, cloud, None, np.random.default_rng(seed))()
            assert got == gate(prior, cloud, None, np.random.default_rng(seed))
        pending = worker.submit(prior, np.zeros((0, 3)), None, np.random.default_rng(0))
        with pytest.raises(InputError, match="no points to gate"):
            pending()
        assert worker.fallbacks == 0  # every answer came from the child
        assert worker._proc is not None and worker._proc.poll() is None
    finally:
        proc = worker._proc
        worker.close()
    assert proc is not None and proc.poll() is not None  # the child is gone


def test_a_lost_worker_falls_back_to_the_caller_with_the_same_generator_state():
    gate, prior = ScoringGate(), {"scale": 1.0}
    worker = GateWorker(gate, prior)
    cloud = np.ones((5, 3))
    assert worker._sender is not None
    worker._sender.join()
    assert worker._proc is not None
    worker._proc.kill()
    worker._proc.wait()
    rng = np.random.default_rng(7)
    got = worker.submit(prior, cloud, None, rng)()
    assert got == gate(prior, cloud, None, np.random.default_rng(7))
    assert worker.fallbacks == 1
    # a request whose answer was never read (an interrupted caller): the child is dropped
    worker2 = GateWorker(gate, prior)
    worker2.submit(prior, cloud, None, np.random.default_rng(1))  # never collected
    assert worker2.submit(prior, cloud, None, np.random.default_rng(1))() == gate(
        prior, cloud, None, np.random.default_rng(1)
    )
    assert worker2.fallbacks == 1 and worker2._proc is None
    worker.close()


def test_gate_process_wraps_only_an_enabled_calibrated_gate():
    from hfrecon.pipeline import ReconPipeline
    from hfrecon.prior.gate import PriorGate

    if not WEIGHTS.exists():
        pytest.skip("needs the shipped prior")
    box = ["target.center=[0, 0, 0]", "target.size=[2.0, 2.0, 2.0]"]
    on = ReconPipeline.from_config(load_config(overrides=[*box, "output.gate_process=true"]))
    assert isinstance(on.gate, GateWorker)
    on.gate.close()
    off = load_config(overrides=[*box, "output.gate_process=true", "prior.gate=false"])
    assert isinstance(ReconPipeline.from_config(off).gate, PriorGate)


@pytest.mark.skipif(not (TINY.exists() and WEIGHTS.exists()), reason="needs the sample log")
def test_gate_process_writes_the_same_bytes_as_the_frame_loop(tmp_path):
    """The shipped prior with its calibrated gate: in a worker process, then in the loop."""
    outs = {}
    for name, on in (("process", "true"), ("loop", "false")):
        out = tmp_path / name
        args = ["process", str(TINY), "-p", str(TINY.with_suffix(".target.toml"))]
        args += ["-p", str(ROOT / "pipelines" / "ci.toml"), "--out", str(out)]
        assert run([*args, "--set", f"output.gate_process={on}"]) == 0
        outs[name] = output_digests(out)
    assert {"tiny.fused.npz", "tiny.mcap", "tiny.fused.ply"} <= set(outs["loop"])
    assert outs["process"] == outs["loop"]
    summary = json.loads((tmp_path / "process" / "tiny.summary.json").read_text())
    assert summary["counts"]["prior_runs"] >= 2 and summary["prior_gate"]["runs"]
