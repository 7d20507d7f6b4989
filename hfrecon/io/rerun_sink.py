"""The Rerun recording (`<stem>.rrd`). Every `rr.` call of hfrecon lives in this module.

Entity tree: `world` (static RIGHT_HAND_Z_UP), `world/target` (the a-priori box, static),
`world/sonar` (pose), `world/measurements/{frame,accumulated}`,
`world/occupancy/{hilbert,prior,fused,mirror}` (cells above the display threshold, coloured by
probability), `world/completion`, `world/mesh/fused`, and `timings/<stage>` scalars. Timelines:
`frame` (sequence) and `sensor_time` (the cloud's stamp)."""

from __future__ import annotations

import uuid
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from hfrecon.geometry import TargetFrame
from hfrecon.io.atomic import begin_partial, commit_partial, discard_partial
from hfrecon.io.display import CellPicker, colours, vertex_normals
from hfrecon.types import FrameResult
from hfrecon.workspace import VoxelCloud

OCCUPANCY_LAYERS = ("hilbert", "prior", "fused", "mirror")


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


class RerunSink:
    """Streams a recording into `<path>.partial` and renames it to `path` in `finish`."""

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
        self.accumulated = VoxelCloud(resolution)
        self.rec = rr.RecordingStream("hfrecon", recording_id=uuid.uuid4())
        self.rec.set_log_time_enabled(False)  # the sensor's time is the one that matters
        self.rec.save(begin_partial(self.path), default_blueprint=default_blueprint())
        self.rec.send_recording_name(name)
        self._log_static(target)

    def _log_static(self, target: TargetFrame) -> None:
        self.rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        T = target.T_world_target
        self.rec.log(
            "world/target",
            rr.Boxes3D(half_sizes=[0.5 * target.size], colors=[[255, 140, 0]], labels=["target"]),
            rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]),
            static=True,
        )

    def _set_time(self, result: FrameResult) -> None:
        self.rec.set_time("frame", sequence=result.index)
        self.rec.set_time("sensor_time", timestamp=np.datetime64(result.frame.stamp_ns, "ns"))

    def write(self, result: FrameResult) -> None:
        """Log the pose, this frame's points, the timings, and the grids on output frames."""
        self._set_time(result)
        T = result.frame.T_world_sensor
        self.rec.log("world/sonar", rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]))
        pts = np.asarray(result.points_world, np.float32)
        self.rec.log("world/measurements/frame", rr.Points3D(pts, colors=[[230, 230, 230]]))
        self.accumulated.add(result.points_world)
        for stage, seconds in result.timings_s.items():
            self.rec.log(f"timings/{stage}", rr.Scalars(seconds))
        if result.grids is not None:
            self._log_outputs(result)

    def _log_outputs(self, result: FrameResult, final: bool = False) -> None:
        acc = self.accumulated.points().astype(np.float32)
        self.rec.log("world/measurements/accumulated", rr.Points3D(acc, radii=0.02))
        radius = 0.4 * self.resolution
        for layer in OCCUPANCY_LAYERS:
            if layer == "prior" and not (result.prior_ran or final):
                continue  # reused between prior runs: the viewer keeps showing the last one
            if layer in result.grids:
                centres, p = self.pick(result.grids[layer], result.grid)
                self.rec.log(
                    f"world/occupancy/{layer}",
                    rr.Points3D(centres, radii=radius, colors=colours(p)),
                )
        if result.completion_world is not None:
            comp = np.asarray(result.completion_world, np.float32)
            self.rec.log("world/completion", rr.Points3D(comp, radii=0.03, colors=[[255, 80, 80]]))
        if result.mesh is not None:
            self.rec.log(
                "world/mesh/fused",
                rr.Mesh3D(
                    vertex_positions=result.mesh.vertices.astype(np.float32),
                    triangle_indices=result.mesh.faces.astype(np.uint32),
                    vertex_normals=vertex_normals(result.mesh),
                    albedo_factor=[180, 200, 220],
                ),
            )

    def finish(self, final: FrameResult) -> None:
        """Log the final grids at the last frame, close the file and rename it."""
        self._set_time(final)
        self._log_outputs(final, final=True)
        self.rec.flush()
        self.rec.disconnect()
        commit_partial(self.path)

    def abort(self) -> None:
        """Close the stream and remove the partial file."""
        try:
            self.rec.disconnect()
        finally:
            discard_partial(self.path)
