"""Issue 16 fusion study: one suite dive's saved expert grids and its scorer.

A dive is a run folder of `hfrecon batch` whose `.fused.npz` holds every expert grid (hilbert,
prior, mirror, counts: `pipelines/counts.toml` writes all four). The grids are cropped to the
target box plus PAD cells (only the target mask is scored; the ridge test reaches 3 cells), and
scored with the functions `hfrecon evaluate` uses (`evaluate_grids`' per-grid block: the run's
Mesher at the run's level, surface F at 3 cells, cell F-score, occupancy ROC-AUC)."""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import tomllib

from hfrecon.evaluation import runs
from hfrecon.evaluation.cells import CellIndex, cell_scores
from hfrecon.evaluation.metrics import (
    BAND_CELLS,
    THRESHOLD_CELLS,
    TruthIndex,
    extract_surface,
    occupancy_scores,
    surface_band,
    surface_metrics,
)
from hfrecon.fusion import count_expert
from hfrecon.geometry import TargetFrame
from hfrecon.meshing import Mesher
from hfrecon.mirror import reflection
from hfrecon.truth import Truth
from hfrecon.types import GridSpec

PAD = 8  # cells kept around the target box (ridge: 3 for the smoothing, 2 for the Hessian, 1)
SAVED_SCALE = 3.0  # the count scale of the counts.toml runs
SATURATED = 1e3  # recovered count of a saturated cell (P_c = 1 in float32)
# the aircraft of `train` set aside for the suite: the logistic fits use only their dives
FIT_AIRCRAFT = ("t38", "c182", "e90")


@dataclass
class Dive:
    """Cropped expert grids of one run, and what scoring them needs."""

    name: str
    trajectory: str  # side-pass, orbit, lawnmower
    kind: str  # aircraft, ship, box
    spec: GridSpec
    mask: np.ndarray  # target mask on the crop
    grids: dict[str, np.ndarray]  # hilbert, prior, mirror (float32), hits (float64 counts)
    # and, where the run wrote it, "fused" (the grid the run meshed: the as-run check)
    mesher: Mesher
    level: float
    index: TruthIndex
    cells: CellIndex
    occupied: np.ndarray
    scored: np.ndarray
    prior_weight: float = 1.0  # the weight issue 17's gate gave the prior in this run
    count_scale: float = SAVED_SCALE  # the run's fusion.count_scale
    M: np.ndarray | None = None  # (4, 4) world reflection across the target's symmetry plane
    observed: np.ndarray | None = None  # cells a logged ray crossed (levers.attach_log)
    origins: np.ndarray | None = None  # (F, 3) the sonar's world positions, frame by frame
    passes: dict | None = None  # stop (m) -> rays through each cell without a return (passes.py)

    @property
    def fit(self) -> bool:
        """One of the dives the logistic fusion is fitted on."""
        return self.name.split("-")[0] in FIT_AIRCRAFT

    @property
    def side_pass(self) -> bool:
        """A side pass (the unseen-recall floor is on these)."""
        return self.trajectory == "side-pass"


def campaign_runs(campaign: Path) -> dict[str, dict[str, Any]]:
    """log stem -> the run's `simulate` table of a campaign file."""
    data = tomllib.loads(Path(campaign).read_text())
    return {Path(r["log"]).stem: r.get("simulate", {}) for r in data["run"]}


def _kind(mesh: str) -> str:
    return {"ship-hull": "ship", "box-structure": "box"}.get(mesh, "aircraft")


def hits_from_counts(p: np.ndarray, scale: float = SAVED_SCALE) -> np.ndarray:
    """The hit counts behind a saved count expert (P_c = 1 - exp(-n / scale), float32); checked.
    Saturated cells (P_c = 1 in float32: n > ~17 scale) come back as SATURATED; every scale up to
    `scale` * 2.4 still reads them as P_c >= 0.999, the rules' clip, so re-fusing is exact."""
    p64 = np.asarray(p, np.float64)
    n = np.rint(-scale * np.log(np.clip(1.0 - p64, 1e-300, 1.0)))
    n = np.where(np.asarray(p, np.float32) >= 1.0, SATURATED, n)
    if not np.array_equal(count_expert(n, scale), np.asarray(p, np.float32)):
        raise ValueError(f"the saved counts grid is not 1 - exp(-n / {scale}) of whole counts")
    return n


def load_dive(run_dir: Path, simulate: dict[str, Any]) -> Dive:
    """Read a run folder (with a counts grid), crop it to the target box + PAD, index the truth."""
    run = runs.load_run(run_dir)
    cfg = runs.run_config(run)
    truth = Truth.load(runs.default_truth_path(run))
    where = np.argwhere(run.target_mask)
    lo = np.maximum(where.min(axis=0) - PAD, 0)
    hi = np.minimum(where.max(axis=0) + 1 + PAD, np.asarray(run.spec.shape))
    sl = tuple(slice(int(a), int(b)) for a, b in zip(lo, hi, strict=True))
    spec = GridSpec(
        run.spec.origin + lo * run.spec.resolution,
        run.spec.resolution,
        tuple(int(b - a) for a, b in zip(lo, hi, strict=True)),  # pyright: ignore[reportArgumentType]
    )
    mask = np.ascontiguousarray(run.target_mask[sl])
    grids: dict[str, np.ndarray] = {
        k: np.ascontiguousarray(run.grids[k][sl]) for k in ("hilbert", "prior", "mirror")
    }
    scale = float(cfg.fusion.count_scale)  # the run's own (the config it wrote is complete)
    grids["hits"] = hits_from_counts(run.grids["counts"][sl], scale)
    if "fused" in run.grids:
        grids["fused"] = np.ascontiguousarray(run.grids["fused"][sl])
    gate = (run.summary.get("prior_gate") or {}).get("final") or {}
    mesher = Mesher.from_config(cfg.meshing)
    occupied, ignored = surface_band(truth, spec, mask, BAND_CELLS)
    index = TruthIndex.build(truth)
    return Dive(
        name=run_dir.name,
        trajectory=str(simulate.get("trajectory", "?")),
        kind=_kind(str(simulate.get("mesh", ""))),
        spec=spec,
        mask=mask,
        grids=grids,
        mesher=replace(mesher, ridge=False),  # a variant thins (or not) before scoring
        level=float(cfg.meshing.level),
        index=index,
        cells=CellIndex.build(index, spec, mask),
        occupied=occupied,
        scored=mask & ~ignored,
        prior_weight=float(gate.get("weight", 1.0)),
        count_scale=scale,
        M=None if run.T_world_target is None else reflection(
            TargetFrame(run.T_world_target, np.ones(3)),
            cfg.target.symmetry_normal, cfg.target.symmetry_offset),
    )  # fmt: skip


def score(dive: Dive, grid: np.ndarray) -> dict[str, float]:
    """`hfrecon evaluate`'s numbers for one fused grid (the grid meshed and written)."""
    spec = dive.spec
    tau = THRESHOLD_CELLS * spec.resolution
    occ = occupancy_scores(grid[dive.scored], dive.occupied[dive.scored])
    mesh = extract_surface(grid, spec, dive.mask, dive.level, dive.mesher)
    surf = surface_metrics(mesh, dive.index, tau, spacing=spec.resolution)
    cell = cell_scores(grid, dive.cells)
    extra: dict[str, float] = {}
    if dive.observed is not None:  # evaluate's occluded false positives (its own function)
        from hfrecon.evaluation.observed import occluded_false_positives

        ignored = dive.mask & ~dive.scored
        occl = dive.mask & ~dive.observed
        fp = occluded_false_positives(grid, occl, dive.occupied, ignored, spec.resolution,
                                      dive.level)  # fmt: skip
        extra["occluded_fp"] = float(fp["fp_cells"])
    return extra | {
        "f": float(surf["fscore"] or 0.0),
        "cell_f": float(cell["fscore"]),
        "auc": float(occ["roc_auc"] or 0.0),
        "unseen_recall": float(surf["unseen"]["recall"] or 0.0),
        "seen_f": float(surf["seen"]["fscore"] or 0.0),
        "unseen_f": float(surf["unseen"]["fscore"] or 0.0),
        "precision": float(surf["precision"] or 0.0),
        "recall": float(surf["recall"] or 0.0),
    }
