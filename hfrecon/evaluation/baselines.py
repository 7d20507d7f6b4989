"""Baselines every method must beat, built from the run's own log at the run's grid: OctoMap
(full ray casting), per-cell hit counts P = 1 - exp(-hits / HIT_SCALE), and the same counts with
every hit also mirrored across the target's plane of symmetry (config `target.symmetry_normal`,
`target.symmetry_offset`, target frame). Hits are cropped by range as the pipeline crops them."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator

import numpy as np

from hfrecon.counts import HitCountGrid
from hfrecon.fusion import count_expert
from hfrecon.types import Frame, GridSpec

HIT_SCALE = 3.0  # hits for P = 1 - 1/e (the baseline of issues 15 and 16)
Progress = Callable[[int], None]  # called with the number of frames read so far


def cropped(frames: Iterable[Frame], min_range: float, max_range: float) -> Iterator[Frame]:
    """The frames with hits outside [min_range, max_range] from the sensor dropped."""
    for f in frames:
        r = np.linalg.norm(f.points, axis=1)
        yield Frame(f.stamp_ns, f.T_world_sensor, f.points[(r >= min_range) & (r <= max_range)])


def limited(frames: Iterable[Frame], n: int | None, progress: Progress | None = None):
    """The first `n` frames (all when None), reporting progress after each."""
    for i, f in enumerate(frames):
        if n is not None and i >= n:
            return
        yield f
        if progress is not None:
            progress(i + 1)


def hit_probability(counts: np.ndarray) -> np.ndarray:
    """P(occupied) = 1 - exp(-hits / HIT_SCALE), float32 (the count expert at HIT_SCALE)."""
    return count_expert(counts, HIT_SCALE)


class HitCounter:
    """Counts hits per cell of `spec`, and hits plus their images under the (4, 4) world transform
    `mirror` (None: no mirrored counts); the count expert's grid (`hfrecon.counts`)."""

    def __init__(self, spec: GridSpec, mirror: np.ndarray | None = None) -> None:
        self.spec = spec
        self.mirror = mirror

        def grid(reflection):
            return HitCountGrid(
                lower=spec.lower,
                resolution=spec.resolution,
                shape=spec.shape,
                reflection=reflection,
            )

        self._hits = grid(None)
        self._with_mirror = None if mirror is None else grid(mirror)

    def add(self, points_world: np.ndarray) -> None:
        """Count these (N, 3) world hits (and their mirror images)."""
        self._hits.add(points_world)
        if self._with_mirror is not None:
            self._with_mirror.add(points_world)

    def watch(self, frames: Iterable[Frame]) -> Iterator[Frame]:
        """Pass the frames through, counting each one's hits (one read of the log, two uses)."""
        for f in frames:
            self.add(f.points_world())
            yield f

    def grids(self) -> dict[str, np.ndarray]:
        """{"hit_counts": P of the hits, "hits_mirror": P of hits + mirrored hits}."""
        out = {"hit_counts": hit_probability(self._hits.counts(self.spec))}
        if self._with_mirror is not None:
            out["hits_mirror"] = hit_probability(self._with_mirror.counts(self.spec))
        return out


def symmetry_transform(T_world_target: np.ndarray, target_cfg) -> np.ndarray:
    """World reflection across the target's plane of symmetry (the mirror expert's plane)."""
    from hfrecon.geometry import TargetFrame
    from hfrecon.mirror import reflection

    target = TargetFrame(np.asarray(T_world_target, np.float64), np.asarray(target_cfg.size))
    return reflection(target, target_cfg.symmetry_normal, target_cfg.symmetry_offset)


def octomap(frames: Iterable[Frame], spec: GridSpec) -> np.ndarray:
    """The OctoMap baseline on these (already cropped) frames at the grid's resolution;
    never-observed cells are 0.5."""
    from hfrecon.mapping.octomap_baseline import octomap_grid

    return np.asarray(octomap_grid(frames, spec, spec.resolution), np.float32)
