"""Vehicle paths around a target: a side pass, an orbit and a lawnmower survey. A path is a planar
polyline followed at constant speed and altitude, heading along the direction of travel."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hfrecon.errors import ConfigError
from hfrecon.geometry import make_T, rpy_matrix


@dataclass(frozen=True)
class Trajectory:
    """True vehicle poses: stamps_ns (K,) int64 and T_world_base (K, 4, 4)."""

    stamps_ns: np.ndarray
    T_world_base: np.ndarray

    @property
    def duration_s(self) -> float:
        """Time from the first to the last pose, s."""
        return float(self.stamps_ns[-1] - self.stamps_ns[0]) * 1e-9


def side_pass_path(length: float, standoff: float, side: str) -> np.ndarray:
    """A straight line along the target's x axis (nose direction) at `standoff` to one side,
    in the target's horizontal frame, (M, 2)."""
    y = standoff if side == "port" else -standoff
    return np.array([[-length / 2, y], [length / 2, y]])


def orbit_path(radius: float, start_angle: float = -np.pi / 2, n: int = 720) -> np.ndarray:
    """One counter-clockwise circle around the target centre, (n + 1, 2)."""
    a = start_angle + np.linspace(0, 2 * np.pi, n + 1)
    return radius * np.stack([np.cos(a), np.sin(a)], 1)


def lawnmower_path(length: float, lines: int, spacing: float, standoff: float) -> np.ndarray:
    """Parallel lines along the target's x axis joined by half-circle turns, starting on the
    starboard side at -standoff and stepping to port, (M, 2)."""
    pts = []
    for k in range(lines):
        y = -standoff + k * spacing
        xs = (-length / 2, length / 2) if k % 2 == 0 else (length / 2, -length / 2)
        pts += [[xs[0], y], [xs[1], y]]
        if k < lines - 1:  # half circle to the next line, on the side we are at
            a = np.linspace(-np.pi / 2, np.pi / 2, 19)[1:-1]
            sign = 1.0 if k % 2 == 0 else -1.0
            cx, cy = xs[1], y + spacing / 2
            pts += [[cx + sign * spacing / 2 * np.cos(t), cy + spacing / 2 * np.sin(t)] for t in a]
    return np.asarray(pts, float)


def follow_path(
    path_xy: np.ndarray,
    *,
    z: float,
    speed: float,
    rate: float,
    start_ns: int,
    duration: float | None = None,
    T_world_path: np.ndarray | None = None,
) -> Trajectory:
    """Sample a planar path (in the frame T_world_path, z up) at `rate` Hz moving at `speed`;
    the heading follows the path's tangent. Stops at the path's end or after `duration` s."""
    seg = np.diff(path_xy, axis=0)
    seg_len = np.linalg.norm(seg, axis=1)
    keep = seg_len > 1e-12
    starts, seg, seg_len = path_xy[:-1][keep], seg[keep], seg_len[keep]
    if len(seg) == 0:
        raise ConfigError("trajectory path has zero length")
    s_knots = np.concatenate([[0.0], np.cumsum(seg_len)])
    total = s_knots[-1] if duration is None else min(s_knots[-1], duration * speed)
    n = int(np.floor(total / speed * rate + 1e-9)) + 1
    t = np.arange(n) / rate
    s = np.minimum(t * speed, s_knots[-1])
    idx = np.clip(np.searchsorted(s_knots, s, side="right") - 1, 0, len(seg) - 1)
    frac = (s - s_knots[idx]) / seg_len[idx]
    xy = starts[idx] + frac[:, None] * seg[idx]
    heading = np.arctan2(seg[idx, 1], seg[idx, 0])
    T_wp = np.eye(4) if T_world_path is None else T_world_path
    poses = np.empty((n, 4, 4))
    for k in range(n):
        T_path_base = make_T(rpy_matrix([0, 0, np.degrees(heading[k])]), [xy[k, 0], xy[k, 1], z])
        poses[k] = T_wp @ T_path_base
    stamps = start_ns + np.round(t * 1e9).astype(np.int64)
    return Trajectory(stamps, poses)
