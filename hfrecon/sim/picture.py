"""A picture of a simulated dive (PNG): the whole scene from above with the track, and the target
region from above and from the side, points coloured by time over the true mesh's outline.

    python3 -m hfrecon.sim.picture dive.mcap [dive.png]
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from hfrecon.atomic import atomic_open
from hfrecon.errors import InputError
from hfrecon.sim.writer import POINTS_TOPIC
from hfrecon.truth import Truth


def read_clouds(path: str | Path) -> list[tuple[int, np.ndarray]]:
    """(stamp_ns, (N, 3) float64 sonar-frame points) of every /sonar/points message."""
    from mcap.reader import make_reader
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    out = []
    with open(path, "rb") as fh:
        for _, _, message in make_reader(fh).iter_messages(topics=[POINTS_TOPIC]):
            msg = ts.deserialize_cdr(message.data, "sensor_msgs/msg/PointCloud2")
            rec = np.frombuffer(msg.data.tobytes(), "<f4").reshape(-1, msg.point_step // 4)
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            out.append((stamp, rec[:, :3].astype(np.float64)))
    return out


def world_points(mcap_path: Path, truth: Truth) -> tuple[np.ndarray, np.ndarray]:
    """All returns in the world frame with the logged poses, (N, 3), and their time (N,) in s."""
    stamps, logged, T_bs = truth.stamps_ns, truth.T_world_base_logged, truth.T_base_sensor
    if stamps is None or logged is None or T_bs is None:
        raise InputError(f"{mcap_path}: its truth file holds no poses (not from `simulate`)")
    pts, times = [], []
    for stamp, p in read_clouds(mcap_path):
        k = int(np.searchsorted(stamps, stamp))
        T = logged[k] @ T_bs
        pts.append(p @ T[:3, :3].T + T[:3, 3])
        times.append(np.full(len(p), (stamp - stamps[0]) * 1e-9))
    return np.concatenate(pts), np.concatenate(times)


def _on_seabed(pts: np.ndarray, truth: Truth, clearance: float) -> np.ndarray:
    """Points within `clearance` of the seabed height below them (nearest seabed vertex)."""
    bed = truth.seabed.vertices
    if len(bed) == 0:
        return np.zeros(len(pts), bool)
    from scipy.spatial import KDTree

    _, i = KDTree(bed[:, :2]).query(pts[:, :2])
    return pts[:, 2] < bed[i, 2] + clearance


def _outline(ax, v2: np.ndarray, faces: np.ndarray) -> None:
    from matplotlib.collections import LineCollection

    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    e = np.unique(np.sort(e, axis=1), axis=0)
    ax.add_collection(LineCollection(list(v2[e]), colors="0.35", linewidths=0.25, alpha=0.5))


def draw(mcap_path: str | Path, png_path: str | Path, title: str | None = None) -> None:
    """Render the three views of a dive into a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from hfrecon.geometry import TargetFrame

    mcap_path = Path(mcap_path)
    stem = mcap_path.name.removesuffix(".mcap")
    truth = Truth.load(mcap_path.with_name(stem + ".truth.npz"))
    pts, t = world_points(mcap_path, truth)
    target = TargetFrame(truth.T_world_target, truth.target_size)
    near = target.inside(pts, margin=1.0) & ~_on_seabed(pts, truth, 0.5)
    tv, tf = truth.target.vertices, truth.target.faces
    if truth.T_world_base_true is None:
        raise InputError(f"{mcap_path}: its truth file holds no true track (not from `simulate`)")
    track = truth.T_world_base_true[:, :3, 3]
    span = np.ptp(pts[:, :2], axis=0)
    fig = plt.figure(layout="constrained")
    if span[0] > 2 * span[1]:  # a long, narrow scene: the overview gets a row of its own
        fig.set_size_inches(13, 10.5)
        grid = fig.add_gridspec(2, 2)
        overview = fig.add_subplot(grid[0, :])
        top, side = fig.add_subplot(grid[1, 0]), fig.add_subplot(grid[1, 1])
    else:
        fig.set_size_inches(18, 6.5)
        overview, top, side = (fig.add_subplot(1, 3, k) for k in (1, 2, 3))
    rng = np.random.default_rng(0)
    sub = rng.random(len(pts)) < min(1.0, 60000 / max(1, len(pts)))
    overview.scatter(pts[sub, 0], pts[sub, 1], c=t[sub], s=0.2, cmap="viridis", rasterized=True)
    overview.plot(track[:, 0], track[:, 1], "r-", lw=1.2, label="vehicle track (true)")
    overview.plot(*track[0, :2], "r>", ms=8, label="start")
    _outline(overview, tv[:, :2], tf)
    overview.set_title("scene from above: all returns (subsampled), seabed included")
    overview.legend(loc="upper right", fontsize=8)
    views = ((top, (0, 1), "target from above"), (side, (0, 2), "target from the side (+y)"))
    for ax, (i, j), name in views:
        _outline(ax, tv[:, [i, j]], tf)
        # draw the points nearest the viewer last, so the seen side is on top
        order = np.argsort(pts[near, 3 - i - j])
        p_near, t_near = pts[near][order], t[near][order]
        sc = ax.scatter(
            p_near[:, i], p_near[:, j], c=t_near, s=0.5, cmap="viridis", rasterized=True
        )
        ax.set_title(f"{name}: {int(near.sum())} returns near the target, seabed hidden")
        lo, hi = tv.min(0) - 1.5, tv.max(0) + 1.5
        ax.set_xlim(lo[i], hi[i])
        ax.set_ylim(lo[j], hi[j])
    for ax, labels in zip((overview, top, side), ("xy", "xy", "xz"), strict=True):
        ax.set_aspect("equal")
        ax.set_xlabel(f"{labels[0]} (m)")
        ax.set_ylabel(f"{labels[1]} (m)")
    fig.colorbar(sc, ax=[overview, top, side], label="time (s)", shrink=0.6)
    seen = truth.seen.mean()
    fig.suptitle(title or f"{stem}: {len(pts)} returns, {seen:.0%} of the true surface seen")
    with atomic_open(Path(png_path)) as f:
        fig.savefig(f, format="png", dpi=90)
    plt.close(fig)


if __name__ == "__main__":
    args = sys.argv[1:]
    if not args:
        raise SystemExit(__doc__)
    draw(args[0], args[1] if len(args) > 1 else Path(args[0]).with_suffix(".png"))
