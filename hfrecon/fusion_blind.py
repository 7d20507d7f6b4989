"""Issue 16, seventh pass: the prior where no other expert looked, read at cell resolution.

In a cell that neither the Hilbert map nor the mirror expert reached (both exactly 0.5), the
fused rule (`fusion.counts_x_fused`) can only lower P with the prior (`poe_x_prior` is 0.5 P_g
there), so the never-seen surface of a side pass stays below the mesh level whatever the prior
says. `prior_in_blind` lets the prior speak there as a log-odds expert, but only where its P_g
is at cell resolution (`ShapePrior.occupancy_band`: `cell` marks the cells the flow evaluated
exactly), sure (P_g >= `min_p`) and on the ridge of P_g itself (`meshing.ridge_thin` at
`ridge_sigma` cells, inside those cells): the 1 m P_g there is about a metre off the surface and
adds more false surface than true (docs/dev-notes/issue-16-band-7.md).

Wired (`prior.blind_prior`, eighth pass) for the final result only: `lift_final` evaluates the
flow with the pipeline's own last latent (no re-encoding) only in the cells the rule can use
(`band_cells`: blind, within `prior.blind_band` of `prior.blind_samples` completion samples and
with the coarse P_g >= `prior.blind_coarse_min`), lifts the fused grid there, then re-meshes."""

from __future__ import annotations

import copy
import threading
import time
from concurrent.futures import Future
from dataclasses import dataclass

import numpy as np

from hfrecon.errors import ConfigError
from hfrecon.threads import overlapped
from hfrecon.types import Mesh

_UNKNOWN_TOL = 1e-6  # as fusion: the Hilbert map / mirror are exactly 0.5 where nothing came


def _logit(p: np.ndarray | float, eps: float = 1e-3) -> np.ndarray:
    q = np.clip(np.asarray(p, np.float64), eps, 1.0 - eps)
    return np.log(q / (1.0 - q))


def _unknown(grid: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """`blind_cells`' test of one expert at the flat indices `idx`."""
    return np.abs(np.asarray(grid).reshape(-1)[idx].astype(np.float64) - 0.5) <= _UNKNOWN_TOL


def blind_cells(grids: dict[str, np.ndarray], mask: np.ndarray) -> np.ndarray:
    """Cells of `mask` where the Hilbert map and the mirror expert are both exactly unknown."""
    h = np.abs(np.asarray(grids["hilbert"], np.float64) - 0.5) <= _UNKNOWN_TOL
    m = np.abs(np.asarray(grids["mirror"], np.float64) - 0.5) <= _UNKNOWN_TOL
    return h & m & np.asarray(mask, bool)


def prior_in_blind(
    fused: np.ndarray,
    grids: dict[str, np.ndarray],
    mask: np.ndarray,
    pg_cell: np.ndarray,
    cell: np.ndarray,
    *,
    prior_weight: float,
    weight: float = 1.0,
    floor: float = 0.5,
    min_p: float = 0.9,
    ridge_sigma: float = 2.0,
    level: float = 0.6,
    blind: np.ndarray | None = None,
) -> np.ndarray:
    """`fused` with P = max(P, sigmoid(logit floor + weight g logit P_g)) on the blind cells
    (`blind_cells`) that `cell` marks, where `pg_cell` >= `min_p` and on the ridge of `pg_cell`
    (`ridge_thin(pg_cell, level, ridge_sigma)`, its log-odds' ridge, restricted to those cells);
    g = `prior_weight` (the gate's; 0: `fused` unchanged); `blind`: the blind cells when the
    caller has them. Float32, a new array (`lift_cells`, then `lift`)."""
    if not 0.0 < floor < 1.0 or weight < 0 or not 0.5 <= min_p < 1.0:
        raise ConfigError(f"prior_in_blind: floor {floor}, weight {weight}, min_p {min_p}")
    out = np.array(fused, np.float32)
    if prior_weight <= 0 or weight == 0:
        return out
    where = lift_cells(
        grids, mask, pg_cell, cell, min_p=min_p, ridge_sigma=ridge_sigma, level=level,
        blind=blind,
    )  # fmt: skip
    if where is None:
        return out
    return lift(out, where, np.asarray(pg_cell, np.float32), weight * prior_weight, floor)


def lift_cells(
    grids, mask, pg_cell, cell, *, min_p: float, ridge_sigma: float, level: float,
    blind: np.ndarray | None = None,
) -> np.ndarray | None:  # fmt: skip
    """The cells `prior_in_blind` lifts (bool) with a positive gain, None when none: it reads
    P_g and the experts' grids, not the fused grid (so they may be found while the fusion
    runs)."""
    pg = np.asarray(pg_cell, np.float32)
    unseen = blind_cells(grids, mask) if blind is None else np.asarray(blind, bool)
    where = unseen & np.asarray(cell, bool) & (pg >= min_p)
    if not where.any():
        return None
    if ridge_sigma > 0:
        where &= on_prior_ridge(pg, where, ridge_sigma, level)
    return where


def on_prior_ridge(pg: np.ndarray, where: np.ndarray, sigma: float, level: float) -> np.ndarray:
    """Cells of `where` on the ridge of P_g's log-odds with P_g > 0.5: the cells that
    `meshing.ridge_thin(pg, level, sigma, region=where, space="logit")` keeps (it works on the
    box around `where` and takes the Hessian at those cells only)."""
    from hfrecon.meshing import ridge_thin

    pg = np.asarray(pg, np.float32)
    thin = ridge_thin(pg, level, sigma, region=where, space="logit")
    return np.asarray(where, bool) & (thin == pg) & (pg > 0.5)


def lift(fused: np.ndarray, where: np.ndarray, pg: np.ndarray, gain: float, floor: float):
    """`fused` (float32, in place) with P = max(P, sigmoid(logit floor + gain logit P_g)) on
    `where`; returns it."""
    z = _logit(floor) + gain * _logit(np.asarray(pg, np.float32)[where])
    fused[where] = np.maximum(fused[where], (1.0 / (1.0 + np.exp(-z))).astype(np.float32))
    return fused


@dataclass(frozen=True, kw_only=True)
class BlindPrior:
    """The final result's blind-cell prior (`prior.blind_*`; None when `prior.blind_prior` is
    off): which cells get P_g at cell resolution and how `prior_in_blind` reads it."""

    samples: int  # completion samples whose band is read (0: the run's own completion)
    band: float  # half-width of the band around them, m
    coarse_min: float  # the coarse P_g a cell needs before the flow is run there
    floor: float
    min_p: float
    ridge_sigma: float
    stride: int = 1  # the flow at every stride-th cell per axis, trilinear between (pg_grid)
    solver: str = ""  # the flow's solver for these cells and samples ("": the prior's own)

    @classmethod
    def from_config(cls, prior) -> BlindPrior | None:
        """From a PriorConfig; None when `prior.blind_prior` is off."""
        if not prior.blind_prior:
            return None
        return cls(
            samples=prior.blind_samples,
            band=prior.blind_band,
            coarse_min=prior.blind_coarse_min,
            floor=prior.blind_floor,
            min_p=prior.blind_min_p,
            ridge_sigma=prior.blind_ridge_sigma,
            stride=prior.blind_stride,
            solver=prior.blind_solver,
        )


def band_cells(
    prior, state, grids, mask, spec, target, blind: BlindPrior, *, seed, temperature,
    near: np.ndarray | None = None, threads: bool = False,
):  # fmt: skip
    """(P_g over `spec` (float32: `grids["prior"]`, the flow's exact value at the evaluated
    cells), the evaluated cells (bool), stats): the flow is run with `state.latent` only in the
    blind cells of `mask` whose coarse P_g is >= `blind.coarse_min` and that lie within
    `blind.band` of `blind.samples` completion samples (`seed`, `temperature`; `near`: those
    samples when the caller has them, `blind_samples`); with `blind.stride` > 1 the flow runs on
    a sparser lattice there and is interpolated (`pg_grid.on_sublattice`); `blind.solver`
    replaces the prior's ODE solvers for both. The cells are evaluated in two halves split at
    a multiple of SPLIT points (`split_occupancy`; with `threads` on two threads)."""
    from hfrecon.prior import pg_grid

    prior = _with_solver(prior, blind)
    pg = np.array(grids["prior"], np.float32)
    if near is None:
        near = blind_samples(prior, state, blind, target, seed=seed, temperature=temperature)
    # the band's cells first (a few per sample), then the tests at those cells only: the same
    # cells as blind_cells(grids, mask) & (pg >= coarse_min) & focus_band(near, ...)
    idx = pg_grid.band_index(near, spec.origin, spec.resolution, spec.shape, blind.band)
    idx = idx[np.asarray(mask, bool).reshape(-1)[idx]]
    idx = idx[pg.reshape(-1)[idx] >= blind.coarse_min]
    idx = idx[_unknown(grids["hilbert"], idx) & _unknown(grids["mirror"], idx)]
    where = np.zeros(pg.shape, bool)
    where.flat[idx] = True
    ran = 0
    if len(idx):
        pg.flat[idx], ran = pg_grid.on_sublattice(
            lambda x: split_occupancy(prior, state.latent, x, target, threads=threads),
            where, spec.origin, spec.resolution, blind.stride,
        )  # fmt: skip
    return pg, where, dict(blind_cells=len(idx), blind_evaluated=ran, blind_samples=len(near))


SPLIT = 512  # the halves' boundary is a multiple of this many points (a BLAS block's rows)


def split_occupancy(prior, latent, x: np.ndarray, target, *, threads: bool) -> np.ndarray:
    """`prior.occupancy(latent, x, target)` as two halves split at a multiple of SPLIT points
    (fewer than 2 SPLIT: one call), with `threads` the first on a thread beside the caller.
    The split is the same in either mode, so the bits do not depend on `threads`; a point's
    flow does not depend on the other points of its call (rows of the same matrix products:
    on this machine's BLAS the same bits as one call, tests/test_fusion_blind_ahead.py). The
    calibration is read (cached) first, so the two halves only read the prior's cache."""
    x = np.asarray(x, np.float64)
    half = (len(x) // 2) // SPLIT * SPLIT
    if half == 0 or not hasattr(prior, "calibration"):
        return np.asarray(prior.occupancy(latent, x, target))
    prior.calibration(latent)
    a, b = overlapped(
        [
            lambda: prior.occupancy(latent, x[:half], target),
            lambda: prior.occupancy(latent, x[half:], target),
        ],
        threads=threads,
    )
    return np.concatenate([np.asarray(a), np.asarray(b)])


def _with_solver(prior, blind: BlindPrior):
    """The prior with `blind.solver` as its ODE solvers (the same model and calibration)."""
    if blind.solver and hasattr(prior, "occupancy_solver"):
        prior = copy.copy(prior)  # the same model and calibration (cached per latent)
        prior.solver = prior.occupancy_solver = blind.solver
    return prior


def blind_samples(prior, state, blind: BlindPrior, target, *, seed, temperature) -> np.ndarray:
    """The completion samples whose band `band_cells` reads, (n, 3) world: `blind.samples`
    decoded from `state.latent` (`seed`, `temperature`, `blind.solver`), or with 0 samples the
    run's own completion."""
    if blind.samples > 0:
        prior = _with_solver(prior, blind)
        return prior.sample(state.latent, blind.samples, target, seed=seed, temperature=temperature)
    return np.asarray(state.completion_world, np.float64).reshape(-1, 3)


def _ahead_key(latent, seed: int, temperature: float) -> tuple:
    return np.asarray(latent, np.float64).tobytes(), int(seed), float(temperature)


def _ahead_of(pipe, key: tuple) -> np.ndarray | None:
    """`ahead`'s samples for `key` (waited for), if it started them."""
    memo = getattr(pipe, "_blind_ahead", None)
    return memo[1].result() if memo is not None and memo[0] == key else None


def ahead(pipe, prior, decision, latent, seed: int) -> None:
    """The final prior run's blind-cell samples, started once the gate has decided
    (`pipeline_parts.prior_parts`' `then`, on the gate's thread) on a thread of their own, while
    the run's P_g grid is still being evaluated on the other core and, should they take longer,
    while the final fusion runs: `lifted` then waits for them (`pipe._blind_ahead`: the key of
    the latent, seed and temperature, the future) instead of decoding them after the fusion.
    The same call as `band_cells` would make, so the same bits; nothing when the gate leaves
    the prior out."""
    import torch

    blind = pipe.schedule.blind
    weight = 1.0 if decision is None else decision.weight
    if blind is None or blind.samples <= 0 or weight <= 0 or pipe.mirror is None:
        return
    temperature, n = pipe.schedule.temperature, torch.get_num_threads()
    future: Future = Future()

    def run() -> None:
        torch.set_num_threads(n)  # OpenMP keeps the count per thread: the gate's
        try:
            near = blind_samples(
                prior, _Latent(latent), blind, pipe.target, seed=seed, temperature=temperature
            )
        except BaseException as e:  # noqa: BLE001 - raised where `lifted` waits for them
            future.set_exception(e)
        else:
            future.set_result(near)

    pipe._blind_ahead = (_ahead_key(latent, seed, temperature), future)
    threading.Thread(target=run, name="hfrecon-blind-samples", daemon=True).start()


def ahead_job(pipe, t, runs: int):
    """`then` for the final prior run number `runs` of `pipe` (`prior_runs.prior_result`):
    `ahead` in the stage `prior_blind`; None without the blind-cell prior or threads."""
    if pipe.schedule.blind is None or not pipe.threads:
        return None

    def then(decision, latent) -> None:
        with t("prior_blind"):
            ahead(pipe, pipe.prior, decision, latent, pipe.seed + runs)

    return then


@dataclass(frozen=True)
class _Latent:
    latent: np.ndarray


def _lifts(pipe, state, grids: dict) -> bool:
    """Whether `lifted` reads the flow: a flow prior that ran, not gated off, and a mirror
    (blind means neither expert reached a cell: without a mirror, unused)."""
    ok = state is not None and state.weight > 0 and hasattr(pipe.prior, "occupancy")
    return ok and "mirror" in grids


def lift_plan(pipe, state, grids: dict, spec) -> tuple:
    """(P_g with the flow's values at the band's cells, the cells `prior_in_blind` lifts or
    None, the counts, this thread's CPU seconds) of `pipe`'s final result: `band_cells` and
    `lift_cells`, which read P_g and the experts' grids but not the fused grid."""
    cpu = time.thread_time()  # this thread's CPU seconds (the flow runs here): load-free
    blind = pipe.schedule.blind
    mask = pipe.workspace.target_mask(spec)
    seed, temp = pipe.seed + state.runs - 1, pipe.schedule.temperature  # the last run's
    near = _ahead_of(pipe, _ahead_key(state.latent, seed, temp))
    pg, cell, stats = band_cells(
        pipe.prior, state, grids, mask, spec, pipe.target, blind, seed=seed, temperature=temp,
        near=near, threads=bool(getattr(pipe, "threads", False)),
    )  # fmt: skip
    where = lift_cells(
        grids, mask, pg, cell, min_p=blind.min_p, ridge_sigma=blind.ridge_sigma,
        level=pipe.mesher.level, blind=cell,  # band_cells read blind cells only
    )  # fmt: skip
    return pg, where, stats, time.thread_time() - cpu


def plan_ahead(pipe, state, grids: dict, spec, t):
    """With threads, `lift_plan` of the final result started now on a thread of its own (stage
    `prior_blind`), while the final fusion runs: (`state`, a call that waits for it), or None
    (no blind-cell prior, no threads, or `lifted` reads no flow)."""
    if pipe.schedule.blind is None or not pipe.threads or not _lifts(pipe, state, grids):
        return None
    import torch

    n, future = torch.get_num_threads(), Future()

    def run() -> None:
        torch.set_num_threads(n)  # OpenMP keeps the count per thread: the caller's
        try:
            with t("prior_blind"):
                future.set_result(lift_plan(pipe, state, grids, spec))
        except BaseException as e:  # noqa: BLE001 - raised where `lifted` waits for it
            future.set_exception(e)

    threading.Thread(target=run, name="hfrecon-blind-cells", daemon=True).start()
    return state, future.result


def lifted(pipe, fused: np.ndarray, grids: dict, spec, t, plan=None) -> np.ndarray:
    """The final result's raw `fused` grid of `pipe` (a ReconPipeline whose `schedule.blind` is
    set) with `prior_in_blind` applied, or `fused` itself when the prior is not a flow (no
    `occupancy`), has not run, is gated off, there is no mirror expert, or nothing is lifted.
    `plan`: `plan_ahead`'s (its cells, made beside the fusion; the same bits). Its seconds go
    to the stage `prior_blind` (its CPU seconds to `prior_blind_cpu`), its counts to
    `blind_cells` (cells read), `blind_evaluated` (points the flow ran at: the cells, or the
    lattice's nodes with `blind.stride` > 1), `blind_samples` and `blind_raised`."""
    state, blind = pipe.prior_state, pipe.schedule.blind
    if not _lifts(pipe, state, grids):
        return fused
    with t("prior_blind"):
        if plan is not None and plan[0] is state:  # made beside the fusion
            pg, where, stats, cpu = plan[1]()
        else:
            pg, where, stats, cpu = lift_plan(pipe, state, grids, spec)
        out = np.array(fused, np.float32)
        if where is not None:  # prior_in_blind's lift, its weight 1
            out = lift(out, where, pg, 1.0 * state.weight, blind.floor)
        raised = int(np.count_nonzero(out != np.asarray(fused, np.float32)))
    t.totals["prior_blind_cpu"] = t.totals.get("prior_blind_cpu", 0.0) + cpu
    pipe.counts.update(stats, blind_raised=raised)
    return out if raised else fused


def lift_final(pipe, fused: np.ndarray, grids: dict, mesh: Mesh | None, spec, t):
    """(grids, mesh) of a final result whose grids were meshed already (the last output
    frame's): `lifted`, then re-meshed (stage `meshing`) when a cell was lifted."""
    out = lifted(pipe, fused, grids, spec, t)
    if out is fused:
        return grids, mesh
    with t("meshing"):
        mask = pipe.workspace.target_mask(spec)
        new = grids | {"fused": pipe.mesher.surface_grid(out, mask)}
        return new, pipe.mesher(new["fused"], spec)
