#!/usr/bin/env python3
"""Where a grid's surface lies against the truth (issue 16, eleventh pass): the points of the
surface `evaluate` extracts (level 0.6) from a `suite.py prepare` cache's grid (or a
`suite.py variant --save` folder's), split by height above the nearest seabed vertex, and how
many of them lie more than 0.3 m (the F-score's tau) from the true target surface.

    fp_where.py CACHE DIVE [GRID ...] [--grids SAVED]   (GRID: hilbert, hit_counts, fused, ...)
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from scipy.spatial import KDTree

from hfrecon.config import PipelineConfig
from hfrecon.evaluation.metrics import extract_surface
from hfrecon.meshing import Mesher
from hfrecon.truth import Truth
from hfrecon.types import GridSpec

BANDS = ((-np.inf, 0.15), (0.15, 0.3), (0.3, np.inf))


def main() -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("cache", type=Path)
    ap.add_argument("dive")
    ap.add_argument("grids", nargs="*", default=["hilbert", "hit_counts"])
    ap.add_argument("--grids", dest="saved", type=Path, default=None)
    a = ap.parse_args()
    c = np.load(a.cache / f"{a.dive}.npz")
    meta = json.loads((a.cache / f"{a.dive}.json").read_text())
    cfg = PipelineConfig.model_validate(meta["config"])
    spec = GridSpec(c["origin"], float(c["resolution"]), tuple(int(s) for s in c["shape"]))  # pyright: ignore[reportArgumentType]
    truth = Truth.load(Path(meta["truth"]))
    bed = np.asarray(truth.seabed.vertices)
    tree, bed_xy = KDTree(truth.surface_points), KDTree(bed[:, :2])
    saved = np.load(a.saved / f"{a.dive}.npz") if a.saved else {}
    print(f"{a.dive}: surface points (level {cfg.meshing.level}) by height above the seabed")
    heads = " | ".join(f"height {lo:g}-{hi:g} m: points / far" for lo, hi in BANDS)
    print(f"| grid | points | > 0.3 m from the target | {heads} |")
    print("|---" * (3 + len(BANDS)) + "|")
    for k in a.grids:
        grid = saved[k] if k in saved else c[k]
        pts = extract_surface(
            grid, spec, c["mask"], cfg.meshing.level, Mesher.from_config(cfg.meshing)
        )
        pts = np.asarray(getattr(pts, "vertices", pts))
        far = tree.query(pts)[0] > 0.3
        zb = pts[:, 2] - bed[bed_xy.query(pts[:, :2])[1], 2]
        cells = []
        for lo, hi in BANDS:
            band = (zb >= lo) & (zb < hi)
            cells.append(f"{int(band.sum())} / {int((band & far).sum())}")
        print(f"| {k} | {len(pts)} | {far.mean():.3f} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
