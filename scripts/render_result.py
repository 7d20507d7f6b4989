"""Render a run's grids next to the ground truth, for the README.

    python3 scripts/render_result.py RUN_DIR TRUTH.npz OUT.png

Rows: top view, and the side the sonar looked at against the far side. Columns: each grid of the
run (cells inside the target box at P > 0.5, coloured by P), then the true surface with its seen
part dark and its never-seen part light.
"""

from __future__ import annotations

import io
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from hfrecon.atomic import write_bytes
from hfrecon.geometry import TargetFrame
from hfrecon.io.run_folder import RunPaths
from hfrecon.truth import Truth

TITLES = {
    "hilbert": "Hilbert map P_h",
    "prior": "flow prior P_g",
    "mirror": "mirror expert P_m",
    "fused": "fused",
}


def occupied(npz, name: str, target: TargetFrame) -> tuple[np.ndarray, np.ndarray]:
    """Target-frame centres (K, 3) and probabilities (K,) of the cells at P > 0.5 in the box."""
    grid = npz[name]
    keep = (grid > 0.5) & npz["target_mask"]  # 0.5 is "unknown", not occupied
    idx = np.argwhere(keep)
    centres = npz["origin"] + idx * float(npz["resolution"])
    return target.to_target(centres), grid[keep]


def main(run_dir: str, truth_path: str, out: str) -> None:
    run = Path(run_dir)
    npz = np.load(RunPaths.find(run).npz)
    truth = Truth.load(Path(truth_path))
    target = TargetFrame(truth.T_world_target, truth.target_size)
    names = [n for n in ("hilbert", "prior", "mirror", "fused") if n in npz.files]
    surface = target.to_target(truth.surface_points)
    seen = truth.seen
    views = [("top view (x fwd, y port)", 0, 1), ("side view (x fwd, z up)", 0, 2)]
    fig, axes = plt.subplots(
        len(views), len(names) + 1, figsize=(4.2 * (len(names) + 1), 6.2), squeeze=False
    )
    for col, name in enumerate(names):
        pts, p = occupied(npz, name, target)
        order = np.argsort(p)
        for row, (label, a, b) in enumerate(views):
            ax = axes[row, col]
            ax.scatter(surface[:, a], surface[:, b], s=0.2, c="0.85", rasterized=True)
            ax.scatter(
                pts[order, a],
                pts[order, b],
                s=0.6,
                c=p[order],
                cmap="viridis",
                vmin=0.5,
                vmax=1.0,
                rasterized=True,
            )
            ax.set_aspect("equal")
            ax.set_title(f"{TITLES.get(name, name)}\n{label}" if row == 0 else label, fontsize=9)
    for row, (label, a, b) in enumerate(views):
        ax = axes[row, -1]
        ax.scatter(surface[~seen, a], surface[~seen, b], s=0.3, c="tab:orange", rasterized=True)
        ax.scatter(surface[seen, a], surface[seen, b], s=0.3, c="tab:blue", rasterized=True)
        ax.set_aspect("equal")
        ax.set_title(
            ("truth: seen (blue), never seen (orange)\n" if row == 0 else "") + label, fontsize=9
        )
    fig.suptitle(f"{run.name}: cells at P > 0.5 inside the target box (target frame, m)")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    write_bytes(Path(out), buf.getvalue())


if __name__ == "__main__":
    if len(sys.argv) != 4:
        sys.exit(__doc__)
    main(*sys.argv[1:])
