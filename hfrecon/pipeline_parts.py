"""Small records of the frame loop (`hfrecon.pipeline`): when the shape prior runs and what it
last answered, its P_g grid, the per-stage timer, and the report of a run."""

from __future__ import annotations

import time
from collections.abc import Callable
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np

from hfrecon.config import FusionConfig, PipelineConfig, PriorConfig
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
    grid_mode: str  # "coarse", or "band": cell resolution near the surfaces (PriorConfig)
    band_width: float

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
        )

    def due(self, n_now: int, n_last: int | None) -> bool:
        """True when the target cloud is big enough and grew enough since the last run."""
        if n_now < self.min_points:
            return False
        return n_last is None or n_now >= n_last * (1.0 + self.regrow_fraction) and n_now > n_last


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

    return PriorGate.from_config(cfg.prior, getattr(prior, "card", None), cfg.detect)
