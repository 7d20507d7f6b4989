"""Output sinks behind one interface. The pipeline hands every sink each FrameResult, then the
final result; a sink that streams a file writes it under `.partial` and renames it in `finish`,
and `abort` (on an interrupt or error) removes what it had started."""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

from hfrecon.io.atomic import write_npz
from hfrecon.types import FrameResult


@runtime_checkable
class Sink(Protocol):
    """What the pipeline writes to."""

    def write(self, result: FrameResult) -> None:
        """Take one frame's result (grids, mesh and completion only on output frames)."""

    def finish(self, final: FrameResult) -> None:
        """Take the final result and complete the outputs (rename partial files)."""

    def abort(self) -> None:
        """Drop whatever was started; never raises."""


class NullSink:
    """A sink that ignores everything (what `--no-rerun` and tests use instead of branches)."""

    def write(self, result: FrameResult) -> None:
        """Ignore the frame."""

    def finish(self, final: FrameResult) -> None:
        """Nothing to complete."""

    def abort(self) -> None:
        """Nothing to drop."""


class CompositeSink:
    """Several sinks as one; `timings_s` holds the seconds each sink spent, by name."""

    def __init__(self, sinks: Mapping[str, Sink]) -> None:
        self.sinks = dict(sinks)
        self.timings_s = {name: 0.0 for name in self.sinks}

    def _timed(self, name: str, call: Callable[[], None]) -> None:
        t0 = time.perf_counter()
        call()
        self.timings_s[name] += time.perf_counter() - t0

    def write(self, result: FrameResult) -> None:
        """Write to every sink in order."""
        for name, sink in self.sinks.items():
            self._timed(name, lambda sink=sink: sink.write(result))

    def finish(self, final: FrameResult) -> None:
        """Finish every sink in order."""
        for name, sink in self.sinks.items():
            self._timed(name, lambda sink=sink: sink.finish(final))

    def abort(self) -> None:
        """Abort every sink (each one's abort never raises)."""
        for sink in self.sinks.values():
            sink.abort()


class GridFileSink:
    """Writes the final grids as `<stem>.fused.npz` and the mesh as `<stem>.fused.ply`."""

    def __init__(self, npz_path: Path, ply_path: Path, workspace) -> None:
        self.npz_path = Path(npz_path)
        self.ply_path = Path(ply_path)
        self.workspace = workspace

    def write(self, result: FrameResult) -> None:
        """Only the final result is written."""

    def finish(self, final: FrameResult) -> None:
        """Write the npz (grids, lattice, target) and the PLY, each atomically."""
        from hfrecon.meshing import empty_mesh, write_ply

        spec, grids = final.grid, final.grids
        if spec is None or grids is None:
            raise ValueError("GridFileSink.finish needs the final result (grids and their lattice)")
        arrays: dict[str, Any] = {n: np.asarray(g, np.float32) for n, g in grids.items()}
        arrays.update(
            origin=np.asarray(spec.origin, np.float64),
            resolution=np.float64(spec.resolution),
            shape=np.asarray(spec.shape, np.int64),
            target_mask=self.workspace.target_mask(spec),
            T_world_target=np.asarray(self.workspace.target.T_world_target, np.float64),
            target_size=np.asarray(self.workspace.target.size, np.float64),
        )
        write_npz(self.npz_path, arrays)
        write_ply(self.ply_path, final.mesh if final.mesh is not None else empty_mesh())

    def abort(self) -> None:
        """Nothing streamed, so nothing to drop."""
