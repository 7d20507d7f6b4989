"""One task of a campaign: process a log into its run folder, then evaluate it when it has a
ground truth. Plain Python (no Ray here): the runner ships `run_task` to Ray workers or calls it
in-process, and a result never depends on which."""

from __future__ import annotations

import json
import os
import time
import traceback
from pathlib import Path
from typing import Any

from hfrecon.batch.campaign import RunSpec
from hfrecon.errors import HfreconError


def reconstruct(log: Path, cfg, out: Path, *, force: bool) -> tuple[Path, str, dict]:
    """Process `log` into the run folder `out`: (folder, stem, summary). The one call site of
    the processing library (`hfrecon.run.reconstruct`)."""
    from hfrecon.run import reconstruct as _reconstruct

    run = _reconstruct(log, cfg, out, force=force)
    return run.folder, run.stem, run.summary


def run_stem(spec: RunSpec, cfg) -> str:
    """What the run's files are called (`output.name`, else the log's stem)."""
    return cfg.output.name or spec.log.stem


def _config_json(cfg) -> Any:
    # the summary holds the config as JSON: compare like with like (tuples become lists)
    return json.loads(json.dumps(cfg.model_dump(mode="json")))


def _same_outputs(done: Any, wanted: Any) -> bool:
    """The two configs make the same outputs: equal but for `output.threads`, which changes no
    byte (and which `hfrecon batch -j N>1` turns off itself: `runner.one_core`)."""

    def strip(c: Any) -> Any:
        if not isinstance(c, dict) or not isinstance(c.get("output"), dict):
            return c
        return c | {"output": {k: v for k, v in c["output"].items() if k != "threads"}}

    return strip(done) == strip(wanted)


def finished(spec: RunSpec, cfg, folder: Path) -> dict[str, Any] | None:
    """The run's eval report (or {} without truth) when `folder` holds this run done with this
    exact config and log, with its evaluation when it has a truth; None when it must be (re)done."""
    from hfrecon.evaluation import REPORT_FORMAT
    from hfrecon.io.run_folder import RunPaths

    paths = RunPaths(folder, run_stem(spec, cfg))
    try:
        summary = json.loads(paths.summary.read_text())
    except (OSError, ValueError):
        return None
    if not _same_outputs(summary.get("config"), _config_json(cfg)):
        return None
    if summary.get("input", {}).get("log") != str(spec.log.resolve()):
        return None
    if not paths.npz.is_file():
        return None
    if spec.truth is None:
        return {}
    try:
        report = json.loads(paths.eval_file("eval.json").read_text())
    except (OSError, ValueError):
        return None
    if report.get("run", {}).get("truth") != str(spec.truth):
        return None
    if spec.octomap and "octomap" not in report.get("methods", {}):
        return None
    # a report of another evaluator version (e.g. before a baseline was added) is redone
    if report.get("format") != REPORT_FORMAT:
        return None
    return report


def clear_run(folder: Path, stem: str) -> None:
    """Remove a run's own files (`<stem>.*`, and partial files) so a redo starts clean; other
    files in the folder are left alone."""
    if not folder.is_dir():
        return
    for path in folder.iterdir():
        if path.is_file() and (
            path.name.startswith(f"{stem}.") or path.name.startswith(f".{stem}.")
        ):
            path.unlink()


def run_task(spec: RunSpec, cfg, folder: Path, *, threads: int = 1) -> dict[str, Any]:
    """Process (and evaluate) one run into `folder`; never raises for a failing log: the result's
    `status` is "done" or "failed" (with a one-line `error`)."""
    import torch

    t0, cpu0 = time.perf_counter(), time.process_time()
    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    result: dict[str, Any] = {"name": spec.name, "pid": os.getpid(), "report": None}
    stem = run_stem(spec, cfg)
    try:
        clear_run(folder, stem)
        reconstruct(spec.log, cfg, folder, force=True)
        t1 = time.perf_counter()
        result["process_s"] = t1 - t0
        if spec.truth is not None:
            from hfrecon.evaluation import evaluate_run, write_outputs

            ev = evaluate_run(folder, spec.truth, octomap=spec.octomap)
            write_outputs(ev, folder, plots=spec.plots)
            result["report"] = ev.report
            result["evaluate_s"] = time.perf_counter() - t1
        result["status"] = "done"
    except HfreconError as e:
        result.update(status="failed", error=str(e))
    except Exception as e:  # a bug rather than a bad input: keep the trace for the report
        result.update(
            status="failed",
            error=f"{type(e).__name__}: {e}",
            traceback=traceback.format_exc(),
        )
    finally:
        torch.set_num_threads(before)
    if result["status"] == "failed":
        clear_run(folder, stem)  # no half-written run is left to look finished
        try:
            folder.rmdir()
        except OSError:
            pass  # not empty (other files) or never made
    result["wall_s"] = time.perf_counter() - t0
    result["cpu_s"] = time.process_time() - cpu0  # this process, all its threads
    return result
