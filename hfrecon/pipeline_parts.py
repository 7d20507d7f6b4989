"""Small records of the frame loop (`hfrecon.pipeline`): when the shape prior runs and what it
last answered, its P_g grid, the per-stage timer, the report of a run, and the overlap of a
prior run's independent parts on a second thread."""

from __future__ import annotations

import copy
import time
from collections import OrderedDict
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Future
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import TypeVar

import numpy as np

from hfrecon.config import FusionConfig, PipelineConfig, PriorConfig
from hfrecon.fusion_blind import BlindPrior
from hfrecon.threads import overlapped
from hfrecon.types import ShapePriorModel
from hfrecon.workspace import Workspace, coarse_spec, upsample

# the clock of the per-stage seconds; scripts/bench_process.py --cpu sets time.thread_time (CPU
# seconds of the pipeline's thread: what a stage costs whatever the machine's load)
STAGE_CLOCK = time.perf_counter


@dataclass(frozen=True, kw_only=True)
class PriorSchedule:
    """When and how the shape prior runs."""

    min_points: int
    regrow_fraction: float
    encoder_points: int
    num_samples: int
    temperature: float
    mirror_input: bool
    grid_resolution: float  # P_g is evaluated this coarse, then interpolated
    grid_mode: str  # "coarse", "band" (cell resolution near the surfaces) or "adaptive"
    band_width: float
    grid_strides: tuple[int, int, int]  # grid_mode "adaptive" (PriorConfig's grid_*)
    grid_tol: float
    grid_screen: float
    grid_spread: float
    grid_order: float
    preview: bool  # the runs before the final one (the live view's) are previews (prior.preview)
    preview_resolution: float  # a preview's P_g lattice, m (prior.preview_resolution)
    preview_gate_draws: int  # a preview's gate's encoder draws (prior.preview_gate_draws)
    preview_calibration: int  # a preview's calibration samples (prior.preview_calibration_samples)
    grid_axes: float
    grid_fine_tol: float
    blind: BlindPrior | None = None  # the final result's blind-cell prior (prior.blind_prior)

    @classmethod
    def from_config(cls, prior: PriorConfig, fusion_cfg: FusionConfig) -> PriorSchedule:
        """From the prior section and the fusion section's `prior_resolution`."""
        return cls(
            min_points=prior.min_points,
            regrow_fraction=prior.regrow_fraction,
            encoder_points=prior.encoder_points,
            num_samples=prior.num_samples,
            temperature=prior.temperature,
            mirror_input=prior.mirror_input,
            grid_resolution=fusion_cfg.prior_resolution,
            grid_mode=prior.grid_mode,
            band_width=prior.band_width,
            grid_strides=prior.grid_strides,
            grid_tol=prior.grid_tol,
            grid_screen=prior.grid_screen,
            grid_spread=prior.grid_spread,
            grid_order=prior.grid_order,
            preview=prior.preview,
            preview_resolution=prior.preview_resolution or fusion_cfg.prior_resolution,
            preview_gate_draws=prior.preview_gate_draws,
            preview_calibration=prior.preview_calibration_samples,
            grid_axes=prior.grid_axes,
            grid_fine_tol=prior.grid_fine_tol,
            blind=BlindPrior.from_config(prior),
        )

    def due(self, n_now: int, n_last: int | None) -> bool:
        """True when the target cloud is big enough and grew enough since the last run."""
        if n_now < self.min_points:
            return False
        return n_last is None or n_now >= n_last * (1.0 + self.regrow_fraction) and n_now > n_last

    def next_run(self, n_now: int, slot: tuple[int | None, int, bool], *, final: bool):
        """The index (its seed) of the run due now, or None. `slot` is the last due run's (target
        points, runs due so far, skipped): a run due on a frame that no sink reads is skipped but
        keeps its index, so no later run's seed depends on which frames were read. At the end,
        whatever grew since the last run is run; a skipped run that nothing grew past since is
        the final state, so it runs then, under its own index (the same bits as run on time)."""
        last, runs, skipped = slot
        if not final:
            return runs if self.due(n_now, last) else None
        if n_now < self.min_points:
            return None
        if last is not None and n_now <= last:
            return runs - 1 if skipped else None
        return runs


T = TypeVar("T")


def with_last(items: Iterable[T]) -> Iterator[tuple[T, bool]]:
    """Each of `items` with whether it is the last one (the next one read ahead)."""
    it = iter(items)
    for item in it:
        for after in it:
            yield item, False
            item = after
        yield item, True


def gate_line(gate_runs: list[dict]) -> str | None:
    """The last prior run's gate decision as one line (for the recording), saying so when the
    run was a preview (its P_g's lattice and the gate's draws)."""
    if not gate_runs:
        return None
    from hfrecon.prior.gate import decision_line

    line, preview = decision_line(gate_runs[-1]), gate_runs[-1].get("preview")
    if not preview:
        return line
    draws, cal = preview.get("gate_draws"), preview.get("calibration_samples")
    gate = "" if draws is None else f", {draws} gate draw{'s' if draws != 1 else ''}"
    gate += "" if cal is None else f", level of {cal} samples"
    return f"{line} [preview: P_g on a {preview['resolution_m']:g} m lattice{gate}; final run full]"


def prior_grid(
    prior: ShapePriorModel,
    latent: np.ndarray,
    workspace: Workspace,
    schedule: PriorSchedule,
    focus: Callable[[], np.ndarray],
) -> np.ndarray:
    """P_g on the workspace's target sub-grid: evaluated at `schedule.grid_resolution` and
    interpolated, or with grid_mode "band" (a ShapePrior only) at cell resolution near the
    `focus()` world points (the measured and mirrored target points) and the prior's surface."""
    tspec, target = workspace.target_spec(), workspace.target
    if schedule.grid_mode == "adaptive":
        from hfrecon.prior.shape_prior import ShapePrior

        if isinstance(prior, ShapePrior):
            sc = schedule
            return prior.occupancy_adaptive(
                latent,
                tspec,
                target,
                stride=sc.grid_strides,
                tol=sc.grid_tol,
                screen=sc.grid_screen,
                spread=sc.grid_spread,
                order=sc.grid_order,
                axes=sc.grid_axes,
                fine_tol=sc.grid_fine_tol,
            )
    if schedule.grid_mode == "band":
        from hfrecon.prior.shape_prior import ShapePrior

        if isinstance(prior, ShapePrior):
            return prior.occupancy_band(
                latent,
                tspec,
                target,
                focus(),
                coarse_resolution=schedule.grid_resolution,
                band=schedule.band_width,
            )
    cspec = coarse_spec(tspec, schedule.grid_resolution)
    return upsample(prior.occupancy_grid(latent, cspec, target), cspec, tspec)


@dataclass
class PriorState:
    """The prior's latest answer, reused between runs."""

    latent: np.ndarray
    grid: np.ndarray  # (target_spec.shape) float32 P_g on the target sub-grid
    completion_world: np.ndarray  # (M, 3)
    n_points: int  # target voxels it was run on
    runs: int
    weight: float = 1.0  # the applicability gate's weight of the prior in the fusion (0..1)
    gate: dict | None = None  # the gate's decision on this run (GateDecision.as_dict())
    preview: bool = False  # a preview's (`prior_runs.prior_result`): only the live view reads it


@dataclass
class Timer:
    """Per-stage seconds of one step, added into a run total."""

    totals: dict[str, float]
    step: dict[str, float] = field(default_factory=dict)

    @contextmanager
    def __call__(self, stage: str):
        t0 = STAGE_CLOCK()
        try:
            yield
        finally:
            dt = STAGE_CLOCK() - t0
            self.step[stage] = self.step.get(stage, 0.0) + dt
            self.totals[stage] = self.totals.get(stage, 0.0) + dt


@dataclass
class RunReport:
    """What a run did: counts, per-stage seconds, wall time and the real-time factor."""

    frames: int
    first_stamp_ns: int | None
    last_stamp_ns: int | None
    log_duration_s: float
    wall_s: float
    cpu_s: float  # CPU seconds of this process in the loop (all threads): load-independent
    timings_s: dict[str, float]
    counts: dict[str, int]
    source_exhausted: bool  # False when max_frames stopped the loop before the log's end
    source_stats: dict = field(default_factory=dict)  # the source's counts, added by the caller

    @property
    def real_time_factor(self) -> float:
        """Log duration / wall time (> 1: faster than the sonar recorded it)."""
        return self.log_duration_s / self.wall_s if self.wall_s > 0 else float("inf")

    @property
    def cpu_real_time_factor(self) -> float:
        """Log duration / CPU time: the real-time factor on an otherwise idle machine."""
        return self.log_duration_s / self.cpu_s if self.cpu_s > 0 else float("inf")


def prior_gate(cfg: PipelineConfig, prior: ShapePriorModel | None):
    """The prior's applicability gate (None without a prior)."""
    if prior is None:
        return None
    from hfrecon.prior.gate import PriorGate

    gate = PriorGate.from_config(cfg.prior, getattr(prior, "card", None), cfg.detect)
    if cfg.output.gate_process and gate.enabled and gate.range is not None:
        from hfrecon.gate_worker import GateWorker

        return GateWorker(gate, prior)  # the gate on a process of its own: the same bits
    return gate


def thread_view(prior: ShapePriorModel) -> ShapePriorModel:
    """The prior for another thread: the same model, its own calibration cache. The cache is a
    memo (a latent's calibration is the same bits whoever computes it), but two threads filling
    one could evict an entry between its insertion and its use."""
    if not isinstance(getattr(prior, "_cal_cache", None), OrderedDict):
        return prior
    view = copy.copy(prior)
    view._cal_cache = OrderedDict()  # pyright: ignore[reportAttributeAccessIssue]
    return view


def prior_parts(
    prior: ShapePriorModel,
    gate,
    t: Timer,
    *,
    cloud: np.ndarray,
    points: np.ndarray,
    target,
    grid: Callable[[np.ndarray], np.ndarray],
    schedule: PriorSchedule,
    seed: int,
    rng: np.random.Generator,
    threads: bool,
    then: Callable[[object, np.ndarray], None] | None = None,
) -> tuple:
    """One prior run: (the gate's decision or None, latent, P_g grid, completion). The gate
    (its own latents of `cloud`, and what is left of `rng`) and the model's part (encode
    `points`, P_g, the completion samples of `seed`) share nothing, so with `threads` the gate
    runs beside the rest (`overlapped`): the same bits as one after the other. With `threads`,
    `then(decision, latent)` runs on the gate's thread after it (the final run's blind-cell
    samples, `fusion_blind.ahead`)."""
    encoded: Future = Future()

    def gating():
        with t("prior_gate"):
            decision = gate(thread_view(prior), cloud, target, rng)
        if then is not None and threads:
            then(decision, encoded.result())
        return decision

    def model():
        try:
            with t("prior_encode"):
                latent = np.asarray(prior.encode(points, target))
            encoded.set_result(latent)
            with t("prior_grid"):
                p_g = grid(latent)
            with t("prior_sample"):
                completion = prior.sample(
                    latent,
                    schedule.num_samples,
                    target,
                    seed=seed,
                    temperature=schedule.temperature,
                )
        except BaseException as e:  # the gate's thread may wait for the latent: it gets this
            if not encoded.done():
                encoded.set_exception(e)
            raise
        return latent, p_g, completion

    if hasattr(gate, "submit"):  # a GateWorker: the gate runs on its process meanwhile
        pending, cpu = gate.submit(thread_view(prior), cloud, target, rng), gate.child_cpu_s
        latent, p_g, completion = model()
        with t("prior_gate"):  # the wait for the worker's answer
            decision = pending()
        t.totals["prior_gate_worker_cpu"] = t.totals.get("prior_gate_worker_cpu", 0.0)
        t.totals["prior_gate_worker_cpu"] += gate.child_cpu_s - cpu  # the worker's own seconds
        return decision, latent, p_g, completion
    decision, (latent, p_g, completion) = overlapped(
        [gating if gate is not None else None, model], threads=threads
    )
    return decision, latent, p_g, completion
