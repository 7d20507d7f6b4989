"""The workspace of a run: the a-priori target box grown by a margin, plus the part of the scene
seen around it, at most `scene_padding` beyond. All grids share one lattice anchored at the
target box, so the target sub-grid (where the prior lives) keeps its cells while the seen scene,
and with it the workspace grid, grows."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from hfrecon.config import FusionConfig, WorkspaceConfig
from hfrecon.errors import ConfigError
from hfrecon.geometry import TargetFrame
from hfrecon.types import GridSpec

# Peak bytes per cell while the grids of an output frame exist (measured from the code, not
# guessed): a workspace cell holds the splat's two float64 accumulators, four float32 expert
# and fused grids and the target mask; a target-box cell adds the mirror's cell centres and
# images and the prior's interpolation coordinates (3 float64 each) and the fusion's copies.
WORKSPACE_CELL_BYTES = 2 * 8 + 4 * 4 + 1
TARGET_CELL_BYTES = 3 * 3 * 8 + 2 * 8
COUNT_CELL_BYTES = 4 + 4 + 8  # the count expert: int32 hits, float32 P_c, float64 while made
# an output frame queued for the workers (pipeline_overlap.OutputQueue) holds its own snapshot of
# the grids the frame loop changes: Hilbert, mirror, count expert and free grid, float32 each
SNAPSHOT_CELL_BYTES = 4 * 4
# with output.threads the final tie order's two distance transforms over the mask's box are made
# beside the final surface grid (hfrecon/tie_ahead.py): the first transform's float64 result
# held while the second runs (out_kernels.edt_squared's int64, its float64 copy and sqrt) and the
# three bool grids they read (hits, inside, zero)
TIE_AHEAD_CELL_BYTES = 4 * 8 + 3


@dataclass(kw_only=True)
class Workspace:
    """World-axis-aligned lattice around `target`; `observe` grows the seen part."""

    target: TargetFrame
    resolution: float
    margin: float
    scene_padding: float
    _lo: np.ndarray = field(init=False, repr=False)  # world corner of lattice cell (0, 0, 0)
    _n_target: np.ndarray = field(init=False, repr=False)  # cells of the target AABB per axis
    _pad: int = field(init=False, repr=False)
    _seen: tuple[np.ndarray, np.ndarray] | None = field(init=False, default=None, repr=False)
    _mask_cache: dict = field(init=False, default_factory=dict, repr=False)

    @classmethod
    def from_config(cls, target: TargetFrame, cfg: WorkspaceConfig) -> Workspace:
        """Build from a WorkspaceConfig."""
        return cls(
            target=target,
            resolution=cfg.resolution,
            margin=cfg.margin,
            scene_padding=cfg.scene_padding,
        )

    def __post_init__(self) -> None:
        corners = self.target.corners_world()
        centre = corners.mean(axis=0)
        half = 0.5 * (corners.max(axis=0) - corners.min(axis=0)) + self.margin
        self._n_target = np.maximum(np.ceil(2 * half / self.resolution - 1e-9).astype(int), 1)
        # centre the target cells on the box so a symmetric target gives a symmetric lattice
        self._lo = centre - 0.5 * self._n_target * self.resolution
        self._pad = int(np.ceil(self.scene_padding / self.resolution - 1e-9))

    def largest_shape(self) -> tuple[int, int, int]:
        """Cells per axis of the largest workspace grid (target box + margin + padding)."""
        return _shape3(self._n_target + 2 * self._pad)

    def target_shape(self) -> tuple[int, int, int]:
        """Cells per axis of the target sub-grid."""
        return _shape3(self._n_target)

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """World (lower, upper) corners of the largest workspace (target AABB + padding)."""
        lo = self._lo - self._pad * self.resolution
        hi = self._lo + (self._n_target + self._pad) * self.resolution
        return lo, hi

    def inside(self, points: np.ndarray) -> np.ndarray:
        """Mask of the (N, 3) world points inside the largest workspace."""
        lo, hi = self.bounds
        return np.all((points >= lo) & (points < hi), axis=1)

    def observe(self, points: np.ndarray) -> None:
        """Grow the seen part by the lattice cells of (N, 3) world points inside `bounds`."""
        if len(points) == 0:
            return
        idx = np.floor((points - self._lo) / self.resolution).astype(np.int64)
        lo = np.maximum(idx.min(axis=0), -self._pad)
        hi = np.minimum(idx.max(axis=0) + 1, self._n_target + self._pad)
        if self._seen is not None:
            lo, hi = np.minimum(lo, self._seen[0]), np.maximum(hi, self._seen[1])
        self._seen = (lo, hi)

    def _range(self) -> tuple[np.ndarray, np.ndarray]:
        lo, hi = np.zeros(3, np.int64), self._n_target.astype(np.int64)
        if self._seen is not None:
            lo, hi = np.minimum(lo, self._seen[0]), np.maximum(hi, self._seen[1])
        return lo, hi

    def _spec(self, lo: np.ndarray, hi: np.ndarray) -> GridSpec:
        origin = self._lo + (lo + 0.5) * self.resolution
        return GridSpec(origin, float(self.resolution), _shape3(hi - lo))

    def spec(self) -> GridSpec:
        """The workspace grid now: the target cells plus the seen scene cells."""
        return self._spec(*self._range())

    def target_spec(self) -> GridSpec:
        """The grid of the target box's axis-aligned bounds (grown by the margin)."""
        return self._spec(np.zeros(3, np.int64), self._n_target.astype(np.int64))

    def target_slices(self, spec: GridSpec) -> tuple[slice, slice, slice]:
        """Where `target_spec()` sits inside `spec` (a grid from `spec()`)."""
        start = np.rint((self._lo + 0.5 * self.resolution - spec.origin) / self.resolution)
        start = start.astype(int)
        sx, sy, sz = (slice(s, s + n) for s, n in zip(start, self._n_target, strict=True))
        return sx, sy, sz

    def target_mask(self, spec: GridSpec) -> np.ndarray:
        """(nx, ny, nz) bool: cells of `spec` whose centres lie in the target box + margin."""
        key = (tuple(np.round(spec.origin, 9)), spec.shape)
        if key not in self._mask_cache:
            inside = self._mask_cache.get("target")
            if inside is None:  # the target sub-grid's cells: the same in every spec
                tspec = self.target_spec()
                inside = self.target.inside(tspec.centres(), self.margin).reshape(tspec.shape)
            mask = np.zeros(spec.shape, bool)
            mask[self.target_slices(spec)] = inside
            self._mask_cache = {key: mask, "target": inside}  # one spec at a time: it grows
        return self._mask_cache[key]


def _shape3(values) -> tuple[int, int, int]:
    nx, ny, nz = (int(v) for v in values)
    return nx, ny, nz


def check_memory(
    ws: Workspace,
    fusion: FusionConfig,
    budget_gb: float,
    snapshots: int = 0,
    tie_ahead: bool = False,
) -> float:
    """Estimated peak GB of the grids (from their shapes, nothing allocated), with `snapshots`
    output frames' snapshot grids queued beside them and, with `tie_ahead`, the tie order's
    distance transforms made beside the final grid (both threads on); a ConfigError with the
    numbers when it exceeds `budget_gb` (workspace.max_memory_gb)."""
    shape, tshape = ws.largest_shape(), ws.target_shape()
    cells, tcells = math.prod(shape), math.prod(tshape)  # Python ints: no overflow
    step = max(fusion.prior_resolution, ws.resolution)
    pcells = math.prod(math.ceil(n * ws.resolution / step) + 1 for n in tshape)
    per_cell = WORKSPACE_CELL_BYTES + (COUNT_CELL_BYTES if "counts" in fusion.experts else 0)
    per_cell += max(0, int(snapshots)) * SNAPSHOT_CELL_BYTES
    tie = tcells * TIE_AHEAD_CELL_BYTES if tie_ahead else 0
    gb = (cells * per_cell + (tcells + pcells) * TARGET_CELL_BYTES + tie) / 1e9
    if gb > budget_gb:
        dims = " x ".join(str(n) for n in shape)
        raise ConfigError(
            f"the grids need ~{gb:.3g} GB ({dims} = {cells:.3g} cells at {ws.resolution:g} m) "
            f"over workspace.max_memory_gb = {budget_gb:g}: coarsen workspace.resolution, "
            "shrink target.size or workspace.scene_padding, or raise the budget with "
            f"--set workspace.max_memory_gb={math.ceil(gb * 1.2)}"
        )
    return gb


class VoxelCloud:
    """An accumulated point cloud that keeps the first point seen in each voxel, so its size
    grows with the surface seen, not with the number of frames (deterministic: arrival order)."""

    def __init__(self, voxel: float) -> None:
        self.voxel = float(voxel)
        self._keys = _KeySet()
        self._chunks: list[np.ndarray] = []
        self._n = 0

    def __len__(self) -> int:
        return self._n

    def add(self, points: np.ndarray) -> np.ndarray:
        """Add (N, 3) points; returns the ones that fell in new voxels."""
        if len(points) == 0:
            return points[:0]
        ijk = np.floor(points / self.voxel).astype(np.int64) + (1 << 20)
        keys = (ijk[:, 0] << 42) | (ijk[:, 1] << 21) | ijk[:, 2]
        uniq, first = np.unique(keys, return_index=True)
        # a hash set: O(points of this frame), however much was seen before
        new = self._keys.add(uniq)
        if not new.any():
            return points[:0]
        fresh = points[np.sort(first[new])]
        self._chunks.append(fresh)
        self._n += len(fresh)
        return fresh

    def points(self) -> np.ndarray:
        """All kept points, (M, 3) float64, in arrival order."""
        if len(self._chunks) > 1:
            self._chunks = [np.concatenate(self._chunks)]
        return self._chunks[0] if self._chunks else np.zeros((0, 3))


class _KeySet:
    """A set of int64 keys in an open-addressing table (numba): `add(keys)` inserts distinct
    keys and says which were new, at a few ns a key (a Python set: ~1 us a key)."""

    def __init__(self) -> None:
        self.keys = np.zeros(1 << 12, np.int64)
        self.full = np.zeros(1 << 12, np.bool_)
        self.n = 0

    def add(self, keys: np.ndarray) -> np.ndarray:
        """Insert these distinct keys; (len(keys),) bool: True where a key was not there."""
        from hfrecon.out_kernels import set_insert

        keys = np.ascontiguousarray(keys, np.int64)
        if 2 * (self.n + len(keys)) > len(self.keys):  # load factor <= 1/2
            size = len(self.keys)
            while 2 * (self.n + len(keys)) > size:
                size *= 2
            old = self.keys[self.full]
            self.keys, self.full = np.zeros(size, np.int64), np.zeros(size, np.bool_)
            set_insert(self.keys, self.full, old, np.empty(len(old), np.bool_))
        new = np.empty(len(keys), np.bool_)
        self.n += set_insert(self.keys, self.full, keys, new)
        return new


def coarse_spec(spec: GridSpec, resolution: float) -> GridSpec:
    """A grid of cell size >= `resolution` whose centres span `spec`'s (first centre shared,
    last one at or beyond), for evaluating an expensive, smooth expert sparsely."""
    step = max(float(resolution), spec.resolution)
    extent = (np.asarray(spec.shape) - 1) * spec.resolution
    n = np.ceil(extent / step - 1e-9).astype(int) + 1  # last centre at or beyond spec's
    return GridSpec(np.asarray(spec.origin, float), step, _shape3(n))


def upsample(grid: np.ndarray, coarse: GridSpec, fine: GridSpec) -> np.ndarray:
    """Trilinear interpolation of `grid` on `coarse` at the cell centres of `fine`, float32."""
    from scipy.ndimage import map_coordinates

    if coarse.resolution == fine.resolution and coarse.shape == fine.shape:
        return np.asarray(grid, np.float32)
    axes = [
        (fine.origin[a] - coarse.origin[a] + fine.resolution * np.arange(fine.shape[a]))
        / coarse.resolution
        for a in range(3)
    ]
    values = np.asarray(grid, np.float32)
    from hfrecon import out_kernels

    if out_kernels.inside_lattice(values.shape, axes):  # scipy's bits, x0.15 of its time
        return out_kernels.trilinear_lattice(values, *axes).astype(np.float32)
    coords = np.meshgrid(*axes, indexing="ij")
    out = map_coordinates(values, coords, order=1, mode="nearest")
    return out.astype(np.float32)
