#!/usr/bin/env python3
"""What the hit counts do that the Hilbert map does not, in a noisy dive's fat shell (issue 16,
ninth pass): per band of distance to the true target surface (the cells of the target box that
are not within the seabed band), the mean hit count of a cell, the share that the counts read
occupied (P_c = 1 - exp(-hits / 3) > level: 3 hits or more at level 0.6), and the share that the
Hilbert-only grid reads occupied (> level), from a `suite.py prepare` cache.

    shell_counts.py CACHE DIVE [DIVE ...] [--level 0.6]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from scipy.spatial import KDTree

from hfrecon.truth import Truth
from hfrecon.types import GridSpec

BANDS = (0.0, 0.1, 0.2, 0.3, 0.5, 1.0)


def main() -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("cache", type=Path)
    ap.add_argument("dives", nargs="+")
    ap.add_argument("--level", type=float, default=0.6)
    a = ap.parse_args()
    for d in a.dives:
        c = np.load(a.cache / f"{d}.npz")
        meta = json.loads((a.cache / f"{d}.json").read_text())
        nx, ny, nz = (int(s) for s in c["shape"])
        spec = GridSpec(c["origin"], float(c["resolution"]), (nx, ny, nz))
        truth = Truth.load(Path(meta["truth"]))
        mask = c["mask"]
        centres = spec.centres().reshape(*spec.shape, 3)[mask]
        dist = KDTree(truth.surface_points).query(centres)[0]
        bed = np.asarray(truth.seabed.vertices)
        zb = bed[KDTree(bed[:, :2]).query(centres[:, :2])[1], 2]
        keep = centres[:, 2] - zb > 0.3  # off the seabed and its band
        hits = c["hit_counts"][mask]
        hits = -3.0 * np.log(np.clip(1.0 - hits, 1e-9, 1.0)) if hits.max() <= 1.0 else hits
        hil = c["hilbert"][mask]
        print(f"{d}: cells of the box 0.3 m or more above the seabed, by distance to the target")
        print("| distance m | cells | mean hits | hits >= 1 | counts occupied | Hilbert occupied |")
        print("|---|---|---|---|---|---|")
        edges = list(BANDS) + [np.inf]
        for lo, hi in zip(edges[:-1], edges[1:], strict=True):
            s = keep & (dist >= lo) & (dist < hi)
            if not s.any():
                continue
            occ_c = (1.0 - np.exp(-hits[s] / 3.0)) > a.level
            print(f"| {lo:g}-{hi:g} | {int(s.sum())} | {hits[s].mean():.2f} | "
                  f"{np.mean(hits[s] >= 1):.3f} | {occ_c.mean():.3f} | "
                  f"{np.mean(hil[s] > a.level):.3f} |")  # fmt: skip


if __name__ == "__main__":
    main()
