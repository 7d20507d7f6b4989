#!/usr/bin/env python3
"""Per suite dive, the share of the unseen true surface that lies near the seabed (issue 16,
ninth pass): the truth's surface points that are not seen, by height above the nearest seabed
vertex (within 0.15 m, and 0.15-0.45 m: where the mirror's seabed floor decides).

    bottom.py [SUITE_DIR]   (default /work/main/work/suite-dev)
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from scipy.spatial import KDTree


def main() -> None:
    suite = Path(sys.argv[1] if len(sys.argv) > 1 else "/work/main/work/suite-dev")
    for f in sorted(suite.glob("*.truth.npz")):
        t = np.load(f)
        p, unseen, bed = t["surface_points"], ~t["seen"].astype(bool), t["seabed_vertices"]
        h = p[:, 2] - bed[KDTree(bed[:, :2]).query(p[:, :2])[1], 2]
        n = max(int(unseen.sum()), 1)
        near, band = unseen & (h < 0.15), unseen & (h >= 0.15) & (h < 0.45)
        print(f"{f.name.removesuffix('.truth.npz'):26s} unseen {unseen.sum():5d}  "
              f"<0.15 m {near.sum() / n:.3f}  0.15-0.45 m {band.sum() / n:.3f}")  # fmt: skip


if __name__ == "__main__":
    main()
