"""The Rerun recording (`<stem>.rrd`). Every `rr.` call of hfrecon lives in this module.

Entity tree: `world` (static RIGHT_HAND_Z_UP), `world/target` (the a-priori box, static),
`world/sonar` (pose), `world/measurements/frame` (this frame's points),
`world/measurements/accumulated/<k>` (the points new to the accumulated cloud since output frame
k-1: the viewer shows their union, so the whole cloud is stored once, not once per output frame),
`world/occupancy/fused` on every output frame and `world/occupancy/{hilbert,prior,mirror}` (hidden
by the default blueprint) on the final result (the visible cells: above the display threshold
with a face neighbour that is not, coloured by probability; the hidden interior is left out),
`world/completion`, `world/mesh/fused` (the final mesh: on the output frames the fused cells show
the same surface), and `timings/<stage>` scalars. Timelines: `frame` (sequence) and `sensor_time`
(the cloud's stamp).

Size: what does not change is logged once (static colours and radii); the per-frame data (pose,
points, timings) is buffered and sent as columns at each output frame; the outputs of an output
frame are held back until the next one, so the final result replaces the last frame's outputs
instead of being logged a second time at the same frame."""

from __future__ import annotations

import uuid
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from hfrecon.atomic import begin_partial, commit_partial, discard_partial
from hfrecon.geometry import TargetFrame
from hfrecon.io.display import CellPicker, colours, surface_cells, vertex_normals
from hfrecon.io.final_ahead import AHEAD_NICE, Background, Part, Picks, sync_partial
from hfrecon.types import FrameResult, GridSpec
from hfrecon.workspace import VoxelCloud

OCCUPANCY_LAYERS = ("hilbert", "prior", "fused", "mirror")
EVERY_OUTPUT_FRAME = ("fused",)  # the rest is hidden by default: logged with the final result
FRAME_COLOUR = (230, 230, 230)


def default_blueprint() -> rrb.Blueprint:
    """The layout a recording opens with: the 3D world beside the per-stage timings."""
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(
                name="reconstruction",
                origin="world",
                contents=[
                    "+ world/**",
                    "- world/occupancy/hilbert",
                    "- world/occupancy/prior",
                    "- world/occupancy/mirror",
                ],
            ),
            rrb.TimeSeriesView(name="timings (s)", origin="timings"),
            column_shares=[3, 1],
        ),
        collapse_panels=True,
    )


@dataclass
class _Columns:
    """Per-frame data waiting to be sent as columns."""

    index: list[int] = field(default_factory=list)
    stamp_ns: list[int] = field(default_factory=list)
    translation: list[np.ndarray] = field(default_factory=list)
    rotation: list[np.ndarray] = field(default_factory=list)
    points: list[np.ndarray] = field(default_factory=list)
    timings: dict[str, tuple[list[int], list[int], list[float]]] = field(default_factory=dict)


@dataclass(frozen=True)
class _Pending:
    """An output frame held back until the next one (or the final result) arrives."""

    result: FrameResult
    new_points: np.ndarray  # what reached the accumulated cloud since the previous output frame


class RerunSink:
    """Streams a recording into `<path>.partial` and renames it to `path` in `finish`."""

    write_behind = True  # CompositeSink writes and finishes it on its writer thread
    replaces_last = True  # the last frame's outputs are held back, then the final's logged

    def __init__(
        self,
        path: Path,
        target: TargetFrame,
        *,
        resolution: float,
        display_threshold: float = 0.5,
        name: str = "hfrecon",
    ) -> None:
        self.path = Path(path)
        self.resolution = float(resolution)
        self.pick = CellPicker(display_threshold)
        self._picks = Picks(self.pick, self._derive)  # the final layers' cells, made ahead
        self._normals: list[tuple] = []  # (mesh, its vertex normals) made ahead
        self._ahead = Background("rerun", nice=AHEAD_NICE)
        self.accumulated = VoxelCloud(resolution)
        self._fresh: list[np.ndarray] = []  # new accumulated points since the last output frame
        self._chunk = 0
        self._columns = _Columns()
        self._pending: _Pending | None = None
        self.rec = rr.RecordingStream("hfrecon", recording_id=uuid.uuid4())
        self.rec.set_log_time_enabled(False)  # the sensor's time is the one that matters
        self.rec.save(begin_partial(self.path), default_blueprint=default_blueprint())
        self.rec.send_recording_name(name)
        self._log_static(target)

    def _log_static(self, target: TargetFrame) -> None:
        log = self.rec.log
        log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        T = target.T_world_target
        log(
            "world/target",
            rr.Boxes3D(half_sizes=[0.5 * target.size], colors=[[255, 140, 0]], labels=["target"]),
            rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]),
            static=True,
        )
        log("world/measurements/frame", rr.Points3D.from_fields(colors=[FRAME_COLOUR]), static=True)
        for layer in OCCUPANCY_LAYERS:
            radii = [0.4 * self.resolution]
            log(f"world/occupancy/{layer}", rr.Points3D.from_fields(radii=radii), static=True)
        log(
            "world/completion",
            rr.Points3D.from_fields(radii=[0.03], colors=[[255, 80, 80]]),
            static=True,
        )

    def _set_time(self, result: FrameResult) -> None:
        self.rec.set_time("frame", sequence=result.index)
        self.rec.set_time("sensor_time", timestamp=np.datetime64(result.frame.stamp_ns, "ns"))

    def write(self, result: FrameResult) -> None:
        """Buffer the pose, this frame's points and the timings; on an output frame send them,
        log the previous output frame's outputs and hold this one's back."""
        c = self._columns
        T = np.asarray(result.frame.T_world_sensor, np.float64)
        c.index.append(result.index)
        c.stamp_ns.append(int(result.frame.stamp_ns))
        c.translation.append(T[:3, 3].astype(np.float32))
        c.rotation.append(T[:3, :3].astype(np.float32))
        c.points.append(np.asarray(result.points_world, np.float32).reshape(-1, 3))
        for stage, seconds in result.timings_s.items():
            frames, stamps, values = c.timings.setdefault(stage, ([], [], []))
            frames.append(result.index)
            stamps.append(int(result.frame.stamp_ns))
            values.append(float(seconds))
        fresh = self.accumulated.add(result.points_world)
        if len(fresh):
            self._fresh.append(np.asarray(fresh, np.float32))
        if result.grids is not None:
            self._send_columns()
            self._log_pending()
            self._pending = _Pending(result, self._take_fresh())

    def _take_fresh(self) -> np.ndarray:
        fresh = np.concatenate(self._fresh) if self._fresh else np.zeros((0, 3), np.float32)
        self._fresh = []
        return fresh

    def _send_columns(self) -> None:
        c = self._columns
        if not c.index:
            return

        def times(frames: list[int], stamps: list[int]) -> list[rr.TimeColumn]:
            return [
                rr.TimeColumn("frame", sequence=frames),
                rr.TimeColumn("sensor_time", timestamp=np.asarray(stamps, "datetime64[ns]")),
            ]

        send = self.rec.send_columns
        send(
            "world/sonar",
            indexes=times(c.index, c.stamp_ns),
            columns=rr.Transform3D.columns(
                translation=np.stack(c.translation), mat3x3=np.stack(c.rotation).reshape(-1, 9)
            ),
        )
        send(
            "world/measurements/frame",
            indexes=times(c.index, c.stamp_ns),
            columns=rr.Points3D.columns(positions=np.concatenate(c.points)).partition(
                [len(p) for p in c.points]
            ),
        )
        for stage, (frames, stamps, values) in c.timings.items():
            send(
                f"timings/{stage}",
                indexes=times(frames, stamps),
                columns=rr.Scalars.columns(scalars=values),
            )
        self._columns = _Columns()

    def _log_pending(self) -> None:
        if self._pending is not None:
            self._log_outputs(self._pending.result, self._pending.new_points, final=False)
            self._pending = None

    def _log_outputs(self, result: FrameResult, new_points: np.ndarray, *, final: bool) -> None:
        self._set_time(result)
        log = self.rec.log
        if len(new_points):
            chunk = f"world/measurements/accumulated/{self._chunk}"
            log(chunk, rr.Points3D(new_points, radii=0.02))
            self._chunk += 1
        grids, spec = result.grids or {}, result.grid
        for layer in OCCUPANCY_LAYERS:
            if layer in grids and spec is not None and (final or layer in EVERY_OUTPUT_FRAME):
                grid = grids[layer]
                centres, rgb = self._picks.get(grid, spec) if final else self._visible(grid, spec)
                log(f"world/occupancy/{layer}", rr.Points3D(centres, colors=rgb))
        if result.prior_gate:  # the prior's applicability gate on this prior run
            log("prior/gate", rr.TextLog(result.prior_gate))
        if result.completion_world is not None and (result.prior_ran or final):
            log("world/completion", rr.Points3D(np.asarray(result.completion_world, np.float32)))
        if result.mesh is not None and final:
            log(
                "world/mesh/fused",
                rr.Mesh3D(
                    vertex_positions=result.mesh.vertices.astype(np.float32),
                    triangle_indices=result.mesh.faces.astype(np.uint32),
                    vertex_normals=self._vertex_normals(result.mesh),
                    albedo_factor=[180, 200, 220],
                ),
            )

    def _visible(self, grid: np.ndarray, spec: GridSpec) -> tuple[np.ndarray, np.ndarray]:
        """Centres and colours of the picked cells with a face neighbour that is not picked
        (the hidden interior, all 6 face neighbours picked, left out; beyond the grid nothing
        is picked): what a layer logs."""
        return self._derive(*self.pick.pick(grid, spec), spec)

    @staticmethod
    def _derive(centres, p, idx, spec: GridSpec) -> tuple[np.ndarray, np.ndarray]:
        keep = surface_cells(spec.shape, idx)
        return centres[keep], colours(p[keep])

    def _vertex_normals(self, mesh) -> np.ndarray:
        """`vertex_normals(mesh)`, made ahead when `mesh` is the very mesh (and arrays)."""
        for m, v, f, normals in self._normals:
            if m is mesh and mesh.vertices is v and mesh.faces is f:
                return normals
        return vertex_normals(mesh)

    def ahead(self, part: Part) -> None:
        """The final layers' visible cells of `part`'s grids and its mesh's normals, made on a
        thread of its own (`final_ahead`; the finish does not wait for it: what is not made
        yet it makes itself); the partial file fsynced so far."""
        if part.target is not None:
            return  # the grid files' part: its scene mesh came before, alone
        grids = [g for n, g in part.grids.items() if n in OCCUPANCY_LAYERS]
        spec, mesh = part.spec, part.mesh

        def run() -> None:
            if spec is not None:
                for grid in grids:
                    self._picks.add(grid, spec)
            if mesh is not None:
                self._normals.append((mesh, mesh.vertices, mesh.faces, vertex_normals(mesh)))
            sync_partial(self.path)

        self._ahead.start(run)

    def finish(self, final: FrameResult) -> None:
        """Send what is buffered, log the final outputs (they replace a held-back output frame of
        the same index), close the file and rename it."""
        self._send_columns()
        if self._pending is not None and self._pending.result.index == final.index:
            new_points = self._pending.new_points
            self._pending = None
        else:
            self._log_pending()
            new_points = np.zeros((0, 3), np.float32)
        new_points = np.concatenate([new_points, self._take_fresh()])
        self._log_outputs(final, new_points, final=True)
        self.rec.flush()
        self.rec.disconnect()
        commit_partial(self.path)

    def abort(self) -> None:
        """Close the stream and remove the partial file."""
        try:
            self.rec.disconnect()
        finally:
            discard_partial(self.path)
