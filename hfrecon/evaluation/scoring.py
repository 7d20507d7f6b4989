"""Scoring one run: every grid of the run folder and the baselines built from its log, against
the ground truth (occupancy, surface, occluded false positives, cell metric)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

import hfrecon.evaluation.baselines as baselines
import hfrecon.evaluation.runs as runs
from hfrecon.errors import InputError
from hfrecon.evaluation.cells import CellIndex, cell_scores
from hfrecon.evaluation.metrics import (
    BAND_CELLS,
    LEVEL,
    THRESHOLD_CELLS,
    UNKNOWN_EPS,
    TruthIndex,
    extract_surface,
    occupancy_scores,
    raw_surface,
    surface_band,
    surface_metrics,
)
from hfrecon.evaluation.observed import (
    observed_from_hilbert,
    observed_mask,
    occluded_false_positives,
)
from hfrecon.evaluation.runs import RunGrids
from hfrecon.truth import Truth

if TYPE_CHECKING:
    from hfrecon.meshing import Mesher

REPORT_FORMAT = "hfrecon-eval/2"  # 2: baselines, the cell metric, the mesh `process` writes
METHOD_ORDER = (
    "hilbert",
    "prior",
    "mirror",
    "counts",
    "fused",
    "octomap",
    "hit_counts",
    "hits_mirror",
)
METHOD_LABELS = {
    "hilbert": "Hilbert-only",
    "prior": "prior-only",
    "mirror": "mirror-only",
    "counts": "count expert",
    "fused": "fused",
    "octomap": "OctoMap",
    "hit_counts": "hit counts",
    "hits_mirror": "hits + mirror",
}
# progress(phase, done, total): phases "log" (frames read), "octomap" (frames), "score" (grids)
Progress = Callable[[str, int, int | None], None]


@dataclass
class Evaluation:
    """Everything one evaluation produced: the JSON-able report and what the plots need."""

    report: dict[str, Any]
    run: RunGrids
    truth: Truth
    occupied: np.ndarray  # (nx, ny, nz) bool true band
    occluded: np.ndarray  # (nx, ny, nz) bool
    roc: dict[str, tuple[np.ndarray, np.ndarray]]  # method -> (fpr, tpr)


def evaluate_grids(
    run: RunGrids,
    truth: Truth,
    *,
    observed: np.ndarray | None = None,
    threshold_m: float | None = None,
    level: float = LEVEL,
    band_cells: float = BAND_CELLS,
    mesher: Mesher,
    progress: Progress | None = None,
) -> Evaluation:
    """Score every grid of `run` against `truth`; `observed` None -> the Hilbert-map fallback.
    Surfaces are `mesher`'s (the run's) target meshes at `level`."""
    spec, mask = run.spec, run.target_mask
    tau = float(threshold_m) if threshold_m else THRESHOLD_CELLS * spec.resolution
    occupied, ignored = surface_band(truth, spec, mask, band_cells)
    observed_from = "rays"
    if observed is None:
        if "hilbert" not in run.grids:
            raise InputError(
                f"{run.run_dir}: no log to ray-cast and no hilbert grid to fall back on"
            )
        observed, observed_from = observed_from_hilbert(run.grids["hilbert"]), "hilbert"
    occluded = mask & ~observed
    index = TruthIndex.build(truth)
    cells = CellIndex.build(index, spec, mask)
    scored = mask & ~ignored
    methods: dict[str, Any] = {}
    roc: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    names = [n for n in METHOD_ORDER if n in run.grids]
    for done, name in enumerate(names):
        if progress is not None:
            progress("score", done, len(names))
        grid = run.grids[name]
        inside = grid[mask]
        if len(inside) and float(inside.max()) - float(inside.min()) < UNKNOWN_EPS:
            methods[name] = {"skipped": f"constant grid ({float(inside.min()):.3g})"}
            continue
        occ = occupancy_scores(grid[scored], occupied[scored])
        curve = occ.pop("roc")
        if curve is not None:
            roc[name] = curve
        mesh = extract_surface(grid, spec, mask, level, mesher)
        methods[name] = {
            "label": METHOD_LABELS[name],
            "occupancy": occ,
            "surface": surface_metrics(mesh, index, tau, spacing=spec.resolution),
            "surface_raw": _headline(
                surface_metrics(raw_surface(grid, spec, mask, level), index, tau, spec.resolution)
            ),
            "cell": cell_scores(grid, cells) | {"roc_auc": occ["roc_auc"]},
            "occluded": occluded_false_positives(
                grid, occluded, occupied, ignored, spec.resolution, level
            ),
        }
    if progress is not None:
        progress("score", len(names), len(names))
    report = {
        "format": REPORT_FORMAT,
        "run": {"dir": str(run.run_dir), "stem": run.stem,
                "log": str(run.log_path) if run.log_path else None},
        "settings": {
            "threshold_m": tau, "level": level, "band_m": band_cells * spec.resolution,
            "resolution": spec.resolution, "observed_from": observed_from,
            "unknown_is_occupied": False, "cell_tau_m": cells.tau,
            "hit_scale": baselines.HIT_SCALE,
        },
        "counts": {
            "target_cells": int(mask.sum()), "band_cells": int(occupied.sum()),
            "ignored_cells": int(ignored.sum()), "observed_cells": int((mask & observed).sum()),
            "occluded_cells": int(occluded.sum()),
            "surface_points": int(len(truth.surface_points)), "seen_points": int(truth.seen.sum()),
        },
        "methods": methods,
    }  # fmt: skip
    return Evaluation(report, run, truth, occupied, occluded, roc)


def _headline(surface: dict[str, Any]) -> dict[str, Any]:
    keys = ("fscore", "precision", "recall", "chamfer_m", "mesh_faces")
    return {k: surface[k] for k in keys} | {"unseen_fscore": surface["unseen"]["fscore"]}


def _frames_total(run: RunGrids, max_frames: int | None) -> int | None:
    n = (run.summary.get("counts") or {}).get("frames")
    n = int(n) if isinstance(n, int | float) else None
    if max_frames is not None:
        n = max_frames if n is None else min(n, max_frames)
    return n


def evaluate_run(
    run_dir: Path,
    truth_path: Path | None = None,
    *,
    octomap: bool = False,
    baselines_from_log: bool = True,
    threshold_m: float | None = None,
    level: float | None = None,
    progress: Progress | None = None,
) -> Evaluation:
    """Load a run folder and its truth, read the log once for the observed cells and the hit
    count baselines (plus once more for OctoMap when asked), score all (surfaces = the target
    mesh `process` writes, at `level`, default the run's `meshing.level`)."""
    from hfrecon.meshing import Mesher

    run = runs.load_run(run_dir)
    truth_path = Path(truth_path) if truth_path else runs.default_truth_path(run)
    truth = Truth.load(truth_path)
    cfg = runs.run_config(run)
    log = run.log_path
    lo, hi, n = cfg.workspace.min_range, cfg.workspace.max_range, cfg.max_frames
    total = _frames_total(run, n)
    observed = None
    if log is not None and log.exists():

        def report(phase: str) -> baselines.Progress | None:
            if progress is None:
                return None
            call = progress
            return lambda i: call(phase, i, total)

        counter = None
        frames = baselines.cropped(
            baselines.limited(runs.log_frames(log, cfg), n, report("log")), lo, hi
        )
        if baselines_from_log:
            T = run.T_world_target
            if T is None:
                from hfrecon.geometry import TargetFrame

                t = cfg.target
                T = TargetFrame.from_pose(t.center, t.rpy_deg, t.size).T_world_target
            counter = baselines.HitCounter(run.spec, baselines.symmetry_transform(T, cfg.target))
            frames = counter.watch(frames)
        observed = observed_mask(frames, run.spec)
        if counter is not None:
            run.grids.update(counter.grids())
        if octomap:
            again = runs.log_frames(log, cfg)
            run.grids["octomap"] = baselines.octomap(
                baselines.cropped(baselines.limited(again, n, report("octomap")), lo, hi),
                run.spec,
            )
    elif octomap:
        raise InputError(f"--octomap needs the run's log, but {log} is not there")
    level = float(level) if level is not None else float(cfg.meshing.level)
    mesher = Mesher.from_config(cfg.meshing)
    ev = evaluate_grids(
        run, truth, observed=observed, threshold_m=threshold_m, level=level, mesher=mesher,
        progress=progress,
    )  # fmt: skip
    ev.report["run"]["truth"] = str(truth_path)
    return ev
