"""Issue 16, seventh pass: the prior where no other expert looked, read at cell resolution.

In a cell that neither the Hilbert map nor the mirror expert reached (both exactly 0.5), the
fused rule (`fusion.counts_x_fused`) can only lower P with the prior (`poe_x_prior` is 0.5 P_g
there), so the never-seen surface of a side pass stays below the mesh level whatever the prior
says. `prior_in_blind` lets the prior speak there as a log-odds expert, but only where its P_g
is at cell resolution (`ShapePrior.occupancy_band`: `cell` marks the cells the flow evaluated
exactly), sure (P_g >= `min_p`) and on the ridge of P_g itself (`meshing.ridge_thin` at
`ridge_sigma` cells, inside those cells): the 1 m P_g there is about a metre off the surface and
adds more false surface than true (docs/dev-notes/issue-16-band-7.md).

Measured offline only (`scripts/fusion_study/band.py`, `smix` rows of the note): not wired into
the pipeline, which keeps one P_g grid (the coarse one) today."""

from __future__ import annotations

import numpy as np

from hfrecon.errors import ConfigError

_UNKNOWN_TOL = 1e-6  # as fusion: the Hilbert map / mirror are exactly 0.5 where nothing came


def _logit(p: np.ndarray | float, eps: float = 1e-3) -> np.ndarray:
    q = np.clip(np.asarray(p, np.float64), eps, 1.0 - eps)
    return np.log(q / (1.0 - q))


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
) -> np.ndarray:
    """`fused` with P = max(P, sigmoid(logit floor + weight g logit P_g)) on the blind cells
    (`blind_cells`) that `cell` marks, where `pg_cell` >= `min_p` and on the ridge of `pg_cell`
    (`ridge_thin(pg_cell, level, ridge_sigma)`, its log-odds' ridge, restricted to those cells);
    g = `prior_weight` (the gate's; 0: `fused` unchanged). Float32, a new array."""
    if not 0.0 < floor < 1.0 or weight < 0 or not 0.5 <= min_p < 1.0:
        raise ConfigError(f"prior_in_blind: floor {floor}, weight {weight}, min_p {min_p}")
    out = np.array(fused, np.float32)
    if prior_weight <= 0 or weight == 0:
        return out
    pg = np.asarray(pg_cell, np.float32)
    where = blind_cells(grids, mask) & np.asarray(cell, bool) & (pg >= min_p)
    if not where.any():
        return out
    if ridge_sigma > 0:
        where &= on_prior_ridge(pg, where, ridge_sigma, level)
    return lift(out, where, pg, weight * prior_weight, floor)


def on_prior_ridge(pg: np.ndarray, where: np.ndarray, sigma: float, level: float) -> np.ndarray:
    """Cells of `where` on the ridge of P_g's log-odds (`meshing.ridge_thin` at `sigma` cells
    inside `where`) with P_g > 0.5."""
    from hfrecon.meshing import ridge_thin

    pg = np.asarray(pg, np.float32)
    thin = ridge_thin(pg, level, sigma, region=where, field=_logit(pg))
    return where & (thin == pg) & (pg > 0.5)


def lift(fused: np.ndarray, where: np.ndarray, pg: np.ndarray, gain: float, floor: float):
    """`fused` (float32, in place) with P = max(P, sigmoid(logit floor + gain logit P_g)) on
    `where`; returns it."""
    z = _logit(floor) + gain * _logit(np.asarray(pg, np.float32)[where])
    fused[where] = np.maximum(fused[where], (1.0 / (1.0 + np.exp(-z))).astype(np.float32))
    return fused
