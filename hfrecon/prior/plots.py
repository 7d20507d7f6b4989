"""Figures of the shape prior's commands: the training loss curve and completion panels.
matplotlib (Agg) draws into an atomic file (hfrecon.atomic)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hfrecon.atomic import atomic_open


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> None:
    plt = _pyplot()
    try:
        with atomic_open(path) as f:
            fig.savefig(f, format="png", dpi=110)
    finally:
        plt.close(fig)


def plot_losses(losses: list[float], path: Path) -> None:
    """Loss curve PNG (raw and smoothed)."""
    plt = _pyplot()
    y = np.asarray(losses)
    k = max(1, len(y) // 50)
    smooth = np.convolve(y, np.ones(k) / k, mode="valid")
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot(np.arange(1, len(y) + 1), y, lw=0.5, alpha=0.4, label="per step")
    ax.plot(np.arange(k, len(y) + 1), smooth, lw=1.5, label=f"mean of {k}")
    ax.set_xlabel("step")
    ax.set_ylabel("flow-matching loss")
    ax.set_yscale("log")
    ax.legend()
    fig.tight_layout()
    _save(fig, Path(path))


def plot_completion(path: Path, panels: list[tuple[str, np.ndarray]]) -> None:
    """PNG: a top (x-y) and a side (x-z) projection of each (title, points (N, 3)) panel."""
    plt = _pyplot()
    fig, axes = plt.subplots(2, len(panels), figsize=(4 * len(panels), 6), squeeze=False)
    for j, (title, pts) in enumerate(panels):
        for i, (a, b, name) in enumerate([(0, 1, "top (x-y)"), (0, 2, "side (x-z)")]):
            ax = axes[i, j]
            ax.scatter(pts[:, a], pts[:, b], s=0.3, c=pts[:, 3 - a - b], cmap="viridis")
            ax.set_aspect("equal")
            ax.set_title(f"{title}: {name}" if i == 0 else name, fontsize=9)
            ax.tick_params(labelsize=7)
    fig.tight_layout()
    _save(fig, Path(path))
