"""The shape prior's runs over a log (`hfrecon.pipeline`): the run due now as a job, the
previews (the runs before the final one, which only the live view reads) and the run itself."""

from __future__ import annotations

import copy
from dataclasses import replace

import numpy as np

from hfrecon import fusion_blind
from hfrecon.pipeline_parts import (
    PriorSchedule,
    PriorState,
    Timer,
    prior_grid,
    prior_parts,
    thread_view,
)


def due_job(pipe, t: Timer, *, final: bool, skip: bool = False):
    """The prior run of `pipe` (a ReconPipeline) due now as a job (its inputs taken now: the
    target cloud, the run's seed and generator), or None. A run before the final one is a
    preview (`schedule.preview`: only the live view reads it). At the end, when no run is due
    and the last run was a preview, it runs again in full on its own inputs: the same bits."""
    if pipe.prior is None:
        return None
    n = len(pipe.target_cloud)
    runs = pipe.schedule.next_run(n, pipe._slot, final=final)
    if runs is None:
        again, pipe._preview = (pipe._preview, None) if final else (None, pipe._preview)
        if again is None:
            return None
        pipe.counts["prior_rerun"] += 1
        return _job(pipe, t, *again, final=True)
    if runs < pipe._slot[1]:  # the skipped last run, run at the end after all
        pipe.counts["prior_skipped"] -= 1
    pipe._slot, pipe._preview = (n, runs + 1, skip), None
    if skip:  # no sink reads this frame: the run keeps its place (the later runs' seeds)
        pipe.counts["prior_skipped"] += 1
        return None
    rng = np.random.default_rng([pipe.seed, runs])
    cloud = pts = pipe.target_cloud.points()  # the gate scores all of it: may be a tenth
    if len(pts) > pipe.schedule.encoder_points:
        pts = pts[np.sort(rng.choice(len(pts), pipe.schedule.encoder_points, replace=False))]
    if pipe.schedule.mirror_input:
        pts = np.concatenate([pts, pipe._reflect(pts)])
    pipe.counts["prior_runs"] += 1
    if pipe.schedule.preview and not final:
        pipe._preview = (cloud, pts, runs, copy.deepcopy(rng))  # its inputs, untouched
        pipe.counts["prior_previews"] += 1
    return _job(pipe, t, cloud, pts, runs, rng, final=final)


def _job(pipe, t: Timer, cloud, pts, runs: int, rng, *, final: bool):
    preview = pipe.schedule.preview and not final
    pipe._state_runs = (runs + 1, preview)  # a preview's state and its full run's differ
    then = fusion_blind.ahead_job(pipe, t, runs) if final else None

    def run() -> tuple[dict | None, PriorState]:
        return prior_result(
            pipe, t, cloud=cloud, points=pts, runs=runs, rng=rng, then=then, preview=preview
        )

    queue = getattr(pipe, "_queue", None)
    if final and queue is not None:  # started now, beside the last output frame's fusion
        run = queue.ahead(run)  # its answer, waited for in the final run's place
    return lambda: apply(pipe, *run())


def preview_parts(prior, gate, schedule: PriorSchedule) -> tuple:
    """(prior, gate) of a preview: a ShapePrior calibrating on `schedule.preview_calibration`
    samples (a view with a cache of its own), a PriorGate with `preview_gate_draws` draws (at
    most as many as the final run's; any other prior or gate as it is)."""
    samples, draws = schedule.preview_calibration, schedule.preview_gate_draws
    if getattr(prior, "calibration_samples", samples) > samples:
        prior = thread_view(copy.copy(prior))  # a copy even without a calibration cache
        prior.calibration_samples = int(samples)  # pyright: ignore[reportAttributeAccessIssue]
    if isinstance(getattr(gate, "draws", None), int) and gate.draws > draws:
        gate = copy.copy(gate)
        gate.draws = int(draws)
    return prior, gate


def apply(pipe, record: dict | None, state: PriorState) -> None:
    """A prior run's answer (`prior_result`) made `pipe`'s: the gate's `record` added to
    `pipe.gate_runs` (None: no gate) and `state` set as `pipe.prior_state`."""
    if record is not None:
        pipe.gate_runs.append(record)
    pipe.prior_state = state


def prior_result(
    pipe, t: Timer, *, cloud, points, runs: int, rng: np.random.Generator, then=None,
    preview: bool = False,
) -> tuple[dict | None, PriorState]:  # fmt: skip
    """Prior run number `runs` (`prior_parts`) of `pipe` (a ReconPipeline), on inputs taken
    when it was due: the target `cloud` then, the encoder's `points` and the generator after
    their draw: (the gate's record for `pipe.gate_runs` or None, the PriorState). It reads
    nothing that a fusion, a meshing or `apply` writes. A `preview` evaluates P_g on the
    coarse lattice of `schedule.preview_resolution`, with the prior and gate of
    `preview_parts` (its record says so)."""
    sc, prior = pipe.schedule, pipe.prior
    if preview:
        pv = replace(sc, grid_mode="coarse", grid_resolution=sc.preview_resolution)
        prior, gate = preview_parts(prior, pipe.gate, sc)
        grid = lambda latent: prior_grid(prior, latent, pipe.workspace, pv, lambda: cloud)  # noqa: E731
    else:
        grid, gate = (lambda latent: pipe._prior_grid(latent, cloud)), pipe.gate
    decision, latent, grid, completion = prior_parts(
        prior, gate, t, cloud=cloud, points=points, target=pipe.target, grid=grid,
        schedule=sc, seed=pipe.seed + runs, rng=rng, threads=pipe.threads, then=then,
    )  # fmt: skip
    n, record = len(cloud), None
    if decision is not None:
        record = decision.as_dict() | {"target_points": n}
        if preview:  # what the live view's P_g and weight were made with
            cal, draws = getattr(prior, "calibration_samples", None), getattr(gate, "draws", None)
            record["preview"] = dict(resolution_m=sc.preview_resolution, gate_draws=draws)
            record["preview"] |= dict(calibration_samples=cal)
    return record, PriorState(
        latent,
        np.asarray(grid, np.float32),
        np.asarray(completion, float),
        n,
        runs + 1,
        weight=decision.weight if decision is not None else 1.0,
        gate=decision.as_dict() if decision is not None else None,
        preview=preview,
    )


def gate_record(pipe) -> dict | None:
    """summary.json's `prior_gate`: the last prior run's decision and every run's (None when the
    prior is not fused)."""
    runs = getattr(pipe, "gate_runs", [])
    if getattr(pipe, "gate", None) is None:
        return None
    last = runs[-1] if runs else {"decision": "not run", "weight": 0.0}
    return {"final": last, "runs": runs}
