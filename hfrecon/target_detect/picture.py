"""The detection's picture: top and side views of the measured points with the box and the
plane of symmetry."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hfrecon.geometry import rpy_matrix
from hfrecon.target_detect.fit import Detection


def _corners(det: Detection) -> np.ndarray:
    half = np.asarray(det.size) / 2
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    return (signs * half) @ rpy_matrix(det.rpy_deg).T + np.asarray(det.center)


def save_picture(det: Detection, path: Path, title: str) -> None:
    """Write the PNG atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from hfrecon.atomic import atomic_path

    R = rpy_matrix(det.rpy_deg)
    c = np.asarray(det.center)
    cl = det.points[:: max(1, len(det.points) // 20000)]
    sb = det.seabed_points
    corners = _corners(det)
    edges = [(i, j) for i in range(8) for j in range(i + 1, 8) if bin(i ^ j).count("1") == 1]
    fig, axes = plt.subplots(1, 2, figsize=(13, 5.5))
    for ax, (a, b), name in zip(axes, ((0, 1), (0, 2)), ("top (x, y)", "side (x, z)"), strict=True):
        ax.scatter(sb[:, a], sb[:, b], s=0.3, c="0.75", label="seabed")
        ax.scatter(cl[:, a], cl[:, b], s=0.5, c=cl[:, 2], cmap="viridis", label="target")
        for i, j in edges:
            ax.plot(corners[[i, j], a], corners[[i, j], b], c="tab:red", lw=1)
        # the plane of symmetry: its line through the centre along the target's x axis
        half = det.size[0] / 2 * 1.2
        ends = c + np.outer([-half, half], R[:, 0])
        ax.plot(ends[:, a], ends[:, b], "--", c="tab:orange", lw=1.5, label="symmetry plane")
        if det.nose_tail == "resolved":  # the nose: the likelihood and the taper agree
            tip = c + R[:, 0] * det.size[0] / 2
            ax.annotate("nose", tip[[a, b]], c[[a, b]], arrowprops=dict(arrowstyle="<-", lw=1.5))
        ax.set_title(name)
        ax.set_aspect("equal")
        lo, hi = corners.min(axis=0) - 3, corners.max(axis=0) + 3
        ax.set_xlim(lo[a], hi[a])
        ax.set_ylim(lo[b], hi[b])
    axes[0].legend(loc="upper right", markerscale=10, fontsize=8)
    nose = "nose/tail: " + (
        "resolved: likelihood and taper agree (arrow)"
        if det.nose_tail == "resolved"
        else "ambiguous"
    )
    fig.suptitle(f"{title}\n{nose}", fontsize=10)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=90, format="png")
    plt.close(fig)
