#!/usr/bin/env python3
"""How well a blurred, weighted thin Hilbert map reads like the fat one (issue 16, sixth pass).

Per dive, on the target box's cells both maps know: the least-squares weight w with
logit P_fat ~ w * (G_sigma * logit P_thin), the correlation of the two, and the IoU of their
0.6 regions, for a few blurs sigma (cells). The weight and blur are what `fusion.hilbert_weight`
and `fusion.expert_blur_cells` would need for the fusion to read the thin map as the fat one.

    fitblur.py FAT_RUNS THIN_GRIDS DIVE ...   # FAT_RUNS/<d>/<d>.fused.npz, THIN_GRIDS/<d>.npz
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from scipy.ndimage import gaussian_filter

SIGMAS = (0.0, 1.0, 1.5, 2.0)


def _logit(p: np.ndarray) -> np.ndarray:
    q = np.clip(p.astype(np.float64), 1e-7, 1 - 1e-7)
    return np.log(q / (1 - q))


def fit(fat_runs: Path, thin_grids: Path, d: str) -> str:
    fat = np.load(fat_runs / d / f"{d}.fused.npz")
    thin = np.load(thin_grids / f"{d}.npz")
    zf, zt = _logit(fat["hilbert"]), _logit(thin["hilbert"])
    known = (fat["hilbert"] != 0.5) & (thin["hilbert"] != 0.5) & fat["target_mask"]
    out = []
    for s in SIGMAS:
        zb = gaussian_filter(zt, s, mode="nearest", truncate=4.0) if s else zt
        x, y = zb[known], zf[known]
        w = float(x @ y / (x @ x))
        r = float(np.corrcoef(x, y)[0, 1])
        a, b = w * x > np.log(1.5), y > np.log(1.5)
        iou = (a & b).sum() / max((a | b).sum(), 1)
        out.append(f"sigma {s:g}: w {w:.2f} r {r:.3f} IoU(0.6) {iou:.2f}")
    return f"{d} " + " | ".join(out)


def main(argv: list[str]) -> None:
    if len(argv) < 3:
        raise SystemExit(__doc__)
    for d in argv[2:]:
        print(fit(Path(argv[0]), Path(argv[1]), d), flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
