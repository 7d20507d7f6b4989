"""The Foxglove-viewable MCAP (`<stem>.mcap`), written with the foxglove SDK (protobuf schemas):

- `/tf` FrameTransforms: world -> sonar at each cloud's stamp (the input poses);
- `/hfrecon/measurements` PointCloud: this frame's cropped points in the world frame;
- `/hfrecon/occupancy/{hilbert,prior,mirror,fused}` PointCloud with x, y, z, probability (cells
  above the threshold), one topic per expert grid the run has;
- `/hfrecon/completion` PointCloud: the prior's completed shape;
- `/hfrecon/mesh` SceneUpdate: the fused mesh as a TriangleListPrimitive, on every output frame;
- `/hfrecon/target` SceneUpdate: the a-priori target box.

The outputs of an output frame are held back until the next output frame: the final result
replaces those of the last frame instead of being logged a second time at the same stamp.

Cost (issue 18): a grid, completion or mesh identical to the one last logged on its topic is not
logged again (the viewer keeps showing the last message); the mesh's SceneUpdate is encoded here
with numpy (one fixed-size record per vertex) instead of one SDK Point3 object per vertex."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import foxglove
import numpy as np
from foxglove.channels import FrameTransformsChannel, PointCloudChannel, SceneUpdateChannel
from foxglove.mcap import MCAPCompression, MCAPWriteOptions
from foxglove.messages import (
    Color,
    CubePrimitive,
    FrameTransform,
    FrameTransforms,
    PackedElementField,
    PackedElementFieldNumericType,
    Point3,
    PointCloud,
    Pose,
    Quaternion,
    SceneEntity,
    SceneUpdate,
    Timestamp,
    TriangleListPrimitive,
    Vector3,
)
from scipy.spatial.transform import Rotation

from hfrecon.atomic import begin_partial, commit_partial, discard_partial
from hfrecon.geometry import TargetFrame
from hfrecon.io.display import CellPicker
from hfrecon.io.final_ahead import AHEAD_NICE, Background, Part, Picks, sync_partial
from hfrecon.types import FrameResult, Mesh

TOPICS = {
    "tf": "/tf",
    "measurements": "/hfrecon/measurements",
    "completion": "/hfrecon/completion",
    "mesh": "/hfrecon/mesh",
    "target": "/hfrecon/target",
}
OCCUPANCY_TOPIC = "/hfrecon/occupancy/{}"
_F32 = PackedElementFieldNumericType.Float32


def _stamp(ns: int) -> Timestamp:
    return Timestamp(sec=int(ns // 1_000_000_000), nsec=int(ns % 1_000_000_000))


def _parts(T: np.ndarray) -> tuple[Vector3, Quaternion]:
    x, y, z, w = Rotation.from_matrix(T[:3, :3]).as_quat()
    t = T[:3, 3]
    return (
        Vector3(x=float(t[0]), y=float(t[1]), z=float(t[2])),
        Quaternion(x=float(x), y=float(y), z=float(z), w=float(w)),
    )


def _pose(T: np.ndarray) -> Pose:
    position, orientation = _parts(T)
    return Pose(position=position, orientation=orientation)


_IDENTITY = tuple(float(q) for q in Rotation.from_matrix(np.eye(3)).as_quat())  # x, y, z, w


def _identity_pose() -> Pose:
    """`_pose(np.eye(4))` (the same numbers) without a rotation conversion per message."""
    x, y, z, w = _IDENTITY
    return Pose(position=Vector3(x=0.0, y=0.0, z=0.0), orientation=Quaternion(x=x, y=y, z=z, w=w))


def point_cloud(ns: int, frame_id: str, xyz: np.ndarray, extra: dict | None = None) -> PointCloud:
    """A foxglove PointCloud of float32 x, y, z and any extra per-point float fields."""
    cols = [np.asarray(xyz, np.float32).reshape(-1, 3)]
    names = ["x", "y", "z"]
    for name, values in (extra or {}).items():
        cols.append(np.asarray(values, np.float32).reshape(-1, 1))
        names.append(name)
    data = np.ascontiguousarray(np.concatenate(cols, axis=1), dtype="<f4")
    return PointCloud(
        timestamp=_stamp(ns),
        frame_id=frame_id,
        pose=_identity_pose(),
        point_stride=4 * len(names),
        fields=[PackedElementField(name=n, offset=4 * i, type=_F32) for i, n in enumerate(names)],
        data=data.tobytes(),
    )


def _varint(n: int) -> bytes:
    out = bytearray()
    while True:
        b, n = n & 0x7F, n >> 7
        out.append(b | (0x80 if n else 0))
        if not n:
            return bytes(out)


def _field(number: int, payload: bytes) -> bytes:
    """A length-delimited protobuf field (wire type 2)."""
    return _varint(number << 3 | 2) + _varint(len(payload)) + payload


# Field numbers of the published foxglove schemas (foxglove.SceneUpdate.get_schema())
_UPDATE_ENTITIES, _ENTITY_TRIANGLES, _TRI_POINTS, _TRI_INDICES = 2, 12, 2, 5
# one repeated Point3 field: key, length 27, then x, y, z as tagged doubles (fields 1, 2, 3)
_POINT3 = np.dtype(
    [("key", "u1"), ("len", "u1"), ("kx", "u1"), ("x", "<f8"), ("ky", "u1"), ("y", "<f8"),
     ("kz", "u1"), ("z", "<f8")]
)  # fmt: skip


def mesh_update(ns: int, frame_id: str, mesh: Mesh) -> bytes:
    """The protobuf bytes of the SceneUpdate that `mesh_entity` describes (same fields), built
    without a Python object per vertex."""
    v = np.asarray(mesh.vertices, np.float64).reshape(-1, 3)
    rec = np.empty(len(v), _POINT3)
    rec["key"], rec["len"] = _TRI_POINTS << 3 | 2, _POINT3.itemsize - 2
    rec["kx"], rec["ky"], rec["kz"] = 0x09, 0x11, 0x19
    rec["x"], rec["y"], rec["z"] = v[:, 0], v[:, 1], v[:, 2]
    idx = np.asarray(mesh.faces).reshape(-1).astype("<u4")
    # in field order, as the SDK writes it: pose (1), points (2), colour (3), indices (5)
    body = TriangleListPrimitive(pose=_identity_pose()).encode() + rec.tobytes()
    body += TriangleListPrimitive(color=Color(r=0.7, g=0.78, b=0.86, a=1.0)).encode()
    body += _field(_TRI_INDICES, idx.tobytes()) if len(idx) else b""
    entity = SceneEntity(timestamp=_stamp(ns), frame_id=frame_id, id="fused").encode()
    return _field(_UPDATE_ENTITIES, entity + _field(_ENTITY_TRIANGLES, body))


def _same(a: np.ndarray, b) -> bool:
    b = np.asarray(b)
    return a.shape == b.shape and a.dtype == b.dtype and bool(np.array_equal(a, b))


def mesh_entity(ns: int, frame_id: str, mesh: Mesh) -> SceneEntity:
    """The mesh as one indexed TriangleListPrimitive."""
    tri = TriangleListPrimitive(
        pose=_identity_pose(),
        points=[Point3(x=x, y=y, z=z) for x, y, z in mesh.vertices.tolist()],
        color=Color(r=0.7, g=0.78, b=0.86, a=1.0),
        indices=mesh.faces.ravel().tolist(),
    )
    return SceneEntity(timestamp=_stamp(ns), frame_id=frame_id, id="fused", triangles=[tri])


class McapSink:
    """Streams the MCAP into `<path>.partial` and renames it to `path` in `finish`."""

    write_behind = True  # CompositeSink writes and finishes it on its writer thread
    replaces_last = True  # the last frame's outputs are held back, then the final's logged

    def __init__(
        self,
        path: Path,
        target: TargetFrame,
        *,
        display_threshold: float = 0.5,
        world_frame: str | Callable[[], str] = "map",
        sensor_frame: str = "sonar",
        zstd_level: int = 1,
    ) -> None:
        self.path = Path(path)
        # a callable: the frame source picks its fixed frame only at the first frame, after the
        # sinks are built, so the name is asked for when the first frame is logged
        self._world = world_frame
        self.sensor = sensor_frame
        self.target = target
        self.pick = CellPicker(display_threshold)
        self._picks = Picks(self.pick, lambda centres, p, idx, spec: (centres, p))
        self._ahead = Background("mcap", nice=AHEAD_NICE)  # the final grids' picks (`ahead`)
        self.ctx = foxglove.Context()
        options = MCAPWriteOptions(compression=MCAPCompression.Zstd, compression_level=zstd_level)
        self.writer = foxglove.open_mcap(
            begin_partial(self.path), allow_overwrite=True, context=self.ctx, writer_options=options
        )
        ctx = self.ctx
        self.tf = FrameTransformsChannel(TOPICS["tf"], context=ctx)
        self.clouds = {
            k: PointCloudChannel(TOPICS[k], context=ctx) for k in ("measurements", "completion")
        }
        self.grids: dict[str, PointCloudChannel] = {}  # one per expert grid, made on first use
        self.scenes = {"target": SceneUpdateChannel(TOPICS["target"], context=ctx)}
        self.mesh = foxglove.Channel(
            TOPICS["mesh"],
            message_encoding="protobuf",
            schema=SceneUpdate.get_schema(),
            context=ctx,
        )
        self._logged: dict[str, tuple] = {}  # topic -> what it last showed
        self._target_logged = False
        self._pending: FrameResult | None = None

    @property
    def world(self) -> str:
        """The fixed frame every pose and point is logged in."""
        return self._world() if callable(self._world) else self._world

    def write(self, result: FrameResult) -> None:
        """Log the pose and this frame's points; grids, completion and mesh on output frames."""
        ns = int(result.frame.stamp_ns)
        if not self._target_logged:
            self._log_target(ns)
        translation, rotation = _parts(result.frame.T_world_sensor)
        ft = FrameTransform(
            timestamp=_stamp(ns),
            parent_frame_id=self.world,
            child_frame_id=self.sensor,
            translation=translation,
            rotation=rotation,
        )
        self.tf.log(FrameTransforms(transforms=[ft]), log_time=ns)
        self.clouds["measurements"].log(
            point_cloud(ns, self.world, result.points_world), log_time=ns
        )
        if result.grids is not None:
            if self._pending is not None:
                self._log_outputs(self._pending)
            self._pending = result

    def _log_target(self, ns: int) -> None:
        cube = CubePrimitive(
            pose=_pose(self.target.T_world_target),
            size=Vector3(
                x=float(self.target.size[0]),
                y=float(self.target.size[1]),
                z=float(self.target.size[2]),
            ),
            color=Color(r=1.0, g=0.55, b=0.0, a=0.15),
        )
        entity = SceneEntity(timestamp=_stamp(ns), frame_id=self.world, id="target", cubes=[cube])
        self.scenes["target"].log(SceneUpdate(entities=[entity]), log_time=ns)
        self._target_logged = True

    def _changed(self, topic: str, *arrays) -> bool:
        """True (and remembered) when `arrays` differ from what `topic` last showed. What is
        remembered is the arrays themselves, not copies: a frame result is never changed after
        it is handed to the sinks (CompositeSink), and an unchanged output is often the very
        same array (the pipeline hands the last output frame's grids on)."""
        last = self._logged.get(topic)
        if last is not None and len(last) == len(arrays):
            if all(a is b or _same(a, b) for a, b in zip(last, arrays, strict=True)):
                return False
        self._logged[topic] = tuple(np.asarray(a) for a in arrays)
        return True

    def _log_outputs(self, result: FrameResult, *, final: bool = False) -> None:
        ns = int(result.frame.stamp_ns)
        spec = result.grid
        if result.grids is not None and spec is not None:
            lattice = np.array([*spec.origin, spec.resolution])
            for name, grid in result.grids.items():
                if not self._changed(f"grid/{name}", grid, lattice):
                    continue
                if name not in self.grids:
                    topic = OCCUPANCY_TOPIC.format(name)
                    self.grids[name] = PointCloudChannel(topic, context=self.ctx)
                centres, p = self._picks.get(grid, spec) if final else self.pick(grid, spec)
                self.grids[name].log(
                    point_cloud(ns, self.world, centres, {"probability": p}), log_time=ns
                )
        c = result.completion_world
        if c is not None and self._changed("completion", c):
            self.clouds["completion"].log(point_cloud(ns, self.world, c), log_time=ns)
        m = result.mesh
        if m is not None and self._changed("mesh", m.vertices, m.faces):
            self.mesh.log(mesh_update(ns, self.world, m), log_time=ns)

    def finish(self, final: FrameResult) -> None:
        """Log the final outputs at the last stamp (in place of a held-back output frame of the
        same index), close the file, rename it."""
        if self._pending is not None and self._pending.index != final.index:
            self._log_outputs(self._pending)
        self._pending = None
        self._log_outputs(final, final=True)
        self.writer.close()
        commit_partial(self.path)

    def ahead(self, part: Part) -> None:
        """The picks of `part`'s grids made on a thread of its own (`final_ahead`: the final
        result's, when its grids pick the same cells; the finish does not wait for them: what
        is not made yet it makes itself); the partial file fsynced so far."""
        if part.target is not None:
            return  # the grid files' part: nothing new for the viewers
        grids, spec = list(part.grids.values()), part.spec

        def run() -> None:
            if spec is not None:
                for grid in grids:
                    self._picks.add(grid, spec)
            sync_partial(self.path)

        self._ahead.start(run)

    def abort(self) -> None:
        """Close the writer and remove the partial file."""
        try:
            self.writer.close()
        except Exception:  # noqa: BLE001 - abort must not mask the original error
            pass
        finally:
            discard_partial(self.path)
