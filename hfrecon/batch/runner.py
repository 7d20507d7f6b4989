"""Run a campaign: every run that is not finished becomes one Ray task (or, `serial`, a call in
this process); results are collected as they come and the campaign summary written at the end.
Ray is imported only here, only when a campaign runs on it."""

from __future__ import annotations

import os
import signal
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hfrecon.batch.campaign import Campaign
from hfrecon.batch.summary import write_summary
from hfrecon.batch.task import finished, run_task
from hfrecon.errors import ConfigError, HfreconError, OutputError


@dataclass(frozen=True)
class CampaignResult:
    """What a campaign did: one result per run (in campaign order) and the summary files."""

    results: tuple[dict[str, Any], ...]
    summary: dict[str, Any]
    json_path: Path
    md_path: Path
    wall_s: float

    @property
    def failed(self) -> list[dict[str, Any]]:
        """The runs that failed, in campaign order."""
        return [r for r in self.results if r["status"] == "failed"]


def default_workers() -> int:
    """The cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def one_core(cfg):
    """A run's config when several runs share the cores at once (-j N > 1, each task one core's
    work): no second thread of its own (`output.threads`: there is no idle core for it); the
    same bytes either way, and the run's config says what ran."""
    return cfg.model_copy(update={"output": cfg.output.model_copy(update={"threads": False})})


def _prepare(campaign: Campaign, out: Path, force: bool, shared: bool):
    """Each run's config (a bad one fails that run only) and whether it is already finished;
    `shared`: the runs share the cores (`one_core`)."""
    todo, results = [], {}
    for spec in campaign.runs:
        folder = out / spec.name
        try:
            cfg = one_core(spec.config()) if shared else spec.config()
        except HfreconError as e:
            results[spec.name] = {"name": spec.name, "status": "failed", "error": str(e)}
            continue
        report = None if force else finished(spec, cfg, folder)
        if report is not None:
            results[spec.name] = {"name": spec.name, "status": "skipped", "report": report or None}
        else:
            todo.append((spec, cfg, folder))
    return todo, results


def run_campaign(
    campaign: Campaign,
    out: Path,
    *,
    workers: int | None = None,
    address: str | None = None,
    force: bool = False,
    serial: bool = False,
    on_result: Callable[[dict[str, Any]], None] | None = None,
    on_start: Callable[[int, int], None] | None = None,
) -> CampaignResult:
    """Run every unfinished run of `campaign` into `out/<run name>/` and write
    `out/campaign.json` and `out/campaign.md`. `on_start(total, to_do)` is called once before
    the tasks run, `on_result(result)` once per run (skipped and failed ones too)."""
    t0 = time.perf_counter()
    out = Path(out).resolve()
    if out.exists() and not out.is_dir():
        raise OutputError(f"--out {out}: exists and is not a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise OutputError(f"--out {out}: cannot create folder ({e.strerror})") from None
    n = workers if workers is not None else default_workers()
    if n < 1:
        raise ConfigError(f"--workers {n}: must be at least 1")
    todo, results = _prepare(campaign, out, force, shared=not serial and n > 1)
    if on_start:
        on_start(len(campaign.runs), len(todo))
    for r in results.values():
        if on_result:
            on_result(r)
    engine: dict[str, Any] = {"serial": serial, "workers": None if serial else n}
    if todo and serial:
        for spec, cfg, folder in todo:
            r = run_task(spec, cfg, folder)
            results[spec.name] = r
            if on_result:
                on_result(r)
    elif todo:
        engine.update(_on_ray(todo, results, n, address, on_result))
    ordered = tuple(results[s.name] for s in campaign.runs)
    wall = time.perf_counter() - t0
    summary, json_path, md_path = write_summary(campaign, ordered, out, engine=engine, wall_s=wall)
    return CampaignResult(ordered, summary, json_path, md_path, wall)


def _on_ray(todo, results, workers: int, address: str | None, on_result) -> dict[str, Any]:
    """Submit every task to Ray and collect them as they finish; shut down what we started."""
    try:
        import ray
    except ImportError:
        raise ConfigError(
            "hfrecon batch needs Ray: pip install 'hfrecon[batch]' (or 'ray'), or pass --serial"
        ) from None
    started = not ray.is_initialized()
    # ray.init installs its own SIGINT/SIGTERM handlers in this process: put ours back after
    handlers = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    t0 = time.perf_counter()
    if started:
        kwargs: dict[str, Any] = {
            "include_dashboard": False,
            "log_to_driver": False,
            "logging_level": "ERROR",
            # one torch/BLAS thread per task: a task is one core's work
            "runtime_env": {"env_vars": {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}},
        }
        if address:
            kwargs["address"] = address
        else:
            kwargs["num_cpus"] = min(workers, len(todo))
        # Ray's raylet lowers its workers' priority by 15 by default: on a busy machine the
        # runs then starve; a local Ray's workers run at the batch's own niceness instead
        niceness = os.environ.get(_NICENESS)
        os.environ[_NICENESS] = niceness if niceness is not None else "0"
        try:
            ray.init(**kwargs)
        except (ConnectionError, RuntimeError, ValueError) as e:
            raise ConfigError(f"cannot start or reach Ray ({e})") from None
        finally:
            if niceness is None:
                os.environ.pop(_NICENESS, None)
    init_s = time.perf_counter() - t0
    try:
        worker_nice = ray.get(ray.remote(num_cpus=1, max_retries=0)(_niceness).remote())
        task = ray.remote(num_cpus=1, max_retries=0)(run_task)
        pending = {task.remote(spec, cfg, folder): spec for spec, cfg, folder in todo}
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            for ref in done:
                spec = pending.pop(ref)
                try:
                    r = ray.get(ref)
                except Exception as e:  # the worker died (killed, out of memory)
                    why = (str(e).strip().splitlines() or [type(e).__name__])[0]
                    r = {"name": spec.name, "status": "failed", "error": f"task lost ({why})"}
                results[spec.name] = r
                if on_result:
                    on_result(r)
    finally:
        if started:
            ray.shutdown()
            for sig, handler in handlers.items():
                if handler is not None:
                    signal.signal(sig, handler)
    return {"ray_init_s": init_s, "address": address or "local", "worker_niceness": worker_nice}


_NICENESS = "RAY_worker_niceness"


def _niceness() -> int:
    """The niceness of the process this runs in (a Ray worker's, in `_on_ray`)."""
    return os.nice(0)
