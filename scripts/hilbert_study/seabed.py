#!/usr/bin/env python3
"""A seabed-aware reading of the Hilbert-only grid (issue 16, seventh pass), screened offline on a
default run's grids: the map's fat shell around the seabed hits puts high P on the cells below
the seabed (on c172-orbit-noisy the negatives below the seabed read P 0.66 on average, the true
surface 0.61), which costs the Hilbert-only ROC-AUC against hit counts. The seabed is the
mirror's estimate (`mirror.seabed_height`, on the run's untempered grid); cells whose centre lies
more than CUT m below it read `floor`. Scored with `evaluate_grids` (the run's mesher, the
Hilbert-grid observed fallback: F and ROC-AUC do not depend on it).

    seabed.py RUNS OUT.json T CUT[,CUT] FLOOR [DIVE ...]
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from hfrecon import mirror
from hfrecon.evaluation import runs
from hfrecon.evaluation.scoring import evaluate_grids
from hfrecon.geometry import TargetFrame
from hfrecon.meshing import Mesher
from hfrecon.truth import Truth


class _Grid:
    """Nearest-cell queries of a grid (the map as the run wrote it)."""

    def __init__(self, spec, grid):
        self.spec, self.grid = spec, grid

    def query(self, points):
        ijk = np.floor((np.asarray(points) - self.spec.origin) / self.spec.resolution).astype(int)
        inside = np.all((ijk >= 0) & (ijk < np.array(self.spec.shape)), axis=1)
        out = np.full(len(ijk), 0.5)
        i = ijk[inside]
        out[inside] = self.grid[i[:, 0], i[:, 1], i[:, 2]]
        return out


def _temper(p, T):
    q = np.clip(p.astype(np.float64), 1e-7, 1 - 1e-7)
    out = (1 / (1 + np.exp(-np.log(q / (1 - q)) / T))).astype(np.float32)
    out[p == 0.5] = 0.5
    return out


def main(argv: list[str]) -> None:
    if len(argv) < 4:
        raise SystemExit(__doc__)
    runs_dir, out, T = Path(argv[0]), Path(argv[1]), float(argv[2])
    cuts, floor = [float(c) for c in argv[3].split(",")], float(argv[4])
    res = json.loads(out.read_text()) if out.exists() else {}
    dives = argv[5:] or sorted(p.parent.name for p in runs_dir.glob("*/*.eval.json"))
    for d in dives:
        if d in res:
            continue
        run = runs.load_run(runs_dir / d)
        cfg = runs.run_config(run)
        truth = Truth.load(runs.default_truth_path(run))
        size = np.load(runs_dir / d / f"{d}.fused.npz")["target_size"]
        target = TargetFrame(np.asarray(run.T_world_target, float), np.asarray(size, float))
        h = run.grids["hilbert"]
        sea = mirror.seabed_height(_Grid(run.spec, h), target, run.spec.resolution)
        z = run.spec.centres()[:, 2].reshape(h.shape)
        grids = {"hilbert": _temper(h, T)}
        for slot, cut in zip(("prior", "mirror", "fused"), cuts, strict=False):
            g = grids["hilbert"].copy()
            if sea is not None:
                g[z < sea - cut] = floor
            grids[slot] = g
        rg = runs.RunGrids(runs_dir / d, d, run.spec, grids, run.target_mask)
        ev = evaluate_grids(rg, truth, level=float(cfg.meshing.level),
                            mesher=Mesher.from_config(cfg.meshing))  # fmt: skip
        m = ev.report["methods"]
        counts = json.loads((runs_dir / d / f"{d}.eval.json").read_text())["methods"]["hit_counts"]
        res[d] = {
            "seabed": sea,
            "hit_counts": [counts["surface"]["fscore"], counts["occupancy"]["roc_auc"]],
        }
        res[d] |= {k: [m[k]["surface"]["fscore"], m[k]["occupancy"]["roc_auc"]] for k in grids}
        out.write_text(json.dumps(res, indent=1))
        print(d, {k: np.round(v, 3).tolist() for k, v in res[d].items() if k != "seabed"},
              "seabed", sea, flush=True)  # fmt: skip


if __name__ == "__main__":
    main(sys.argv[1:])
