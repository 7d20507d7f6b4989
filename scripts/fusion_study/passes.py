"""Issue 16 fusion study, fourth pass: the rays that crossed a cell without a return there.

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
