"""Small typed records passed between the stages. `T_a_b` maps points from frame b into a."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Frame:
    """One point cloud with the sensor pose at its stamp.

    stamp_ns: header stamp of the cloud (integer nanoseconds).
    T_world_sensor: (4, 4) float64, maps sensor-frame points into the fixed (world) frame.
    points: (N, 3) float64 in the sensor frame, finite values only.
    """

    stamp_ns: int
    T_world_sensor: np.ndarray
    points: np.ndarray

    @property
    def origin_world(self) -> np.ndarray:
        """Sensor origin in the world frame, (3,)."""
        return self.T_world_sensor[:3, 3]

    def points_world(self) -> np.ndarray:
        """The points in the world frame, (N, 3) float64."""
        R = self.T_world_sensor[:3, :3]
        return self.points @ R.T + self.T_world_sensor[:3, 3]


@dataclass(frozen=True)
class GridSpec:
    """A regular axis-aligned world grid: cell centres at origin + (i, j, k) * resolution."""

    origin: np.ndarray  # (3,) centre of cell (0, 0, 0)
    resolution: float
    shape: tuple[int, int, int]

    def centres(self) -> np.ndarray:
        """All cell centres as (prod(shape), 3) float64 in C order."""
        axes = [self.origin[a] + self.resolution * np.arange(self.shape[a]) for a in range(3)]
        g = np.meshgrid(*axes, indexing="ij")
        return np.stack([c.ravel() for c in g], axis=1)

    @property
    def lower(self) -> np.ndarray:
        """World coordinate of the lower corner of the grid's bounding box."""
        return self.origin - 0.5 * self.resolution

    @property
    def upper(self) -> np.ndarray:
        """World coordinate of the upper corner of the grid's bounding box."""
        return self.origin + (np.asarray(self.shape) - 0.5) * self.resolution


@dataclass(frozen=True)
class Mesh:
    """A triangle mesh: vertices (V, 3) float64, faces (F, 3) int64."""

    vertices: np.ndarray
    faces: np.ndarray


@dataclass
class FrameResult:
    """What one pipeline step produced; grids are None on steps that did not recompute them."""

    index: int
    frame: Frame
    points_world: np.ndarray  # (N, 3) this frame's points in the world frame, cropped
    timings_s: dict[str, float] = field(default_factory=dict)
    grids: dict[str, np.ndarray] | None = None  # name -> (nx, ny, nz) float32 in [0, 1]
    grid: GridSpec | None = None
    completion_world: np.ndarray | None = None  # (M, 3) prior samples in the world frame
    mesh: Mesh | None = None
    prior_ran: bool = False
