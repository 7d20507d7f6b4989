"""PNG plots of an evaluation: ROC curves, seen/unseen F-score bars, slices with the truth."""

from __future__ import annotations

import io
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from hfrecon.atomic import write_bytes
from hfrecon.io.run_folder import RunPaths

if TYPE_CHECKING:
    from hfrecon.evaluation.scoring import Evaluation


def _figure_bytes(fig) -> bytes:
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    return buf.getvalue()


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def roc_figure(ev: Evaluation) -> bytes:
    """ROC curves of every scored method over the target box."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(5, 5))
    for name, (fpr, tpr) in ev.roc.items():
        m = ev.report["methods"][name]
        ax.plot(fpr, tpr, label=f"{m['label']} (AUC {m['occupancy']['roc_auc']:.3f})")
    ax.plot([0, 1], [0, 1], color="0.7", lw=0.8, ls="--")
    ax.set(xlabel="false positive rate", ylabel="true positive rate", xlim=(0, 1), ylim=(0, 1))
    ax.set_title(f"{ev.run.stem}: occupancy ROC (surface band)")
    ax.legend(loc="lower right", fontsize=8)
    return _figure_bytes(fig)


def fscore_figure(ev: Evaluation) -> bytes:
    """Grouped bars: F-score overall, on the seen and on the unseen true surface."""
    plt = _pyplot()
    names = [k for k, m in ev.report["methods"].items() if "skipped" not in m]
    parts = [("all", lambda s: s["fscore"]), ("seen", lambda s: s["seen"]["fscore"]),
             ("unseen", lambda s: s["unseen"]["fscore"])]  # fmt: skip
    fig, ax = plt.subplots(figsize=(1.6 + 1.3 * len(names), 4))
    width = 0.8 / len(parts)
    x = np.arange(len(names))
    for i, (part, get) in enumerate(parts):
        vals = [get(ev.report["methods"][n]["surface"]) or 0.0 for n in names]
        ax.bar(x + (i - 1) * width, vals, width, label=part)
    ax.set_xticks(x, [ev.report["methods"][n]["label"] for n in names], fontsize=8)
    ax.set(ylim=(0, 1), ylabel=f"F-score @ {ev.report['settings']['threshold_m']:.2f} m")
    ax.set_title(f"{ev.run.stem}: surface F-score")
    ax.legend(fontsize=8)
    return _figure_bytes(fig)


def _slice_points(points: np.ndarray, axis: int, value: float, half: float) -> np.ndarray:
    return np.abs(points[:, axis] - value) <= half


def slices_figure(ev: Evaluation) -> bytes:
    """Per method: a horizontal slice and a cross-section through the target centre, with the
    true surface samples near each slice drawn in (white = seen, red = unseen)."""
    plt = _pyplot()
    spec, run = ev.run.spec, ev.run
    names = [k for k, m in ev.report["methods"].items() if "skipped" not in m]
    centre = ev.truth.T_world_target[:3, 3]
    idx = np.clip(np.round((centre - spec.origin) / spec.resolution).astype(int), 0,
                  np.asarray(spec.shape) - 1)  # fmt: skip
    views = [(2, "z", (0, 1)), (0, "x", (1, 2))]  # slice axis, name, plotted axes
    fig, axes = plt.subplots(len(views), len(names), figsize=(3.2 * len(names), 6), squeeze=False)
    pts, seen = ev.truth.surface_points, ev.truth.seen
    for col, name in enumerate(names):
        grid = run.grids[name]
        for row, (axis, label, (a, b)) in enumerate(views):
            ax = axes[row][col]
            img = np.take(grid, idx[axis], axis=axis)
            lo, hi = spec.lower, spec.upper
            ax.imshow(img.T, origin="lower", vmin=0, vmax=1, cmap="viridis",
                      extent=(lo[a], hi[a], lo[b], hi[b]))  # fmt: skip
            value = spec.origin[axis] + idx[axis] * spec.resolution
            near = _slice_points(pts, axis, value, 0.5 * spec.resolution)
            for flag, colour in ((True, "w"), (False, "r")):
                sel = near & (seen == flag)
                ax.scatter(pts[sel, a], pts[sel, b], s=1.5, c=colour, linewidths=0)
            ax.set_title(f"{ev.report['methods'][name]['label']}  {label}={value:.2f}", fontsize=8)
            ax.tick_params(labelsize=6)
    return _figure_bytes(fig)


def write_plots(ev: Evaluation, out: Path | RunPaths) -> list[Path]:
    """Write `<stem>.roc.png`, `<stem>.fscore.png`, `<stem>.slices.png` atomically."""
    where = out if isinstance(out, RunPaths) else RunPaths(Path(out), ev.run.stem)
    paths = []
    for kind, make in (("roc", roc_figure), ("fscore", fscore_figure), ("slices", slices_figure)):
        path = where.eval_file(f"{kind}.png")
        write_bytes(path, make(ev))
        paths.append(path)
    return paths
