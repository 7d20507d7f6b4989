"""Writes small ROS 2 bag folders and ROS 1 .bag files for tests, with rosbags' writers and
typestores (an encoder independent of hfrecon's decoders).

    write_bag(path, clouds, poses, kind="ros2" | "ros1", storage="mcap" | "sqlite3")

clouds: list of (stamp_ns, points (N, 3)); poses: list of (stamp_ns, T_map_base_link (4, 4)).
The layout is the simulator's: /sonar/points (x, y, z float32) in sonar_link, /tf map ->
base_link, /tf_static base_link -> sonar_link (T_base_sensor)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from mcap_factory import pack_points, quat_xyzw
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

STORES = {"ros2": get_typestore(Stores.ROS2_HUMBLE), "ros1": get_typestore(Stores.ROS1_NOETIC)}
if "tf2_msgs/msg/TFMessage" not in STORES["ros1"].types:  # not in rosbags' noetic store
    STORES["ros1"].register(
        get_types_from_msg("geometry_msgs/TransformStamped[] transforms", "tf2_msgs/msg/TFMessage")
    )
_CODE = {"i1": 1, "u1": 2, "i2": 3, "u2": 4, "i4": 5, "u4": 6, "f4": 7, "f8": 8}


class _Msgs:
    """Message objects of one typestore (ROS 1 headers carry a seq, ROS 2 ones do not)."""

    def __init__(self, kind: str):
        self.kind = kind
        self.store = STORES[kind]
        self.T = self.store.types

    def header(self, stamp_ns: int, frame: str):
        stamp = self.T["builtin_interfaces/msg/Time"](
            sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9
        )
        extra = {"seq": 0} if self.kind == "ros1" else {}
        return self.T["std_msgs/msg/Header"](stamp=stamp, frame_id=frame, **extra)

    def cloud(self, stamp_ns: int, points: np.ndarray, frame: str = "sonar_link"):
        p = pack_points(points)
        return self.T["sensor_msgs/msg/PointCloud2"](
            header=self.header(stamp_ns, frame),
            height=p.height,
            width=p.width,
            fields=[
                self.T["sensor_msgs/msg/PointField"](name=n, offset=o, datatype=_CODE[t], count=1)
                for n, o, t in p.fields
            ],
            is_bigendian=False,
            point_step=p.point_step,
            row_step=p.row_step,
            data=np.frombuffer(p.data, dtype=np.uint8),
            is_dense=True,
        )

    def tf(self, stamp_ns: int, parent: str, child: str, T: np.ndarray):
        q = quat_xyzw(T)
        ts = self.T["geometry_msgs/msg/TransformStamped"](
            header=self.header(stamp_ns, parent),
            child_frame_id=child,
            transform=self.T["geometry_msgs/msg/Transform"](
                translation=self.T["geometry_msgs/msg/Vector3"](x=T[0, 3], y=T[1, 3], z=T[2, 3]),
                rotation=self.T["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3]),
            ),
        )
        return self.T["tf2_msgs/msg/TFMessage"](transforms=[ts])

    def serialise(self, msg, typename: str) -> bytes:
        if self.kind == "ros1":
            return bytes(self.store.serialize_ros1(msg, typename))
        return bytes(self.store.serialize_cdr(msg, typename))


def write_bag(
    path: str | Path,
    clouds: list[tuple[int, np.ndarray]],
    poses: list[tuple[int, np.ndarray]],
    *,
    kind: str = "ros2",
    storage: str = "mcap",
    T_base_sensor: np.ndarray | None = None,
) -> Path:
    """A ROS 2 bag folder (kind "ros2", storage "mcap" or "sqlite3") or a ROS 1 .bag file."""
    path = Path(path)
    m = _Msgs(kind)
    if kind == "ros1":
        from rosbags.rosbag1 import Writer

        writer = Writer(path)
    else:
        from rosbags.rosbag2 import StoragePlugin, Writer

        plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
        writer = Writer(path, version=8, storage_plugin=plugin)
    PC2, TFM = "sensor_msgs/msg/PointCloud2", "tf2_msgs/msg/TFMessage"
    T_bs = np.eye(4) if T_base_sensor is None else T_base_sensor
    events = [(s, 1, p) for s, p in clouds] + [(s, 0, T) for s, T in poses]
    events.sort(key=lambda e: (e[0], e[1]))
    with writer:
        c_pts = writer.add_connection("/sonar/points", PC2, typestore=m.store)
        c_tf = writer.add_connection("/tf", TFM, typestore=m.store)
        c_static = writer.add_connection("/tf_static", TFM, typestore=m.store)
        first = events[0][0]
        static = m.tf(first, "base_link", "sonar_link", T_bs)
        writer.write(c_static, first, m.serialise(static, TFM))
        for stamp, is_cloud, obj in events:
            if is_cloud:
                writer.write(c_pts, stamp, m.serialise(m.cloud(stamp, obj), PC2))
            else:
                writer.write(c_tf, stamp, m.serialise(m.tf(stamp, "map", "base_link", obj), TFM))
    return path
