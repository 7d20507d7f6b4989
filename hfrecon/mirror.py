"""The mirror expert (issue 9): P_m(x) = P_h(M x), with M the reflection across the target's plane
of symmetry. The plane is known a priori from the target pose: in the target frame it is
{x : n . x = d} for a normal n and offset d (config `target.symmetry_normal`,
`target.symmetry_offset`; aircraft default n = +y (port), d = 0: the plane through the box centre
that holds the nose, the fin and the fuselage axis).

In the target frame the reflection is the Householder map x -> (I - 2 n n^T) x + 2 d n; in the
world frame M = T_world_target . M_target . T_target_world. M is its own inverse (M M = I), so a
cell on the unseen side takes the Hilbert map's value at its mirror image on the seen side, and
where the mirror image is unknown too (0.5), P_m stays 0.5 (no information)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from hfrecon.config import MirrorConfig
from hfrecon.errors import ConfigError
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

    @classmethod
    def from_config(cls, cfg: MirrorConfig) -> Mirror:
        """From the mirror section."""
        return cls(seabed_clearance=cfg.seabed_clearance)

    def __call__(
        self,
        hilbert_map: OccupancyQuery,
        spec: GridSpec,
        target: TargetFrame,
        normal: np.ndarray,
        offset: float,
    ) -> np.ndarray:
        """(nx, ny, nz) float32 P_m over `spec`."""
        return mirror_grid(
            hilbert_map, spec, target, normal, offset, seabed_clearance=self.seabed_clearance
        )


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
) -> np.ndarray:
    """(nx, ny, nz) float32: the Hilbert map queried at the mirror image of every cell centre.

    With `seabed_clearance` (m), cells whose centre or mirror image lies less than that above the
    seabed (estimated from the Hilbert map around the target box) stay 0.5: the seabed is not
    part of the symmetric target, and a plane that is not vertical (a rolled wreck) would
    reflect it into a phantom sheet through the box."""
    M = reflection(target, normal, offset)
    centres = spec.centres()
    floor = None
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


def seabed_height(
    hilbert_map: OccupancyQuery, target: TargetFrame, resolution: float
) -> float | None:
    """World z of the seabed around the target box: per column on rings 0.5-1.5 m outside the
    box, the height of the Hilbert map's most occupied cell (if > 0.6); the median over columns.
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
    p = np.asarray(hilbert_map.query(pts), float).reshape(len(xy), len(zs))
    seen = p.max(axis=1) > 0.6
    if int(seen.sum()) < SEABED_MIN_COLUMNS:
        return None
    return float(np.median(zs[np.argmax(p[seen], axis=1)]))
