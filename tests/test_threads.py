"""The prior run's second thread (`output.threads`, `hfrecon.pipeline_parts.overlapped`): the
same bytes as one thread, a worker's error raised in the caller, an aborted run leaves nothing."""

import json
import threading
import time
from pathlib import Path

import pytest
from pipeline_fakes import FakeHilbert, FakePrior, output_digests, side_pass
from tiny_scene import TINY_SCENE

from hfrecon.cli import run
from hfrecon.config import load_config
from hfrecon.errors import InputError
from hfrecon.pipeline import ReconPipeline
from hfrecon.pipeline_parts import overlapped

ROOT = Path(__file__).parents[1]
TINY = ROOT / "sample_logs" / "tiny.mcap"
WEIGHTS = ROOT / "hfrecon" / "prior" / "weights" / "aircraft.pt"
SMALL = [
    *TINY_SCENE,
    'fusion.experts=["hilbert", "prior"]',
]


def test_overlapped_returns_in_order_and_runs_the_first_tasks_on_another_thread():
    caller = threading.get_ident()
    seen = {}

    def task(name, value):
        def run_it():
            seen[name] = threading.get_ident()
            return value

        return run_it

    tasks = [task("a", 1), None, task("c", 3)]
    assert overlapped(tasks, threads=False) == [1, None, 3]
    assert seen == {"a": caller, "c": caller}
    assert overlapped(tasks, threads=True) == [1, None, 3]
    assert seen["a"] != caller and seen["c"] == caller  # the last task is the caller's own


def test_a_workers_error_is_raised_in_the_caller_after_every_task_finished():
    done = []

    def fails():
        time.sleep(0.05)
        raise InputError("worker failed")

    def slow():
        time.sleep(0.2)
        done.append("caller")
        return 2

    with pytest.raises(InputError, match="worker failed"):
        overlapped([fails, slow], threads=True)
    assert done == ["caller"]

    def caller_fails():
        raise ValueError("caller failed")

    def worker():
        time.sleep(0.2)
        done.append("worker")

    with pytest.raises(ValueError, match="caller failed"):
        overlapped([worker, caller_fails], threads=True)
    assert done == ["caller", "worker"]  # the worker was waited for, not left running


class RaisingGate:
    """A gate whose decision fails (on whichever thread runs it)."""

    def __init__(self):
        self.threads = []

    def __call__(self, prior, points, target, rng):
        self.threads.append(threading.get_ident())
        raise InputError("gate failed")


class RecordingSink:
    def __init__(self):
        self.calls = []

    def write(self, result):
        self.calls.append("write")

    def finish(self, final):
        self.calls.append("finish")

    def abort(self):
        self.calls.append("abort")


@pytest.mark.parametrize("threads", [False, True])
def test_a_gate_error_on_the_worker_aborts_the_run(threads):
    cfg = load_config(overrides=[*SMALL, f"output.threads={str(threads).lower()}"])
    pipe = ReconPipeline.from_config(cfg, hilbert=FakeHilbert(), prior=FakePrior())
    assert pipe.threads is threads
    pipe.gate = gate = RaisingGate()
    sink = RecordingSink()
    with pytest.raises(InputError, match="gate failed"):
        pipe.run(side_pass(8), sink)
    assert sink.calls[-1] == "abort" and "finish" not in sink.calls
    assert (gate.threads[0] != threading.get_ident()) is threads
    assert pipe.prior_state is None  # nothing of the failed run was kept


@pytest.mark.skipif(not (TINY.exists() and WEIGHTS.exists()), reason="needs the sample log")
def test_threaded_run_writes_the_same_bytes_as_the_serial_run(tmp_path):
    """The shipped prior with its calibrated gate, twice threaded, once serial."""
    outs = {}
    for name, threads in (("t1", "true"), ("serial", "false"), ("t2", "true")):
        out = tmp_path / name
        args = ["process", str(TINY), "-p", str(TINY.with_suffix(".target.toml"))]
        args += ["-p", str(ROOT / "pipelines" / "ci.toml"), "--out", str(out)]
        assert run([*args, "--set", f"output.threads={threads}"]) == 0
        outs[name] = output_digests(out)
    assert {"tiny.fused.npz", "tiny.mcap", "tiny.fused.ply"} <= set(outs["t1"])
    assert outs["t1"] == outs["serial"] == outs["t2"]
    summary = json.loads((tmp_path / "t1" / "tiny.summary.json").read_text())
    assert summary["counts"]["prior_runs"] >= 2 and summary["prior_gate"]  # the gate ran
