"""`ShapePrior`: the flow shape prior in the WORLD frame (seed section 3.2).

Frames: world -> target (`TargetFrame`, rigid) -> model, with the weights file's normalisation
``x_model = (R_model_target @ (x_target / L) - mean) / std`` and L = ``target.size[0]``. The
world -> model map is a rotation, a translation and one scale s = 1 / (L std), so the metric
log-density is ``log p_model(x_model) - 3 log(L std)`` (change of variables; |det R| = 1).

Occupancy P_g uses `calibration.OccupancyCalibration` (per latent, from the model's own samples).
`occupancy_grid` evaluates the flow only where P_g can matter (see `_sparse_grid`);
`occupancy_band` adds cell resolution near the measured surface and the prior's own surface on top
of a coarse grid (see `hfrecon.prior.pg_grid`).
"""

from __future__ import annotations

import functools
import math
from collections import OrderedDict
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from scipy import ndimage
from scipy.spatial import KDTree  # scipy's KDTree is its cKDTree (same queries)

from hfrecon.errors import CheckpointError, InputError
from hfrecon.geometry import TargetFrame
from hfrecon.prior import density as D
from hfrecon.prior import pg_adaptive, pg_grid
from hfrecon.prior.calibration import OccupancyCalibration, calibrate
from hfrecon.prior.checkpoint import load_prior_weights, resolve_weights
from hfrecon.types import GridSpec

if TYPE_CHECKING:
    from hfrecon.config import PriorConfig

_DTYPES = {"float32": torch.float32, "float64": torch.float64}


def _points(points, what: str) -> np.ndarray:
    """Validate (M, 3) finite points at the boundary."""
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise InputError(f"{what} must be an (M, 3) array, got shape {p.shape}")
    if not np.all(np.isfinite(p)):
        raise InputError(f"{what} contain {int((~np.isfinite(p)).any(1).sum())} non-finite points")
    return p


def _with_threads(method):
    """Run a ShapePrior method with `self.threads` torch threads (0: leave torch's setting)."""

    @functools.wraps(method)
    def run(self, *args, **kw):
        if self.threads <= 0:
            return method(self, *args, **kw)
        before = torch.get_num_threads()
        torch.set_num_threads(self.threads)
        try:
            return method(self, *args, **kw)
        finally:
            torch.set_num_threads(before)

    return run


def settings(cfg: PriorConfig) -> dict[str, Any]:
    """The ShapePrior keyword arguments a PriorConfig holds (every one: no default elsewhere)."""
    return dict(
        atol=cfg.atol,
        rtol=cfg.rtol,
        chunk=cfg.chunk,
        mass=cfg.mass,
        occupancy_tol=cfg.occupancy_tol,
        solver=cfg.solver,
        occupancy_solver=cfg.occupancy_solver,
        calibration_samples=cfg.calibration_samples,
        calibration_seed=cfg.calibration_seed,
        grid_eps=cfg.grid_eps,
        threads=cfg.threads,
    )


class ShapePrior:
    """Encode a measured cloud, then density, samples and occupancy of the completed shape."""

    def __init__(
        self,
        model,
        normalisation: tuple[np.ndarray, np.ndarray, float],
        *,
        atol: float,
        rtol: float,
        chunk: int,
        mass: float,
        occupancy_tol: float,
        solver: str,
        occupancy_solver: str,
        calibration_samples: int,
        calibration_seed: int,
        grid_eps: float,
        threads: int,
        card: dict,
    ):
        self.model = model.eval()
        self.R, self.mean, self.std = normalisation
        self.atol, self.rtol, self.chunk = atol, rtol, int(chunk)
        self.mass, self.occupancy_tol = mass, occupancy_tol
        for s in (solver, occupancy_solver):
            D.solver_options(s)  # a bad name fails here, not in the first prior run
        self.solver, self.occupancy_solver = solver, occupancy_solver
        self.calibration_samples, self.calibration_seed = calibration_samples, calibration_seed
        self.grid_eps, self.threads = grid_eps, int(threads)
        self.card = dict(card or {})
        self.last_grid_stats: dict = {}
        self._cal_cache: OrderedDict[bytes, tuple] = OrderedDict()

    # ---- construction -------------------------------------------------------------------------
    @classmethod
    def load(cls, weights: str | Path, *, dtype: str, normalisation=None, **kw) -> ShapePrior:
        """From an hfrecon weights file ('default' = the shipped aircraft prior) or an official
        PointFlow checkpoint (then pass `normalisation` = {'R_model_target', 'mean', 'std'}).
        `weights` and `dtype` come from the config (`prior.weights`, `prior.dtype`)."""
        path = resolve_weights(weights)
        if dtype not in _DTYPES:
            raise CheckpointError(f"prior dtype {dtype!r} unknown; use one of {sorted(_DTYPES)}")
        w = load_prior_weights(path, dtype=_DTYPES[dtype], normalisation=normalisation)
        card = {**w["card"], "weights": str(path)}
        opts = {
            k: w["calibration"][k]
            for k in ("calibration_samples", "calibration_seed")
            if k in w["calibration"]
        }
        return cls(w["model"], w["normalisation"], card=card, **{**opts, **kw})

    @classmethod
    def from_config(cls, cfg: PriorConfig, *, normalisation=None) -> ShapePrior:
        """From a `PriorConfig` (`normalisation` for an official PointFlow checkpoint)."""
        return cls.load(
            cfg.weights,
            dtype=cfg.dtype,
            normalisation=normalisation,
            **settings(cfg),
        )

    # ---- frames ---------------------------------------------------------------------------------
    def to_model(self, points_world: np.ndarray, target: TargetFrame) -> np.ndarray:
        """World (M, 3) -> model coordinates (M, 3)."""
        unit = target.to_target(points_world) / float(target.size[0])
        return (unit @ self.R.T - self.mean) / self.std

    def to_world(self, x_model: np.ndarray, target: TargetFrame) -> np.ndarray:
        """Model coordinates (M, 3) -> world (M, 3)."""
        unit = (np.asarray(x_model, np.float64) * self.std + self.mean) @ self.R
        return target.to_world(unit * float(target.size[0]))

    def log_scale(self, target: TargetFrame) -> float:
        """3 log(L std): metric log-density = model log-density - this."""
        return 3.0 * math.log(float(target.size[0]) * self.std)

    # ---- the contract ---------------------------------------------------------------------------
    @_with_threads
    def encode(self, points_world: np.ndarray, target: TargetFrame) -> np.ndarray:
        """Measured points (N, 3) world -> latent (zdim,) float64 (the encoder's mean)."""
        p = _points(points_world, "points to encode")
        if len(p) == 0:
            raise InputError("no points to encode; the prior needs measured target points")
        x = self.to_model(p, target)[None]
        return D.encode_mean(self.model, x)[0].double().numpy()

    def _latent(self, latent) -> np.ndarray:
        z = np.asarray(latent, np.float64).reshape(-1)
        if z.shape[0] != self.model.zdim or not np.all(np.isfinite(z)):
            raise InputError(f"latent must be {self.model.zdim} finite values, got {z.shape[0]}")
        return z

    def _model_logp(self, z, x_model, tol=None) -> np.ndarray:
        """log p in model units: the gate's solver (atol/rtol), or with `tol` P_g's."""
        atol, rtol = (self.atol, self.rtol) if tol is None else (tol, tol)
        method = self.solver if tol is None else self.occupancy_solver
        lp = D.log_density(
            self.model, z, x_model, atol=atol, rtol=rtol, chunk=self.chunk, method=method
        )
        return lp.double().numpy()

    @_with_threads
    def log_density(self, latent, points_world: np.ndarray, target: TargetFrame) -> np.ndarray:
        """Metric log-density (M,) of world points under the completed shape, in log(1/m^3)."""
        x = self.to_model(_points(points_world, "query points"), target)
        return self._model_logp(self._latent(latent), x) - self.log_scale(target)

    @_with_threads
    def sample(
        self, latent, n: int, target: TargetFrame, *, seed: int = 0, temperature: float = 1.0
    ) -> np.ndarray:
        """n completion samples (n, 3) world: Gaussian points (std `temperature`) decoded."""
        w = temperature * np.random.default_rng(seed).standard_normal((int(n), 3))
        x = D.decode_points(
            self.model,
            self._latent(latent),
            w,
            atol=self.atol,
            rtol=self.rtol,
            chunk=self.chunk,
            method=self.solver,
        )
        return self.to_world(x.double().numpy(), target)

    @_with_threads
    def calibration(self, latent) -> tuple[OccupancyCalibration, np.ndarray]:
        """(calibration, its samples (n, 3) in model coordinates) for a latent; cached."""
        z = self._latent(latent)
        key = z.tobytes()
        if key not in self._cal_cache:
            rng = np.random.default_rng(self.calibration_seed)
            w = rng.standard_normal((self.calibration_samples, 3))
            # at the P_g tolerance: the level's error is then as small as P_g's own
            tol = self.occupancy_tol
            x, lp = D.decode(
                self.model, z, w, atol=tol, rtol=tol, chunk=self.chunk, method=self.occupancy_solver
            )
            x = x.double().numpy()
            self._cal_cache[key] = (calibrate(lp.double().numpy(), self.mass), x, KDTree(x))
            while len(self._cal_cache) > 4:
                self._cal_cache.popitem(last=False)
        cal, x, _ = self._cal_cache[key]
        return cal, x

    @_with_threads
    def occupancy(self, latent, points_world: np.ndarray, target: TargetFrame) -> np.ndarray:
        """P_g (M,) in [0, 1] at world points: calibrated, monotone in the density."""
        cal, _ = self.calibration(latent)
        x = self.to_model(_points(points_world, "query points"), target)
        return cal(self._model_logp(self._latent(latent), x, self.occupancy_tol))

    @_with_threads
    def occupancy_grid(
        self, latent, spec: GridSpec, target: TargetFrame, *, dense: bool = False
    ) -> np.ndarray:
        """P_g on the cell centres of `spec`, (nx, ny, nz) float32; sparse unless `dense`."""
        cal, _ = self.calibration(latent)
        z = self._latent(latent)
        x = self.to_model(spec.centres(), target)
        if dense:
            p = cal(self._model_logp(z, x, self.occupancy_tol))
            self.last_grid_stats = dict(cells=len(x), evaluated=len(x), rounds=1)
            return p.reshape(spec.shape).astype(np.float32)
        tree = self._cal_cache[z.tobytes()][2]
        h_model = spec.resolution / (float(target.size[0]) * self.std)
        return self._sparse_grid(z, cal, tree, x, spec.shape, h_model)

    @_with_threads
    def occupancy_band(
        self,
        latent,
        spec: GridSpec,
        target: TargetFrame,
        focus_world: np.ndarray,
        *,
        coarse_resolution: float,
        band: float,
        grow: bool = True,
    ) -> np.ndarray:
        """P_g on the cell centres of `spec`, (nx, ny, nz) float32: the sparse grid at
        `coarse_resolution` interpolated, and the flow itself at the cells within `band` of the
        (N, 3) world points `focus_world` and, with `grow`, where the coarse P_g is not flat
        (`pg_grid.refine`; without it the band alone)."""
        from hfrecon.workspace import coarse_spec, upsample

        cal, _ = self.calibration(latent)
        z = self._latent(latent)
        cspec = coarse_spec(spec, coarse_resolution)
        coarse = self.occupancy_grid(latent, cspec, target)
        coarse_stats = dict(self.last_grid_stats)
        interpolated = upsample(coarse, cspec, spec).astype(np.float64)
        if cspec.resolution == spec.resolution:
            return interpolated.astype(np.float32)  # the coarse grid is the fine one
        x = self.to_model(spec.centres(), target)
        focus = pg_grid.focus_band(
            _points(focus_world, "focus points"), spec.origin, spec.resolution, spec.shape, band
        )
        p, stats = pg_grid.refine(
            lambda idx: cal(self._model_logp(z, x[idx], self.occupancy_tol)),
            interpolated,
            coarse,
            pg_grid.coarse_cell_index(spec.shape, spec.resolution, cspec.resolution),
            focus,
            tol=self.grid_eps,
            grow=grow,
        )
        stats["coarse_evaluated"] = coarse_stats.get("evaluated", 0)
        self.last_grid_stats = stats
        return p.astype(np.float32)

    @_with_threads
    def occupancy_adaptive(
        self,
        latent,
        spec: GridSpec,
        target: TargetFrame,
        *,
        stride: int | tuple[int, int, int],
        tol: float,
        screen: float,
        spread: float,
        order: float,
        axes: float,
        fine_tol: float,
        focus: np.ndarray | None = None,
        band: np.ndarray | None = None,
    ) -> np.ndarray:
        """P_g on the cell centres of `spec`, (nx, ny, nz) float32: the log-density on a lattice
        of every `stride`-th cell, tricubic, and finer lattices down to the cells in the blocks
        where the flow at their centres says the cubic misses by more than `tol`, and where the
        (shape) bool `focus` holds a cell (`pg_adaptive.refine`, the `prior.grid_*` settings);
        with a (shape) bool `band`, at cell resolution only there (coarser elsewhere)."""
        cal, _ = self.calibration(latent)
        z = self._latent(latent)
        origin, res = np.asarray(spec.origin, np.float64), float(spec.resolution)

        def logp(ijk: np.ndarray) -> np.ndarray:
            x = self.to_model(origin + ijk * res, target)
            return self._model_logp(z, x, self.occupancy_tol)

        def slope(lp: np.ndarray) -> np.ndarray:
            q = cal(lp)
            return q * (1.0 - q) / cal.width

        p, stats = pg_adaptive.refine(
            logp,
            cal,
            slope,
            spec.shape,
            stride=stride,
            tol=tol,
            screen=screen,
            spread=spread,
            order=order,
            axes=axes,
            fine_tol=fine_tol,
            focus=focus,
            band=band,
        )
        self.last_grid_stats = stats
        return p.astype(np.float32)

    def _sparse_grid(self, z, cal, tree, x, shape, h_model) -> np.ndarray:
        """Evaluate the flow only near the shape, growing the region until its rim is negligible.

        Start: cells within r0 of a calibration sample, r0 = max(3 x the samples' median
        nearest-neighbour spacing, 2 cell diagonals). Then, while any evaluated cell with
        P_g >= grid_eps touches an unevaluated one (26-neighbourhood), evaluate those neighbours
        too. At the end every unevaluated cell is fenced off by evaluated cells with P_g <
        grid_eps. It could still be above grid_eps only inside a separate high-density pocket that
        holds not one of the n samples: such a pocket holds a share of the mass below about 3/n
        (with 95% confidence) and is not part of the predicted shape. Unevaluated cells get 0.
        Against dense evaluation a cell then differs by < grid_eps (skipped) or by the solver's
        batch-to-batch difference (evaluated): none on a fixed grid (float rounding), up to
        0.02 with dopri5 at occupancy_tol 1e-3 (issue-18-speed-5.md).
        """
        spacing = float(np.median(tree.query(tree.data, k=2)[0][:, 1]))
        r0 = max(3.0 * spacing, 2.0 * math.sqrt(3.0) * h_model)
        dist, _ = tree.query(x, k=1, distance_upper_bound=r0)
        todo = np.isfinite(dist).reshape(shape)
        done = np.zeros(shape, bool)
        p = np.zeros(shape, np.float64)
        rounds = 0
        while todo.any():
            idx = np.flatnonzero(todo)
            p.flat[idx] = cal(self._model_logp(z, x[idx], self.occupancy_tol))
            done |= todo
            rounds += 1
            hot = done & (p >= self.grid_eps)
            todo = ndimage.binary_dilation(hot, np.ones((3, 3, 3), bool)) & ~done
        self.last_grid_stats = dict(
            cells=p.size, evaluated=int(done.sum()), rounds=rounds, r0_model=r0
        )
        return p.astype(np.float32)
