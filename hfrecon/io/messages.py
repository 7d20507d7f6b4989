"""Schema name -> decoder for every message hfrecon reads, ROS 2 (CDR) and Foxglove (protobuf).

Each decoder turns one message's bytes into a `CloudMsg` (clouds), a list of
`StampedTransform` (TF topics) or one `StampedTransform` whose child is left empty (pose
topics: the pose of the body that carries the sensor in the message's frame)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from hfrecon.errors import InputError
from hfrecon.io import protobuf as pb
from hfrecon.io.cdr import CUT_OFF, CdrReader, cut_off
from hfrecon.io.pointcloud2 import AXES, CloudMsg, decode_pointcloud2, unpack_xyz
from hfrecon.io.tf import StampedTransform, normalise_quat, quat_matrix

CLOUD, TF, POSE = "cloud", "tf", "pose"


@dataclass(frozen=True)
class Codec:
    """How one schema is decoded: its kind, its wire encoding and the decoder."""

    kind: str
    encoding: str  # the MCAP message encoding it needs: "cdr" or "protobuf"
    decode: Callable


# ---- ROS 2 (CDR) ----


def _ros_pose(r: CdrReader) -> tuple[tuple[float, ...], tuple[float, ...]]:
    v = r.f64s(7)  # position xyz, orientation xyzw
    return v[:3], v[3:]


def decode_tf_message(buf) -> list[StampedTransform]:
    """tf2_msgs/msg/TFMessage -> its transforms."""
    r = CdrReader(buf)
    out = []
    try:
        for _ in range(r.u32()):
            stamp, parent = r.header()
            child = r.string()
            v = r.f64s(7)  # translation xyz, rotation xyzw
            out.append(StampedTransform(stamp, parent, child, v[:3], v[3:]))
    except CUT_OFF as e:
        raise cut_off("TFMessage", e) from None
    return out


def decode_pose_stamped(buf) -> StampedTransform:
    """geometry_msgs/msg/PoseStamped (or PoseWithCovarianceStamped: covariance follows)."""
    r = CdrReader(buf)
    try:
        stamp, frame = r.header()
        t, q = _ros_pose(r)
    except CUT_OFF as e:
        raise cut_off("PoseStamped", e) from None
    return StampedTransform(stamp, frame, "", t, q)


def decode_odometry(buf) -> StampedTransform:
    """nav_msgs/msg/Odometry -> pose of child_frame_id in header.frame_id."""
    r = CdrReader(buf)
    try:
        stamp, frame = r.header()
        child = r.string()
        t, q = _ros_pose(r)
    except CUT_OFF as e:
        raise cut_off("Odometry", e) from None
    return StampedTransform(stamp, frame, child, t, q)


# ---- Foxglove (protobuf) ----

# foxglove.PackedElementField.NumericType -> numpy base type
FOXGLOVE_TYPES = {1: "u1", 2: "i1", 3: "u2", 4: "i2", 5: "u4", 6: "i4", 7: "f4", 8: "f8"}


def _fox_stamp(f) -> int:
    ts = pb.get_message(f, 1)
    if ts is None:
        return 0
    return pb.get_varint(ts, 1) * 1_000_000_000 + pb.get_varint(ts, 2)


def _fox_vec(f, num: int, n: int) -> np.ndarray | None:
    m = pb.get_message(f, num)
    if m is None:
        return None
    return np.array([pb.get_double(m, i) for i in range(1, n + 1)])


def _fox_pose(f) -> tuple[np.ndarray, np.ndarray]:
    pose = pb.get_message(f, 3)
    if pose is None:
        return np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0])
    t = _fox_vec(pose, 1, 3)
    q = _fox_vec(pose, 2, 4)
    return (np.zeros(3) if t is None else t), normalise_quat(np.zeros(4) if q is None else q)


def decode_fox_pointcloud(buf) -> CloudMsg:
    """foxglove.PointCloud -> points in frame_id (the message's own pose applied)."""
    f = pb.parse(buf)
    frame = pb.get_string(f, 2)
    stride = pb.get_fixed32(f, 4)
    fields = {}
    for raw in f.get(5, []):
        pf = pb.parse(raw)
        fields.setdefault(pb.get_string(pf, 1), (pb.get_fixed32(pf, 2), pb.get_varint(pf, 3)))
    data = f.get(6, [memoryview(b"")])[-1]
    xyz = []
    for axis in AXES:
        if axis not in fields:
            xyz.append(None)
            continue
        off, typ = fields[axis]
        if typ not in FOXGLOVE_TYPES:
            raise InputError(f"foxglove.PointCloud field {axis!r} has unknown type {typ}")
        xyz.append((off, FOXGLOVE_TYPES[typ]))
    if sum(a is not None for a in xyz) < 2:
        raise InputError(
            f"foxglove.PointCloud has fewer than 2 of x, y, z (fields: {list(fields)})"
        )
    n = len(data) // stride if stride > 0 else 0
    points = unpack_xyz(data, xyz, stride, n) if n else np.empty((0, 3))
    t, q = _fox_pose(f)
    if n and (np.any(t) or q[3] != 1.0):
        points = points @ quat_matrix(q).T + t
    return CloudMsg(_fox_stamp(f), frame, points)


def _fox_transform(f) -> StampedTransform:
    t = _fox_vec(f, 4, 3)
    q = _fox_vec(f, 5, 4)
    return StampedTransform(
        _fox_stamp(f),
        pb.get_string(f, 2),
        pb.get_string(f, 3),
        np.zeros(3) if t is None else t,
        np.zeros(4) if q is None else q,
    )


def decode_fox_frame_transform(buf) -> list[StampedTransform]:
    """foxglove.FrameTransform -> [its transform]."""
    return [_fox_transform(pb.parse(buf))]


def decode_fox_frame_transforms(buf) -> list[StampedTransform]:
    """foxglove.FrameTransforms -> its transforms."""
    return [_fox_transform(pb.parse(raw)) for raw in pb.parse(buf).get(1, [])]


def decode_fox_pose_in_frame(buf) -> StampedTransform:
    """foxglove.PoseInFrame -> the pose in frame_id."""
    f = pb.parse(buf)
    t, q = _fox_pose(f)
    return StampedTransform(_fox_stamp(f), pb.get_string(f, 2), "", t, q)


CODECS: dict[str, Codec] = {
    "sensor_msgs/msg/PointCloud2": Codec(CLOUD, "cdr", decode_pointcloud2),
    "tf2_msgs/msg/TFMessage": Codec(TF, "cdr", decode_tf_message),
    "geometry_msgs/msg/PoseStamped": Codec(POSE, "cdr", decode_pose_stamped),
    "geometry_msgs/msg/PoseWithCovarianceStamped": Codec(POSE, "cdr", decode_pose_stamped),
    "nav_msgs/msg/Odometry": Codec(POSE, "cdr", decode_odometry),
    "foxglove.PointCloud": Codec(CLOUD, "protobuf", decode_fox_pointcloud),
    "foxglove.FrameTransform": Codec(TF, "protobuf", decode_fox_frame_transform),
    "foxglove.FrameTransforms": Codec(TF, "protobuf", decode_fox_frame_transforms),
    "foxglove.PoseInFrame": Codec(POSE, "protobuf", decode_fox_pose_in_frame),
}


def codec_for(schema_name: str) -> Codec | None:
    """The codec of a schema name; ROS 1 style names (pkg/Type) map to their ROS 2 names."""
    if schema_name in CODECS:
        return CODECS[schema_name]
    if schema_name.count("/") == 1:  # sensor_msgs/PointCloud2: same kind, its encoding is checked
        pkg, typ = schema_name.split("/")
        return CODECS.get(f"{pkg}/msg/{typ}")
    return None
