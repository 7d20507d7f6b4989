"""Small typed records passed between the stages. `T_a_b` maps points from frame b into a."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

if TYPE_CHECKING:
    from hfrecon.geometry import TargetFrame


@dataclass(frozen=True)
class FreeRays:
    """Free space only: rays from the sensor that met nothing up to their end (the samples of an
    FLS beam with no return across its aperture, up to the image's last range bin, issue 19).
    ends: (K, 3) float64 in the sensor frame (world frame once cropped); weights: (K,) in (0, 1];
    starts: (K,) distance from the sensor where each ray's free part begins (None: 0)."""

    ends: np.ndarray
    weights: np.ndarray
    starts: np.ndarray | None = None


@dataclass(frozen=True)
class Frame:
    """One point cloud with the sensor pose at its stamp.

    stamp_ns: header stamp of the cloud (integer nanoseconds).
    T_world_sensor: (4, 4) float64, maps sensor-frame points into the fixed (world) frame.
    points: (N, 3) float64 in the sensor frame, finite values only.
    weights: (N,) float64 in (0, 1], how much of one hit each point is (the samples of an FLS
    return's elevation arc share one hit, issue 19); None: every point is a whole hit.
    free: rays that saw nothing up to their end (an FLS beam with no return); None: none.
    """

    stamp_ns: int
    T_world_sensor: np.ndarray
    points: np.ndarray
    weights: np.ndarray | None = None
    free: FreeRays | None = None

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


def mask_box(mask: np.ndarray, pad: int) -> tuple[slice, ...] | None:
    """Index slices of the cells of a grid `mask` plus `pad` cells on every side (clipped to the
    grid); None when the mask is empty."""
    where = np.argwhere(mask)
    if len(where) == 0:
        return None
    lo = np.maximum(where.min(axis=0) - pad, 0)
    hi = np.minimum(where.max(axis=0) + 1 + pad, np.asarray(np.shape(mask)))
    return tuple(slice(int(a), int(b)) for a, b in zip(lo, hi, strict=True))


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
    prior_gate: str | None = None  # the prior's applicability gate on this run (one line)


# --- what the pipeline's stages are to each other (typing.Protocol: any object with these
# methods fits, e.g. the fakes of the tests) -------------------------------------------------


class OccupancyMap(Protocol):
    """The Hilbert map as the pipeline and the mirror expert use it."""

    @property
    def num_anchors(self) -> int:
        """Size of the map's state (anchors, cells, ...)."""
        ...

    def update(self, origin_world: np.ndarray, points_world: np.ndarray) -> object:
        """Learn one frame's hits (N, 3) seen from origin_world (3,). A map that takes weighted
        hits (FLS arcs) also accepts `weights=` (N,); it is only passed when a frame has them."""
        ...

    def query(self, points: np.ndarray) -> np.ndarray:
        """P(occupied) (M,) at world points (M, 3)."""
        ...

    def query_grid(self, spec: GridSpec) -> np.ndarray:
        """P(occupied) (nx, ny, nz) float32 at the cell centres of spec."""
        ...


class ShapePriorModel(Protocol):
    """The shape prior: a latent from a measured cloud, then occupancy and samples of the shape."""

    def encode(self, points_world: np.ndarray, target: TargetFrame) -> np.ndarray:
        """Latent code of the measured target points (M, 3)."""
        ...

    def occupancy_grid(self, latent: np.ndarray, spec: GridSpec, target: TargetFrame) -> np.ndarray:
        """P_g (nx, ny, nz) at the cell centres of spec."""
        ...

    def sample(
        self, latent: np.ndarray, n: int, target: TargetFrame, *, seed: int, temperature: float
    ) -> np.ndarray:
        """n points (n, 3) of the completed shape in the world frame."""
        ...


class MirrorExpert(Protocol):
    """P_m over spec: the map's value at each cell's mirror image across the symmetry plane."""

    def __call__(
        self,
        hilbert_map: OccupancyMap,
        spec: GridSpec,
        target: TargetFrame,
        normal: np.ndarray,
        offset: float,
    ) -> np.ndarray: ...


class CountedSource(Protocol):
    """A frame source that knows its log's span and counts what it skipped."""

    @property
    def start_ns(self) -> int: ...

    @property
    def duration_s(self) -> float: ...

    stats: Any  # a dataclass of counts with `warnings` and `summarise()`

    def __iter__(self) -> Iterator[Frame]: ...
