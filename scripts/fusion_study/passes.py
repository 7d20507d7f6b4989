"""Issue 16 fusion study, fourth pass: the rays that crossed a cell without a return there, and
the variants' uses of them (and of the ridge field).

`attach_passes` replays a dive's log once (cached under RESULTS/_passes/<dive>.npz) and counts,
per cell of the dive's crop, the rays whose segment from the sonar to its hit crossed the cell
before `stop` metres short of the hit (each ray counts a cell once), with the hits as the
pipeline crops them (range limits). OctoMap's idea: a cell many rays went through without a
return is free, whatever a few noise hits in it say; `hfrecon.counts` ships the same tally."""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from hfrecon.counts import PassTally
from hfrecon.evaluation import baselines, runs

from .dives import Dive


def attach_passes(dive: Dive, run_dir: Path, cache: Path, stop: float, mirror: bool = True):
    """(crop) float64 passes per cell, mirrored passes added (the counts grid's mirror): the
    pipeline's own `PassTally` on the crop, fed the hits as the pipeline crops them (range
    limits, then the run's grid: every kept hit lies in it)."""
    path = cache / "_passes2" / f"{dive.name}-{stop:g}.npz"
    if not path.exists():
        t0 = time.perf_counter()
        run = runs.load_run(run_dir)
        cfg = runs.run_config(run)
        log = run.log_path
        assert log is not None and log.exists(), f"{run_dir}: the run's log is not there"
        lo, hi, n = cfg.workspace.min_range, cfg.workspace.max_range, cfg.max_frames
        frames = baselines.cropped(baselines.limited(runs.log_frames(log, cfg), n), lo, hi)
        tally = PassTally(dive.spec, stop, None)
        low, up = run.spec.lower, run.spec.lower + np.asarray(run.spec.shape) * run.spec.resolution
        for f in frames:
            pts = f.points_world()
            tally.add(f.origin_world, pts[np.all((pts >= low) & (pts < up), axis=1)])
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(path, passes=tally.passes(dive.spec))
        print(f"  {dive.name}: passes in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    p = np.asarray(np.load(path)["passes"], np.float64)
    return p + mirrored_cells(dive, p) if mirror else p


def mirrored_cells(dive: Dive, grid: np.ndarray) -> np.ndarray:
    """`grid` at the cell holding the mirror image of each cell centre (0 outside the crop)."""
    assert dive.M is not None
    spec = dive.spec
    src = spec.centres() @ dive.M[:3, :3].T + dive.M[:3, 3]
    idx = np.floor((src - spec.lower) / spec.resolution).astype(np.int64)
    ok = np.all((idx >= 0) & (idx < np.asarray(spec.shape)), axis=1)
    out = np.zeros(len(src))
    out[ok] = grid[tuple(idx[ok].T)]
    return out.reshape(spec.shape)


def subtract_passes(dive: Dive, passes: tuple, hits: np.ndarray) -> np.ndarray:
    """Variant `passes` = (stop, beta): hits -> max(hits - beta passes, 0); () -> hits."""
    if not passes:
        return hits
    assert dive.passes is not None, "score with the passes attached (study.py)"
    return np.maximum(hits - float(passes[1]) * dive.passes[float(passes[0])], 0.0)


def floor_counts(dive: Dive, spec: tuple, counts: np.ndarray, top: float, seen: np.ndarray):
    """Variant `pass_floor` = (stop, k, lo[, mode]): P_c raised to the cell's floor
    lo + (top - lo) exp(-passes / k) (hfrecon's `counts_x_fused_floor` with a "free" grid);
    mode "raw": unmirrored passes, "seen": only where the Hilbert map saw the cell."""
    assert dive.passes is not None, "score with the passes attached (study.py)"
    stop, k, lo = (float(x) for x in spec[:3])
    mode = spec[3] if len(spec) > 3 else ""
    e = np.exp(-dive.passes[(stop, "raw") if mode == "raw" else stop] / k)
    if mode == "seen":
        e = np.where(seen, e, 1.0)
    return np.maximum(counts, lo + (top - lo) * e).astype(np.float32)


def ridge_field(dive: Dive, fused: np.ndarray, kind: str) -> np.ndarray | None:
    """The field whose ridge a variant tests (None: P itself): "logit" (hfrecon's own,
    `meshing.ridge_space`), "hits", "sqrt_hits", "logit+k" (log-odds + k log(1 + hits))."""
    from hfrecon.meshing import ridge_field as space

    hits = dive.grids["hits"]
    if kind == "logit":
        return space(fused, "logit")
    if kind == "hits":
        return np.minimum(hits, 50.0)
    if kind.startswith("logit+"):
        logit = space(fused, "logit")
        assert logit is not None
        return logit + float(kind[6:]) * np.log1p(np.minimum(hits, 1e3))
    if kind == "sqrt_hits":
        return np.sqrt(np.minimum(hits, 50.0))
    return None
