"""Rigid transforms. Convention: `T_a_b` is a (4, 4) matrix mapping points in frame b into frame a;
quaternions are (x, y, z, w) as in ROS messages."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial.transform import Rotation


def make_T(R: ArrayLike, t: ArrayLike) -> np.ndarray:
    """Build a (4, 4) transform from a (3, 3) rotation and a (3,) translation."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


def invert(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid transform."""
    R = T[:3, :3]
    return make_T(R.T, -R.T @ T[:3, 3])


def transform_points(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply T to (N, 3) points."""
    return points @ T[:3, :3].T + T[:3, 3]


def rpy_matrix(rpy_deg: ArrayLike) -> np.ndarray:
    """Rotation from roll, pitch, yaw in degrees (extrinsic x, y, z; REP-103)."""
    return Rotation.from_euler("xyz", np.asarray(rpy_deg, dtype=float), degrees=True).as_matrix()


@dataclass(frozen=True)
class TargetFrame:
    """The target's a-priori pose and box. Target frame: x forward (nose), y left (port), z up,
    origin at the box centre; `size` is the box's full extent along x, y, z in metres."""

    T_world_target: np.ndarray
    size: np.ndarray

    @classmethod
    def from_pose(cls, center, rpy_deg, size) -> TargetFrame:
        """Build from a centre (3,), roll/pitch/yaw in degrees and the box size (3,)."""
        return cls(make_T(rpy_matrix(rpy_deg), np.asarray(center, float)), np.asarray(size, float))

    def to_target(self, points_world: np.ndarray) -> np.ndarray:
        """World points (N, 3) into the target frame."""
        return transform_points(invert(self.T_world_target), points_world)

    def to_world(self, points_target: np.ndarray) -> np.ndarray:
        """Target-frame points (N, 3) into the world frame."""
        return transform_points(self.T_world_target, points_target)

    def inside(self, points_world: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """Boolean mask of the points inside the target box grown by `margin` on every side."""
        p = self.to_target(points_world)
        return np.all(np.abs(p) <= 0.5 * self.size + margin, axis=1)

    def corners_world(self) -> np.ndarray:
        """The eight corners of the box in the world frame, (8, 3)."""
        s = 0.5 * self.size
        c = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float) * s
        return self.to_world(c)
