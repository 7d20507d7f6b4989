"""Schema name -> decoder for every message hfrecon reads, ROS 2 (CDR) and Foxglove (protobuf).

Each decoder turns one message's bytes into a `CloudMsg` (clouds), a list of
`StampedTransform` (TF topics) or one `StampedTransform` whose child is left empty (pose
topics: the pose of the body that carries the sensor in the message's frame). ROS 1 messages
(bags, or MCAP with the ros1 encoding) are deserialised by rosbags and read from its objects."""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from hfrecon.errors import InputError
from hfrecon.io import protobuf as pb
from hfrecon.io.cdr import CUT_OFF, CdrReader, cut_off
from hfrecon.io.pointcloud2 import (
    AXES,
    CloudMsg,
    cloud_from_layout,
    decode_pointcloud2,
    unpack_xyz,
)
from hfrecon.io.sonar_image import decode_projected_sonar_image
from hfrecon.io.tf import StampedTransform, normalise_quat, quat_matrix

CLOUD, TF, POSE = "cloud", "tf", "pose"
IMAGE = "image"  # an FLS image: the frame source turns it into arcs (hfrecon.io.fls_frontend)


@dataclass(frozen=True)
class Codec:
    """How one schema is decoded: its kind, its wire encoding and the decoder."""

    kind: str
    encoding: str  # the message encoding it needs: "cdr", "protobuf" or "ros1"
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


_ORIGIN = (0.0, 0.0, 0.0)
_IDENTITY = (0.0, 0.0, 0.0, 1.0)


def _fox_vec(f, num: int, absent: tuple[float, ...]) -> tuple[float, ...]:
    """A Vector3/Quaternion sub-message; an absent one is the origin/identity (an unset field),
    a present one is taken as it is (a zero quaternion there is refused downstream)."""
    m = pb.get_message(f, num)
    if m is None:
        return absent
    return tuple(pb.get_double(m, i) for i in range(1, len(absent) + 1))


def _fox_pose(f) -> tuple[tuple[float, ...], tuple[float, ...]]:
    pose = pb.get_message(f, 3)
    if pose is None:
        return _ORIGIN, _IDENTITY
    return _fox_vec(pose, 1, _ORIGIN), _fox_vec(pose, 2, _IDENTITY)


def decode_fox_pointcloud(buf) -> CloudMsg:
    """foxglove.PointCloud -> points in frame_id (the message's own pose applied)."""
    f = pb.parse(buf)
    frame = pb.get_string(f, 2)
    stride = pb.get_fixed32(f, 4)
    fields = {}
    for raw in pb.get_messages(f, 5):
        pf = pb.parse(raw)
        fields.setdefault(pb.get_string(pf, 1), (pb.get_fixed32(pf, 2), pb.get_varint(pf, 3)))
    blobs = pb.get_messages(f, 6)
    data = blobs[-1] if blobs else memoryview(b"")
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
    if n and (any(t) or q != _IDENTITY):
        unit = normalise_quat(q)
        if unit is None or not np.isfinite(t).all():
            raise InputError(f"foxglove.PointCloud pose is no pose (position {t}, rotation {q})")
        points = points @ quat_matrix(unit).T + t
    return CloudMsg(_fox_stamp(f), frame, points)


def _fox_transform(f) -> StampedTransform:
    return StampedTransform(
        _fox_stamp(f),
        pb.get_string(f, 2),
        pb.get_string(f, 3),
        _fox_vec(f, 4, _ORIGIN),
        _fox_vec(f, 5, _IDENTITY),
    )


def decode_fox_frame_transform(buf) -> list[StampedTransform]:
    """foxglove.FrameTransform -> [its transform]."""
    return [_fox_transform(pb.parse(buf))]


def decode_fox_frame_transforms(buf) -> list[StampedTransform]:
    """foxglove.FrameTransforms -> its transforms."""
    return [_fox_transform(pb.parse(raw)) for raw in pb.get_messages(pb.parse(buf), 1)]


def decode_fox_pose_in_frame(buf) -> StampedTransform:
    """foxglove.PoseInFrame -> the pose in frame_id."""
    f = pb.parse(buf)
    t, q = _fox_pose(f)
    return StampedTransform(_fox_stamp(f), pb.get_string(f, 2), "", t, q)


# ---- ROS 1 (rosbags objects) ----

TF_MSG_ROS1 = "geometry_msgs/TransformStamped[] transforms"  # tf2_msgs/TFMessage.msg


@functools.cache
def _ros1_store():
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC)
    if "tf2_msgs/msg/TFMessage" not in store.types:  # rosbags' noetic store leaves it out
        store.register(get_types_from_msg(TF_MSG_ROS1, "tf2_msgs/msg/TFMessage"))
    return store


def _ros1(typename: str, read: Callable) -> Callable:
    """A decoder: ROS 1 bytes -> rosbags object -> read(object)."""

    def decode(buf):
        try:
            msg = _ros1_store().deserialize_ros1(bytes(buf), typename)
        except Exception as e:  # rosbags raises struct, index and its own errors on bad bytes
            raise InputError(f"{typename} message does not deserialise ({e})"[:200]) from None
        return read(msg)

    return decode


def _obj_stamp(header) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def _obj_pose(p) -> tuple[tuple[float, ...], tuple[float, ...]]:
    o = p.orientation
    return (p.position.x, p.position.y, p.position.z), (o.x, o.y, o.z, o.w)


def _obj_cloud(m) -> CloudMsg:
    fields: dict[str, tuple[int, int]] = {}
    for f in m.fields:
        fields.setdefault(f.name, (int(f.offset), int(f.datatype)))
    return cloud_from_layout(
        _obj_stamp(m.header),
        m.header.frame_id,
        int(m.height),
        int(m.width),
        fields,
        bool(m.is_bigendian),
        int(m.point_step),
        int(m.row_step),
        memoryview(m.data),
    )


def _obj_tf(m) -> list[StampedTransform]:
    out = []
    for ts in m.transforms:
        t, r = ts.transform.translation, ts.transform.rotation
        out.append(
            StampedTransform(
                _obj_stamp(ts.header),
                ts.header.frame_id,
                ts.child_frame_id,
                (t.x, t.y, t.z),
                (r.x, r.y, r.z, r.w),
            )
        )
    return out


def _obj_pose_stamped(m) -> StampedTransform:
    pose = m.pose.pose if hasattr(m.pose, "covariance") else m.pose
    return StampedTransform(_obj_stamp(m.header), m.header.frame_id, "", *_obj_pose(pose))


def _obj_odometry(m) -> StampedTransform:
    t, q = _obj_pose(m.pose.pose)
    return StampedTransform(_obj_stamp(m.header), m.header.frame_id, m.child_frame_id, t, q)


_ROS1_READERS = {
    "sensor_msgs/msg/PointCloud2": (CLOUD, _obj_cloud),
    "tf2_msgs/msg/TFMessage": (TF, _obj_tf),
    "geometry_msgs/msg/PoseStamped": (POSE, _obj_pose_stamped),
    "geometry_msgs/msg/PoseWithCovarianceStamped": (POSE, _obj_pose_stamped),
    "nav_msgs/msg/Odometry": (POSE, _obj_odometry),
}
ROS1_CODECS = {
    name: Codec(kind, "ros1", _ros1(name, read)) for name, (kind, read) in _ROS1_READERS.items()
}

CODECS: dict[str, Codec] = {
    "sensor_msgs/msg/PointCloud2": Codec(CLOUD, "cdr", decode_pointcloud2),
    "tf2_msgs/msg/TFMessage": Codec(TF, "cdr", decode_tf_message),
    "geometry_msgs/msg/PoseStamped": Codec(POSE, "cdr", decode_pose_stamped),
    "geometry_msgs/msg/PoseWithCovarianceStamped": Codec(POSE, "cdr", decode_pose_stamped),
    "nav_msgs/msg/Odometry": Codec(POSE, "cdr", decode_odometry),
    "marine_acoustic_msgs/msg/ProjectedSonarImage": Codec(
        IMAGE, "cdr", decode_projected_sonar_image
    ),
    "foxglove.PointCloud": Codec(CLOUD, "protobuf", decode_fox_pointcloud),
    "foxglove.FrameTransform": Codec(TF, "protobuf", decode_fox_frame_transform),
    "foxglove.FrameTransforms": Codec(TF, "protobuf", decode_fox_frame_transforms),
    "foxglove.PoseInFrame": Codec(POSE, "protobuf", decode_fox_pose_in_frame),
}


def codec_for(schema_name: str, encoding: str | None = None) -> Codec | None:
    """The codec of a schema name (for a message encoding: "ros1" has its own decoders, the
    others are checked against `Codec.encoding` by the caller); ROS 1 style names (pkg/Type)
    map to their ROS 2 names."""
    table = ROS1_CODECS if encoding == "ros1" else CODECS
    if schema_name in table:
        return table[schema_name]
    if schema_name.count("/") == 1:  # sensor_msgs/PointCloud2: same kind, its encoding is checked
        pkg, typ = schema_name.split("/")
        return table.get(f"{pkg}/msg/{typ}")
    return None
