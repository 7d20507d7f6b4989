"""The mirror expert (issue 9): P_m(x) = P_h(M x), with M the reflection across the target's plane
of symmetry. The plane is known a priori from the target pose: in the target frame it is
{x : n . x = d} for a normal n and offset d (config `target.symmetry_normal`,
`target.symmetry_offset`; aircraft default n = +y (port), d = 0: the plane through the box centre
that holds the nose, the fin and the fuselage axis).

In the target frame the reflection is the Householder map x -> (I - 2 n n^T) x + 2 d n; in the
world frame M = T_world_target . M_target . T_target_world. M is its own inverse (M M = I), so a
cell on the unseen side takes the Hilbert map's value at its mirror image on the seen side, and
where the mirror image is unknown too (0.5), P_m stays 0.5 (no information).

Speed (issue 18): when the plane is a lattice plane of the world grid (its world normal is a
world axis and it sits on a cell centre or a cell boundary) the reflection maps cell centres onto
cell centres, i -> m - i along that axis. The target sub-grid is centred on the box, so with the
plane through the box centre its mirror image is itself: P_m there is the Hilbert grid already
queried for the frame, flipped (`Mirror.from_grid`). Cells whose image falls outside that grid,
and planes that are not lattice planes, take one batched query of the mirrored cell centres."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from hfrecon.config import MirrorConfig
from hfrecon.errors import ConfigError
from hfrecon.expert_calibration import calibrate
from hfrecon.geometry import TargetFrame, invert, transform_points
from hfrecon.types import GridSpec

QUERY_CHUNK = 262_144  # cells per Hilbert-map query: bounds the feature matrix's memory
SEABED_MIN_COLUMNS = 8  # columns around the box that must see the seabed to trust its height


class OccupancyQuery(Protocol):
    """Anything with the Hilbert map's `query(points (M, 3)) -> (M,)` in [0, 1]."""

    def query(self, points: np.ndarray) -> np.ndarray: ...


@dataclass(frozen=True, kw_only=True)
class Mirror:
    """The mirror expert as the pipeline calls it: `mirror_grid` with the seabed clearance."""

    seabed_clearance: float | None
    seabed_source: str = "map"  # "hits": `seabed_from_hits` (mapping/seabed_hits.py)
    seabed_quantile: float = 0.5
    hull_clearance: float | None = None  # `hull_floor`: walls that stand on the seabed
    hull_rolled: bool = False  # also where the plane is not vertical (a rolled target)

    def from_grid(
        self,
        hilbert_map: OccupancyQuery,
        grid: np.ndarray,
        spec: GridSpec,
        target_slices: tuple[slice, slice, slice],
        target: TargetFrame,
        normal: np.ndarray,
        offset: float,
    ) -> np.ndarray:
        """P_m over the target sub-grid `spec[target_slices]`, reusing `grid` (the Hilbert map
        queried over `spec`) where the reflection is a lattice flip; else like `__call__`."""
        M = reflection(target, normal, offset)
        flip = lattice_flip(M, spec)
        tspec = sub_spec(spec, target_slices)
        if flip is None:
            return self(hilbert_map, tspec, target, normal, offset)
        floor = self._floor(hilbert_map, target, spec.resolution)
        hull = self.hull_clearance is not None and floor is not None and flip[0] != 2
        out = flipped_grid(hilbert_map, grid, spec, target_slices, M, flip, None if hull else floor)
        out = seed_readout_grid(hilbert_map, out)  # the map's grid is read at its temperature
        return self._hull(out, sub_spec(spec, target_slices), floor) if hull else out

    def _floor(self, hilbert_map, target: TargetFrame, resolution: float) -> float | None:
        if self.seabed_clearance is None:
            return None
        seabed = self.seabed(hilbert_map, target, resolution)
        return None if seabed is None else seabed + float(self.seabed_clearance)

    def seabed(self, hilbert_map, target: TargetFrame, resolution: float) -> float | None:
        """The seabed height the clearance is measured from: `seabed_source` "hits" reads the
        map's hit histogram (`seabed_from_hits`), falling back to the map's shell where that
        has none; "map": `seabed_height`."""
        if self.seabed_source == "hits":
            z = seabed_from_hits(hilbert_map, target, self.seabed_quantile)
            if z is not None:
                return z
        return seabed_height(hilbert_map, target, resolution)

    @classmethod
    def from_config(cls, cfg: MirrorConfig) -> Mirror:
        """From the mirror section."""
        return cls(
            seabed_clearance=cfg.seabed_clearance,
            seabed_source=cfg.seabed_source,
            seabed_quantile=cfg.seabed_quantile,
            hull_clearance=cfg.hull_clearance,
            hull_rolled=cfg.hull_rolled,
        )

    def __call__(
        self,
        hilbert_map: OccupancyQuery,
        spec: GridSpec,
        target: TargetFrame,
        normal: np.ndarray,
        offset: float,
    ) -> np.ndarray:
        """(nx, ny, nz) float32 P_m over `spec`."""
        floor = self._floor(hilbert_map, target, spec.resolution)
        M = reflection(target, normal, offset)
        hull = self.hull_clearance is not None and floor is not None
        vertical = abs(M[2, 2] - 1.0) < 1e-9  # a vertical plane: z is its image's z
        hull = hull and (vertical or self.hull_rolled)
        out = mirror_grid(
            hilbert_map, spec, target, normal, offset, seabed_clearance=None,
            floor=None if hull else floor,
        )  # fmt: skip
        if not hull:
            return out
        src = None
        if not vertical:  # the image's z: row 2 of the affine M at every centre
            src = (spec.centres() @ M[2, :3] + M[2, 3]).reshape(spec.shape)
        return self._hull(out, spec, floor, src)

    def _hull(self, p, spec: GridSpec, floor: float | None, src=None) -> np.ndarray:
        if floor is None or self.seabed_clearance is None:
            return p
        low = floor - float(self.seabed_clearance) + float(self.hull_clearance or 0.0)
        return hull_floor(p, spec, low, floor, src)


def unit_normal(normal) -> np.ndarray:
    """The plane normal as a unit (3,) vector; a zero or non-finite normal is a ConfigError."""
    n = np.asarray(normal, dtype=np.float64).reshape(3)
    norm = float(np.linalg.norm(n))
    if not np.isfinite(norm) or norm < 1e-9:
        raise ConfigError(f"target.symmetry_normal {tuple(n)}: must be a non-zero finite vector")
    return n / norm


def reflection_target(normal, offset: float) -> np.ndarray:
    """(4, 4) reflection across {x : n . x = offset} in the target frame (det of R = -1)."""
    n = unit_normal(normal)
    M = np.eye(4)
    M[:3, :3] -= 2.0 * np.outer(n, n)
    M[:3, 3] = 2.0 * float(offset) * n
    return M


def reflection(target: TargetFrame, normal, offset: float) -> np.ndarray:
    """(4, 4) world transform M mirroring world points across the target's symmetry plane."""
    T = np.asarray(target.T_world_target, np.float64)
    return T @ reflection_target(normal, offset) @ invert(T)


def mirror_points(M: np.ndarray, points_world: np.ndarray) -> np.ndarray:
    """Mirror images (N, 3) of world points under M."""
    return transform_points(M, np.asarray(points_world, np.float64))


def mirror_grid(
    hilbert_map: OccupancyQuery,
    spec: GridSpec,
    target: TargetFrame,
    normal,
    offset: float,
    *,
    seabed_clearance: float | None,
    floor: float | None = None,
) -> np.ndarray:
    """(nx, ny, nz) float32: the Hilbert map queried at the mirror image of every cell centre.

    With `seabed_clearance` (m), cells whose centre or mirror image lies less than that above the
    seabed (estimated from the Hilbert map around the target box) stay 0.5: the seabed is not
    part of the symmetric target, and a plane that is not vertical (a rolled wreck) would
    reflect it into a phantom sheet through the box. `floor` (world z) instead: the same with
    that height, the seabed plus the clearance (`Mirror` passes it)."""
    M = reflection(target, normal, offset)
    centres = spec.centres()
    hilbert_map = seed_readout(hilbert_map)
    if seabed_clearance is not None:
        seabed = seabed_height(hilbert_map, target, spec.resolution)
        floor = None if seabed is None else seabed + float(seabed_clearance)
    out = np.empty(len(centres), np.float32)
    for start in range(0, len(centres), QUERY_CHUNK):
        part = centres[start : start + QUERY_CHUNK]
        source = mirror_points(M, part)
        p = np.asarray(hilbert_map.query(source), np.float32)
        if floor is not None:
            p[(part[:, 2] < floor) | (source[:, 2] < floor)] = 0.5
        out[start : start + QUERY_CHUNK] = p
    return out.reshape(spec.shape)


def seed_readout(hilbert_map: OccupancyQuery) -> OccupancyQuery:
    """The Hilbert map read at temperature 1 (`HilbertMap.untempered`; any other map: itself):
    the mirror expert and its seabed estimate read it, whatever `hilbert.temperature` (a
    calibration of the Hilbert-only grid alone, issue 16)."""
    raw = getattr(hilbert_map, "untempered", None)
    return hilbert_map if raw is None else raw()


def seed_readout_grid(hilbert_map: OccupancyQuery, p: np.ndarray) -> np.ndarray:
    """`p`, read from `hilbert_map` at its temperature T, read at T = 1 (float32 rounding)."""
    T = float(getattr(getattr(hilbert_map, "params", None), "temperature", 1.0))
    return p if T == 1.0 else calibrate(p, T, 0.0, p)


def sub_spec(spec: GridSpec, slices: tuple[slice, slice, slice]) -> GridSpec:
    """The grid of the cells `spec[slices]` (slices with start and stop, step 1)."""
    start = np.array([int(sl.start) for sl in slices])
    shape = tuple(int(sl.stop) - int(sl.start) for sl in slices)
    origin = np.asarray(spec.origin, np.float64) + start * spec.resolution
    return GridSpec(origin, float(spec.resolution), (shape[0], shape[1], shape[2]))


def lattice_flip(M: np.ndarray, spec: GridSpec, tol: float = 1e-6) -> tuple[int, int] | None:
    """(axis, m) when the world reflection M maps the cell centres of `spec`'s lattice onto
    each other by index i -> m - i along one axis (the others unchanged); None otherwise."""
    R = np.asarray(M, np.float64)[:3, :3]
    diag = np.diag(R)
    if np.abs(R - np.diag(diag)).max() > 1e-9 or np.abs(np.abs(diag) - 1.0).max() > 1e-9:
        return None
    flipped = np.flatnonzero(diag < 0)
    if len(flipped) != 1:
        return None
    a = int(flipped[0])
    # x_a -> t - x_a; centre i is o + i h, so its image is centre m - i, m = (t - 2 o) / h
    m = (float(M[a, 3]) - 2.0 * float(spec.origin[a])) / float(spec.resolution)
    if abs(m - round(m)) > tol:
        return None
    return a, int(round(m))


def flipped_grid(
    hilbert_map: OccupancyQuery,
    grid: np.ndarray,
    spec: GridSpec,
    target_slices: tuple[slice, slice, slice],
    M: np.ndarray,
    flip: tuple[int, int],
    floor: float | None,
) -> np.ndarray:
    """(target sub-grid) float32 P_m by index flip of `grid` along `flip`'s axis; cells whose
    mirror image lies outside `spec` get one batched query of their mirrored centres."""
    a, m = flip
    sl = list(target_slices)
    i = np.arange(int(sl[a].start), int(sl[a].stop))
    j = m - i  # the image's index along axis a
    inside = (j >= 0) & (j < spec.shape[a])
    src: list = list(sl)
    src[a] = np.clip(j, 0, spec.shape[a] - 1)
    out = np.array(grid[tuple(src)], np.float32)  # fancy index on one axis: a copy, flipped
    tspec = sub_spec(spec, target_slices)
    if not inside.all():
        cut: list = [slice(None)] * 3
        cut[a] = np.flatnonzero(~inside)
        centres = _centres(tspec, tuple(cut))
        out[tuple(cut)] = np.asarray(
            hilbert_map.query(mirror_points(M, centres.reshape(-1, 3))), np.float32
        ).reshape(centres.shape[:3])
    if floor is not None:
        z = tspec.origin[2] + tspec.resolution * np.arange(tspec.shape[2])
        low = np.zeros(tspec.shape, bool)
        low[:, :, z < floor] = True
        if a == 2:  # the image's height is the mirrored one
            z_img = float(M[2, 3]) - z
            low[:, :, z_img < floor] = True
        out[low] = 0.5
    return out


HULL_LEVEL = 0.6  # P_m (temperature 1) of a cell of a wall that `hull_floor` follows down
HULL_RISE = 0.2  # m: the wall must stand this far above the seabed floor


def hull_floor(
    p: np.ndarray, spec: GridSpec, low: float, floor: float, source_z: np.ndarray | None = None
) -> np.ndarray:
    """`p` (P_m over `spec`) with the seabed floor applied: cells below `floor` (or whose mirror
    image, at `source_z` (nx, ny, nz) where the plane is not vertical, is) are 0.5, except those
    down to `low` that continue a wall standing on the seabed: a cell with P_m > HULL_LEVEL at
    the first layer `HULL_RISE` or more above `floor` (its image too) starts a run
    that goes down layer by layer through cells > HULL_LEVEL (images above `low`) within one
    cell sideways (a hull that curves in by up to 45 degrees). A seabed shell (its top below
    `floor` + HULL_RISE) starts none, and one under a target that does not reach down (an
    aircraft's belly above the clearance) stops the run: both stay 0.5."""
    from scipy.ndimage import binary_dilation

    z = spec.origin[2] + spec.resolution * np.arange(spec.shape[2])
    out = np.array(p, np.float32)
    src = np.broadcast_to(z, out.shape) if source_z is None else source_z
    below = np.minimum(np.broadcast_to(z, out.shape), src) < floor
    keep = np.zeros(out.shape, bool)
    top = int(np.searchsorted(z, floor + HULL_RISE - 1e-9))
    if top < len(z):
        run = (out[:, :, top] > HULL_LEVEL) & (src[:, :, top] >= floor + HULL_RISE - 1e-9)
        side = np.ones((3, 3), bool)
        for k in range(top - 1, -1, -1):
            if z[k] < low or not run.any():
                break
            grow = np.asarray(binary_dilation(run, structure=side), bool)
            run = grow & (out[:, :, k] > HULL_LEVEL) & (src[:, :, k] >= low)
            keep[:, :, k] = run
    out[below & ~keep] = 0.5
    return out


def _centres(spec: GridSpec, index: tuple) -> np.ndarray:
    """(..., 3) cell centres of `spec` at `index` (one slice or index array per axis)."""
    axes = [spec.origin[k] + spec.resolution * np.arange(spec.shape[k]) for k in range(3)]
    g = np.meshgrid(*[ax[ix] for ax, ix in zip(axes, index, strict=True)], indexing="ij")
    return np.stack(g, axis=-1)


def seabed_height(
    hilbert_map: OccupancyQuery, target: TargetFrame, resolution: float
) -> float | None:
    """World z of the seabed around the target box: per column on rings 0.5-1.5 m outside the
    box, the height of the Hilbert map's most occupied cell (if > 0.6; the map read at
    temperature 1, whatever `hilbert.temperature`); the median over columns.
    None when fewer than SEABED_MIN_COLUMNS columns saw the seabed."""
    half = 0.5 * np.asarray(target.size, float)
    ring = []
    for d in (0.5, 1.0, 1.5):
        hx, hy = half[0] + d, half[1] + d
        xs = np.arange(-hx, hx + 1e-9, 0.5)
        ys = np.arange(-hy, hy + 1e-9, 0.5)
        ring += [(x, s * hy) for x in xs for s in (-1, 1)]
        ring += [(s * hx, y) for y in ys for s in (-1, 1)]
    xy = target.to_world(np.column_stack([np.asarray(ring), np.zeros(len(ring))]))[:, :2]
    corners_z = target.corners_world()[:, 2]
    zs = np.arange(corners_z.min() - 1.5, target.T_world_target[2, 3], 0.5 * resolution)
    pts = np.column_stack([np.repeat(xy, len(zs), axis=0), np.tile(zs, len(xy))])
    p = np.asarray(seed_readout(hilbert_map).query(pts), float).reshape(len(xy), len(zs))
    seen = p.max(axis=1) > 0.6
    if int(seen.sum()) < SEABED_MIN_COLUMNS:
        return None
    return float(np.median(zs[np.argmax(p[seen], axis=1)]))


def seabed_from_hits(hilbert_map, target: TargetFrame, quantile: float = 0.5) -> float | None:
    """World z of the seabed around the target box from the hits the map has learned (its
    `seabed_hits`: mapping/seabed_hits.py), not from its shell; None for a map without them or
    too few seabed tiles around the box."""
    hits = getattr(hilbert_map, "seabed_hits", None)
    return None if hits is None else hits.height(target, quantile)
