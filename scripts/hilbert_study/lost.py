#!/usr/bin/env python3
"""Which unseen true surface points one run recalls and another does not, by height above the
seabed (issue 16, ninth pass). A proxy of `evaluate`'s recall: a point counts as recalled where
a fused cell > 0.6 of the target mask lies within 0.3 m of it.

    lost.py DIVE BASE_RUNS OTHER_RUNS
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from scipy.spatial import KDTree

SUITE = Path("/work/main/work/suite-dev")


def main() -> None:
    d, runs = sys.argv[1], sys.argv[2:4]
    t = np.load(SUITE / f"{d}.truth.npz")
    p, unseen, bed = t["surface_points"], ~t["seen"].astype(bool), t["seabed_vertices"]
    h = p[:, 2] - bed[KDTree(bed[:, :2]).query(p[:, :2])[1], 2]
    rec = []
    for r in runs:
        a = np.load(Path(r) / d / f"{d}.fused.npz")
        cells = a["origin"] + float(a["resolution"]) * np.argwhere(
            (a["fused"] > 0.6) & a["target_mask"]
        )
        rec.append(KDTree(cells).query(p)[0] <= 0.3)
    lost, gain = unseen & rec[0] & ~rec[1], unseen & ~rec[0] & rec[1]
    print(d, "unseen", int(unseen.sum()), "recalled", [int((unseen & r).sum()) for r in rec],
          "lost", int(lost.sum()), "gained", int(gain.sum()))  # fmt: skip
    for lo, hi in ((-9.0, 0.15), (0.15, 0.45), (0.45, 1.0), (1.0, 99.0)):
        s = (h >= lo) & (h < hi)
        print(
            f"  height {lo:g}..{hi:g} m: lost {int((lost & s).sum())}, "
            f"gained {int((gain & s).sum())}"
        )


if __name__ == "__main__":
    main()
