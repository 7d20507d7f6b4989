"""Writes small ROS 2 and Foxglove MCAP logs for tests (and benchmarks).

ROS 2 messages are serialised with rosbags' typestore (an encoder independent of hfrecon's
decoder); Foxglove logs are written with the foxglove SDK. Small API:

    write_ros2_log(path, clouds, poses, ...)     # /sonar/points, /tf, /tf_static, /odom
    write_foxglove_log(path, clouds, poses, ...)
    Ros2LogWriter(path)                          # message by message, any layout
    pack_points(points, layout=..., ...)          # PointCloud2 fields/data for a layout

clouds: list of (stamp_ns, points (N, 3)); poses: list of (stamp_ns, T_parent_child (4, 4)).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from mcap.writer import CompressionType, Writer
from rosbags.typesys import Stores, get_typestore
from scipy.spatial.transform import Rotation

TYPESTORE = get_typestore(Stores.ROS2_HUMBLE)
_T = TYPESTORE.types
_ROS_CODE = {"i1": 1, "u1": 2, "i2": 3, "u2": 4, "i4": 5, "u4": 6, "f4": 7, "f8": 8}

# layout name -> (fields [(name, offset, numpy type)], point_step)
LAYOUTS = {
    "xyz": ([("x", 0, "f4"), ("y", 4, "f4"), ("z", 8, "f4")], 12),
    "xyzi": ([("x", 0, "f4"), ("y", 4, "f4"), ("z", 8, "f4"), ("intensity", 12, "f4")], 16),
    # PCL PointXYZI: xyz + 4 pad bytes, intensity, 12 pad bytes (EIGEN_ALIGN16)
    "pcl_xyzi": ([("x", 0, "f4"), ("y", 4, "f4"), ("z", 8, "f4"), ("intensity", 16, "f4")], 32),
    "xyz64": ([("x", 0, "f8"), ("y", 8, "f8"), ("z", 16, "f8")], 24),
    # intensity first, z before y, odd padding: nothing may assume an order
    "shuffled": ([("intensity", 0, "u2"), ("z", 2, "f4"), ("x", 10, "f8"), ("y", 6, "f4")], 20),
}


@dataclass(frozen=True)
class Packed:
    """PointCloud2 body fields for one cloud."""

    fields: list[tuple[str, int, str]]
    height: int
    width: int
    point_step: int
    row_step: int
    data: bytes
    big_endian: bool


def pack_points(
    points: np.ndarray,
    *,
    layout: str | tuple[list[tuple[str, int, str]], int] = "xyz",
    big_endian: bool = False,
    height: int = 1,
    row_pad: int = 0,
    rng_seed: int = 0,
) -> Packed:
    """Pack (N, 3) points (row-major over height rows) into a PointCloud2 data buffer."""
    fields, point_step = LAYOUTS[layout] if isinstance(layout, str) else layout
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    n = len(points)
    width = n // height if height else 0
    if width * height != n:
        raise ValueError("points do not fill height rows")
    bo = ">" if big_endian else "<"
    dt = np.dtype(
        {
            "names": [f[0] for f in fields],
            "formats": [bo + f[2] for f in fields],
            "offsets": [f[1] for f in fields],
            "itemsize": point_step,
        }
    )
    recs = np.zeros(n, dtype=dt)
    # pad bytes get garbage, as real drivers leave them: a decoder must not read them
    raw = recs.view(np.uint8).reshape(n, point_step)
    raw[:] = np.random.default_rng(rng_seed).integers(0, 256, raw.shape, dtype=np.uint8)
    for name, _, _typ in fields:
        if name in "xyz" and len(name) == 1:
            recs[name] = points[:, "xyz".index(name)]
        else:
            recs[name] = np.arange(n) % 100
    row_step = width * point_step + row_pad
    buf = np.full((height, row_step), 0xAB, dtype=np.uint8)
    buf[:, : width * point_step] = raw.reshape(height, width * point_step)
    return Packed(fields, height, width, point_step, row_step, buf.tobytes(), big_endian)


def quat_xyzw(T: np.ndarray) -> np.ndarray:
    """Quaternion (x, y, z, w) of a (4, 4) transform."""
    return Rotation.from_matrix(T[:3, :3]).as_quat()


def _time(stamp_ns: int):
    return _T["builtin_interfaces/msg/Time"](sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9)


def _header(stamp_ns: int, frame_id: str):
    return _T["std_msgs/msg/Header"](stamp=_time(stamp_ns), frame_id=frame_id)


def _pose(T: np.ndarray):
    q = quat_xyzw(T)
    return _T["geometry_msgs/msg/Pose"](
        position=_T["geometry_msgs/msg/Point"](x=T[0, 3], y=T[1, 3], z=T[2, 3]),
        orientation=_T["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3]),
    )


def _transform_stamped(stamp_ns: int, parent: str, child: str, T: np.ndarray):
    q = quat_xyzw(T)
    return _T["geometry_msgs/msg/TransformStamped"](
        header=_header(stamp_ns, parent),
        child_frame_id=child,
        transform=_T["geometry_msgs/msg/Transform"](
            translation=_T["geometry_msgs/msg/Vector3"](x=T[0, 3], y=T[1, 3], z=T[2, 3]),
            rotation=_T["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3]),
        ),
    )


class Ros2LogWriter:
    """Write ROS 2 (CDR) messages into an MCAP file, one call per message."""

    def __init__(self, path: str | Path, *, chunk_size: int = 1 << 20, compression: str = "zstd"):
        self._f = open(path, "wb")  # noqa: SIM115 - closed in close()
        comp = {
            "zstd": CompressionType.ZSTD,
            "lz4": CompressionType.LZ4,
            "none": CompressionType.NONE,
        }[compression]
        self._w = Writer(self._f, chunk_size=chunk_size, compression=comp)
        self._w.start(profile="ros2", library="hfrecon-tests")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}

    def __enter__(self) -> Ros2LogWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Finish the file (summary, footer)."""
        if not self._f.closed:
            self._w.finish()
            self._f.close()

    def channel(
        self,
        topic: str,
        typename: str,
        *,
        schema_encoding: str = "ros2msg",
        message_encoding: str = "cdr",
        schema_data: bytes | None = None,
    ) -> int:
        """The channel id of a topic (registered on first use)."""
        if topic in self._channels:
            return self._channels[topic]
        if typename not in self._schemas:
            if schema_data is None:
                schema_data = TYPESTORE.generate_msgdef(typename, ros_version=2)[0].encode()
            self._schemas[typename] = self._w.register_schema(
                typename, schema_encoding, schema_data
            )
        self._channels[topic] = self._w.register_channel(
            topic, message_encoding, self._schemas[typename]
        )
        return self._channels[topic]

    def write_raw(self, topic: str, typename: str, data: bytes, log_time_ns: int, **chan) -> None:
        """Write already-encoded bytes (for foreign encodings and corrupt messages)."""
        cid = self.channel(topic, typename, **chan)
        self._w.add_message(cid, log_time=log_time_ns, data=data, publish_time=log_time_ns)

    def _write(self, topic, typename, msg, log_time_ns, little_endian=True) -> None:
        data = bytes(TYPESTORE.serialize_cdr(msg, typename, little_endian=little_endian))
        self.write_raw(topic, typename, data, log_time_ns)

    def write_cloud(
        self,
        topic: str,
        stamp_ns: int,
        points: np.ndarray,
        *,
        frame_id: str = "sonar_link",
        layout="xyz",
        big_endian: bool = False,
        height: int = 1,
        row_pad: int = 0,
        is_dense: bool | None = None,
        cdr_little_endian: bool = True,
        log_time_ns: int | None = None,
    ) -> None:
        """One sensor_msgs/msg/PointCloud2 in any layout."""
        p = pack_points(
            points, layout=layout, big_endian=big_endian, height=height, row_pad=row_pad
        )
        if is_dense is None:
            is_dense = bool(np.isfinite(points).all())
        msg = _T["sensor_msgs/msg/PointCloud2"](
            header=_header(stamp_ns, frame_id),
            height=p.height,
            width=p.width,
            fields=[
                _T["sensor_msgs/msg/PointField"](name=n, offset=o, datatype=_ROS_CODE[t], count=1)
                for n, o, t in p.fields
            ],
            is_bigendian=p.big_endian,
            point_step=p.point_step,
            row_step=p.row_step,
            data=np.frombuffer(p.data, dtype=np.uint8),
            is_dense=is_dense,
        )
        log = stamp_ns if log_time_ns is None else log_time_ns
        self._write(topic, "sensor_msgs/msg/PointCloud2", msg, log, cdr_little_endian)

    def write_tf(
        self,
        stamp_ns: int,
        transforms: list[tuple[str, str, np.ndarray]],
        *,
        static: bool = False,
        topic: str | None = None,
        log_time_ns: int | None = None,
    ) -> None:
        """One tf2_msgs/msg/TFMessage of (parent, child, T_parent_child) transforms."""
        topic = topic or ("/tf_static" if static else "/tf")
        msg = _T["tf2_msgs/msg/TFMessage"](
            transforms=[_transform_stamped(stamp_ns, p, c, T) for p, c, T in transforms]
        )
        log = stamp_ns if log_time_ns is None else log_time_ns
        self._write(topic, "tf2_msgs/msg/TFMessage", msg, log)

    def write_pose(
        self,
        topic: str,
        stamp_ns: int,
        frame_id: str,
        T: np.ndarray,
        *,
        log_time_ns: int | None = None,
    ) -> None:
        """One geometry_msgs/msg/PoseStamped."""
        msg = _T["geometry_msgs/msg/PoseStamped"](header=_header(stamp_ns, frame_id), pose=_pose(T))
        log = stamp_ns if log_time_ns is None else log_time_ns
        self._write(topic, "geometry_msgs/msg/PoseStamped", msg, log)

    def write_odometry(
        self,
        topic: str,
        stamp_ns: int,
        frame_id: str,
        child: str,
        T: np.ndarray,
        *,
        log_time_ns: int | None = None,
    ) -> None:
        """One nav_msgs/msg/Odometry (zero twist, zero covariances)."""
        cov = np.zeros(36)
        msg = _T["nav_msgs/msg/Odometry"](
            header=_header(stamp_ns, frame_id),
            child_frame_id=child,
            pose=_T["geometry_msgs/msg/PoseWithCovariance"](pose=_pose(T), covariance=cov),
            twist=_T["geometry_msgs/msg/TwistWithCovariance"](
                twist=_T["geometry_msgs/msg/Twist"](
                    linear=_T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
                    angular=_T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
                ),
                covariance=cov,
            ),
        )
        log = stamp_ns if log_time_ns is None else log_time_ns
        self._write(topic, "nav_msgs/msg/Odometry", msg, log)


def write_ros2_log(
    path: str | Path,
    clouds: list[tuple[int, np.ndarray]],
    poses: list[tuple[int, np.ndarray]],
    *,
    T_base_sensor: np.ndarray | None = None,
    pose_source: str = "tf+odom",
    points_topic: str = "/sonar/points",
    sensor_frame: str = "sonar_link",
    layout: str = "xyz",
    chunk_size: int = 1 << 20,
    compression: str = "zstd",
) -> Path:
    """A simulator-like log: clouds in sensor_frame; poses T_map_base_link on /tf and/or /odom
    (pose_source "tf", "odom", "pose" (PoseStamped on /pose) or "tf+odom"); base_link ->
    sensor_frame on /tf_static. Messages are written in log-time (= stamp) order."""
    T_bs = np.eye(4) if T_base_sensor is None else T_base_sensor
    events = [(s, 1, "cloud", p) for s, p in clouds] + [(s, 0, "pose", T) for s, T in poses]
    events.sort(key=lambda e: (e[0], e[1]))
    first = events[0][0] if events else 0
    with Ros2LogWriter(path, chunk_size=chunk_size, compression=compression) as w:
        w.write_tf(first, [("base_link", sensor_frame, T_bs)], static=True)
        for stamp, _, kind, obj in events:
            if kind == "cloud":
                w.write_cloud(points_topic, stamp, obj, frame_id=sensor_frame, layout=layout)
                continue
            if "tf" in pose_source:
                w.write_tf(stamp, [("map", "base_link", obj)])
            if "odom" in pose_source:
                w.write_odometry("/odom", stamp, "map", "base_link", obj)
            if pose_source == "pose":
                w.write_pose("/pose", stamp, "map", obj)
    return Path(path)


def write_foxglove_log(
    path: str | Path,
    clouds: list[tuple[int, np.ndarray]],
    poses: list[tuple[int, np.ndarray]],
    *,
    T_base_sensor: np.ndarray | None = None,
    pose_source: str = "tf",
    sensor_frame: str = "sonar_link",
    cloud_pose: np.ndarray | None = None,
) -> Path:
    """The same log with Foxglove schemas: foxglove.PointCloud on /sonar/points (x, y, z
    float32 + intensity, stride 16, with cloud_pose as the message's pose), FrameTransforms on
    /tf ("tf") or PoseInFrame on /pose ("pose"), base_link -> sensor_frame as FrameTransform."""
    import foxglove
    import foxglove.channels as ch
    import foxglove.messages as fm

    def stamp(ns: int):
        return fm.Timestamp(sec=ns // 10**9, nsec=ns % 10**9)

    def tf_msg(ns, parent, child, T):
        q = quat_xyzw(T)
        return fm.FrameTransform(
            timestamp=stamp(ns),
            parent_frame_id=parent,
            child_frame_id=child,
            translation=fm.Vector3(x=T[0, 3], y=T[1, 3], z=T[2, 3]),
            rotation=fm.Quaternion(x=q[0], y=q[1], z=q[2], w=q[3]),
        )

    def pose_msg(T):
        q = quat_xyzw(T)
        return fm.Pose(
            position=fm.Vector3(x=T[0, 3], y=T[1, 3], z=T[2, 3]),
            orientation=fm.Quaternion(x=q[0], y=q[1], z=q[2], w=q[3]),
        )

    T_bs = np.eye(4) if T_base_sensor is None else T_base_sensor
    ctx = foxglove.Context()
    F32 = fm.PackedElementFieldNumericType.Float32
    fields = [
        fm.PackedElementField(name=n, offset=4 * i, type=F32)
        for i, n in enumerate(["x", "y", "z", "intensity"])
    ]
    with foxglove.open_mcap(path, allow_overwrite=True, context=ctx):
        pc = ch.PointCloudChannel("/sonar/points", context=ctx)
        tfs = ch.FrameTransformsChannel("/tf", context=ctx)
        static = ch.FrameTransformChannel("/tf_static", context=ctx)
        pose_ch = ch.PoseInFrameChannel("/pose", context=ctx) if pose_source == "pose" else None
        first = min([s for s, _ in clouds] + [s for s, _ in poses])
        static.log(tf_msg(first, "base_link", sensor_frame, T_bs), log_time=first)
        events = [(s, 1, p) for s, p in clouds] + [(s, 0, T) for s, T in poses]
        for ns, is_cloud, obj in sorted(events, key=lambda e: (e[0], e[1])):
            if is_cloud:
                data = np.zeros((len(obj), 4), dtype="<f4")
                data[:, :3] = obj
                data[:, 3] = np.arange(len(obj)) % 100
                extra = {} if cloud_pose is None else {"pose": pose_msg(cloud_pose)}
                pc.log(
                    fm.PointCloud(
                        timestamp=stamp(ns),
                        frame_id=sensor_frame,
                        point_stride=16,
                        fields=fields,
                        data=data.tobytes(),
                        **extra,
                    ),
                    log_time=ns,
                )
            elif pose_ch is not None:
                pose_ch.log(
                    fm.PoseInFrame(timestamp=stamp(ns), frame_id="map", pose=pose_msg(obj)),
                    log_time=ns,
                )
            else:
                tfs.log(
                    fm.FrameTransforms(transforms=[tf_msg(ns, "map", "base_link", obj)]),
                    log_time=ns,
                )
    return Path(path)
