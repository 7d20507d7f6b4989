"""The cell metric (issue 16): the centres of the target-box cells above a threshold are the
prediction. Precision = share of predicted centres within tau of the true mesh; recall = share
of the true surface samples within tau of a predicted centre; tau = max(CELL_TAU_CELLS cells,
CELL_TAU_SHARE of the target length). Each method is scored at its best threshold on a
CELL_THRESHOLD_STEP lattice. Predicted centres nearer the seabed than the target and within tau
of it are left out (the seabed is truly occupied, not by the target). The ROC-AUC that goes with
it (positives = cells within one cell of the true surface, cells near the seabed left out) is
exactly the occupancy ROC-AUC, so it is reused, not recomputed."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from hfrecon.evaluation.metrics import TruthIndex, near_box
from hfrecon.types import GridSpec

CELL_TAU_CELLS = 2.0
CELL_TAU_SHARE = 0.02
CELL_THRESHOLD_STEP = 0.05
THRESHOLDS = np.round(np.arange(1, round(1 / CELL_THRESHOLD_STEP)) * CELL_THRESHOLD_STEP, 10)


def cell_tau(resolution: float, target_length: float) -> float:
    """The cell metric's tolerance, m."""
    return max(CELL_TAU_CELLS * resolution, CELL_TAU_SHARE * target_length)


def target_length(index: TruthIndex) -> float:
    """The target's length: the longest side of its box, else of its mesh's bounds."""
    size = np.asarray(index.truth.target_size, float)
    if np.all(np.isfinite(size)) and size.max() > 0:
        return float(size.max())
    v = index.truth.target.vertices
    return float(np.ptp(v, axis=0).max()) if len(v) else 0.0


@dataclass
class CellIndex:
    """What every method shares: the scored cells, their distances, and for each true surface
    sample the scored cells within tau of it."""

    cells: np.ndarray  # (C,) flat indices of the scored (target mask, not seabed) cells
    near_target: np.ndarray  # (C,) bool: centre within tau of the true mesh
    owner: np.ndarray  # (K,) true sample of each (sample, cell) pair within tau
    pos: np.ndarray  # (K,) position into `cells` of each pair's cell
    n_samples: int
    tau: float

    @classmethod
    def build(cls, index: TruthIndex, spec: GridSpec, mask: np.ndarray) -> CellIndex:
        """Distances from the target mask's cell centres to the truth."""
        from scipy.spatial import KDTree

        tau = cell_tau(spec.resolution, target_length(index))
        flat = np.flatnonzero(np.asarray(mask, bool).ravel())
        centres = spec.centres()[flat]
        d = np.full(len(centres), np.inf)  # only cells in the target's bounds + tau can be near
        box = near_box(centres, index.truth.target.vertices, tau)
        d[box] = index.target_dist(centres[box])
        keep = np.ones(len(centres), bool)
        slab = near_box(centres, index.truth.seabed.vertices, tau)
        keep[slab] = ~index.on_seabed(centres[slab], d[slab], tau)
        flat, centres, d = flat[keep], centres[keep], d[keep]
        m = len(index.truth.surface_points)
        owner = pos = np.zeros(0, np.int64)
        if len(centres):
            near = KDTree(centres).query_ball_point(index.truth.surface_points, r=tau)
            lens = np.fromiter((len(n) for n in near), np.int64, m)
            owner = np.repeat(np.arange(m), lens)
            pos = np.fromiter((i for n in near for i in n), np.int64, int(lens.sum()))
        return cls(flat, d <= tau, owner, pos, m, tau)


def cell_scores(grid: np.ndarray, ci: CellIndex) -> dict[str, Any]:
    """Best-threshold cell F-score of one grid (with its precision, recall and threshold)."""
    p = np.asarray(grid, np.float64).ravel()[ci.cells]
    # the highest P within tau of each true sample: recalled at threshold t iff above t
    best_near = np.full(ci.n_samples, -np.inf)
    np.maximum.at(best_near, ci.owner, p[ci.pos])
    rows = []
    for t in THRESHOLDS:
        pred = p > t
        n_pred = int(pred.sum())
        precision = float(ci.near_target[pred].mean()) if n_pred else 0.0
        recall = float((best_near > t).mean()) if len(best_near) else 0.0
        f = 2 * precision * recall / (precision + recall) if precision + recall > 0 else 0.0
        rows.append((f, float(t), precision, recall, n_pred))
    f, t, precision, recall, n_pred = max(rows, key=lambda r: r[0])  # first best on ties
    return {
        "fscore": f,
        "threshold": t,
        "precision": precision,
        "recall": recall,
        "predicted_cells": n_pred,
        "tau_m": ci.tau,
    }
