"""Property tests for the CDR, protobuf and TF decoders, against independent encoders (rosbags'
typestore, the foxglove SDK) and references (scipy rotations): random valid messages decode to
exactly what was encoded; cut-off or random bytes give InputError and nothing else."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from mcap_factory import _T, TYPESTORE
from scipy.spatial.transform import Rotation

from hfrecon.errors import InputError
from hfrecon.io import protobuf as pb
from hfrecon.io.messages import (
    decode_fox_frame_transform,
    decode_fox_frame_transforms,
    decode_fox_pointcloud,
    decode_fox_pose_in_frame,
    decode_odometry,
    decode_pose_stamped,
    decode_tf_message,
)
from hfrecon.io.tf import MAX_ABS_COORD, StampedTransform, TfCycleError, TransformBuffer

FAST = settings(max_examples=120, deadline=None)
names = st.text(st.characters(blacklist_characters="\0", blacklist_categories=("Cs",)), max_size=10)
anyfloat = st.floats(allow_nan=True, allow_infinity=True, width=64)
stamps = st.tuples(st.integers(-(2**31), 2**31 - 1), st.integers(0, 999_999_999))
ALLOWED = (InputError,)  # what a decoder may raise; the frame source counts these


def _header(stamp, frame):
    sec, nsec = stamp
    return _T["std_msgs/msg/Header"](
        stamp=_T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec), frame_id=frame
    )


def _ns(stamp) -> int:
    return stamp[0] * 1_000_000_000 + stamp[1]


def _same(a, b) -> None:
    np.testing.assert_array_equal(np.asarray(a, float), np.asarray(b, float))  # NaN == NaN


# ---- CDR (ROS 2) ----

transforms = st.lists(
    st.tuples(stamps, names, names, st.tuples(*[anyfloat] * 3), st.tuples(*[anyfloat] * 4)),
    max_size=4,
)


def _tf_cdr(items, little: bool) -> bytes:
    msg = _T["tf2_msgs/msg/TFMessage"](
        transforms=[
            _T["geometry_msgs/msg/TransformStamped"](
                header=_header(stamp, parent),
                child_frame_id=child,
                transform=_T["geometry_msgs/msg/Transform"](
                    translation=_T["geometry_msgs/msg/Vector3"](x=t[0], y=t[1], z=t[2]),
                    rotation=_T["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3]),
                ),
            )
            for stamp, parent, child, t, q in items
        ]
    )
    return bytes(TYPESTORE.serialize_cdr(msg, "tf2_msgs/msg/TFMessage", little_endian=little))


@FAST
@given(transforms, st.booleans())
def test_cdr_tf_message_round_trip(items, little):
    out = decode_tf_message(_tf_cdr(items, little))
    assert len(out) == len(items)
    for got, (stamp, parent, child, t, q) in zip(out, items, strict=True):
        assert (got.stamp_ns, got.parent, got.child) == (_ns(stamp), parent, child)
        _same(got.translation, t)
        _same(got.rotation, q)


def _pose(t, q):
    return _T["geometry_msgs/msg/Pose"](
        position=_T["geometry_msgs/msg/Point"](x=t[0], y=t[1], z=t[2]),
        orientation=_T["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3]),
    )


@FAST
@given(stamps, names, names, st.tuples(*[anyfloat] * 3), st.tuples(*[anyfloat] * 4), st.booleans())
def test_cdr_pose_messages_round_trip(stamp, frame, child, t, q, little):
    cov = np.arange(36, dtype=float)
    msgs = {
        "geometry_msgs/msg/PoseStamped": _T["geometry_msgs/msg/PoseStamped"](
            header=_header(stamp, frame), pose=_pose(t, q)
        ),
        "geometry_msgs/msg/PoseWithCovarianceStamped": _T[
            "geometry_msgs/msg/PoseWithCovarianceStamped"
        ](
            header=_header(stamp, frame),
            pose=_T["geometry_msgs/msg/PoseWithCovariance"](pose=_pose(t, q), covariance=cov),
        ),
    }
    for typename, msg in msgs.items():
        got = decode_pose_stamped(TYPESTORE.serialize_cdr(msg, typename, little_endian=little))
        assert (got.stamp_ns, got.parent, got.child) == (_ns(stamp), frame, "")
        _same(got.translation, t)
        _same(got.rotation, q)
    zero = _T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)
    odom = _T["nav_msgs/msg/Odometry"](
        header=_header(stamp, frame),
        child_frame_id=child,
        pose=_T["geometry_msgs/msg/PoseWithCovariance"](pose=_pose(t, q), covariance=cov),
        twist=_T["geometry_msgs/msg/TwistWithCovariance"](
            twist=_T["geometry_msgs/msg/Twist"](linear=zero, angular=zero), covariance=cov
        ),
    )
    buf = TYPESTORE.serialize_cdr(odom, "nav_msgs/msg/Odometry", little_endian=little)
    got = decode_odometry(buf)
    assert (got.stamp_ns, got.parent, got.child) == (_ns(stamp), frame, child)
    _same(got.translation, t)
    _same(got.rotation, q)


@FAST
@given(transforms.filter(bool), st.booleans(), st.data())
def test_cdr_cut_off_anywhere_is_an_input_error(items, little, data):
    buf = _tf_cdr(items, little)
    cut = data.draw(st.integers(0, len(buf) - 1))
    try:
        out = decode_tf_message(buf[:cut])
    except ALLOWED:
        return
    assert len(out) < len(items) or cut >= len(buf) - 3  # only trailing padding may go


@FAST
@given(st.binary(max_size=200))
def test_cdr_random_bytes_are_an_input_error_or_a_message(buf):
    for decode in (decode_tf_message, decode_pose_stamped, decode_odometry):
        try:
            decode(b"\0\1\0\0" + buf)
        except ALLOWED:
            pass


# ---- protobuf (Foxglove), encoded by the foxglove SDK ----

finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
fox_stamps = st.tuples(st.integers(0, 2**32 - 1), st.integers(0, 999_999_999))


def _fox_tf(stamp, parent, child, t, q):
    import foxglove.messages as fm

    return fm.FrameTransform(
        timestamp=fm.Timestamp(sec=stamp[0], nsec=stamp[1]),
        parent_frame_id=parent,
        child_frame_id=child,
        translation=fm.Vector3(x=t[0], y=t[1], z=t[2]),
        rotation=fm.Quaternion(x=q[0], y=q[1], z=q[2], w=q[3]),
    )


fox_items = st.lists(
    st.tuples(fox_stamps, names, names, st.tuples(*[anyfloat] * 3), st.tuples(*[anyfloat] * 4)),
    max_size=4,
)


@FAST
@given(fox_items)
def test_protobuf_frame_transforms_round_trip(items):
    import foxglove.messages as fm

    msgs = [_fox_tf(*i) for i in items]
    got = decode_fox_frame_transforms(fm.FrameTransforms(transforms=msgs).encode())
    single = [decode_fox_frame_transform(m.encode())[0] for m in msgs]
    assert len(got) == len(items) == len(single)
    for g, s, (stamp, parent, child, t, q) in zip(got, single, items, strict=True):
        for x in (g, s):
            assert (x.stamp_ns, x.parent, x.child) == (_ns(stamp), parent, child)
            _same(x.translation, t)
            _same(x.rotation, q)


@FAST
@given(fox_stamps, names, st.tuples(*[anyfloat] * 3), st.tuples(*[anyfloat] * 4))
def test_protobuf_pose_in_frame_round_trip(stamp, frame, t, q):
    import foxglove.messages as fm

    msg = fm.PoseInFrame(
        timestamp=fm.Timestamp(sec=stamp[0], nsec=stamp[1]),
        frame_id=frame,
        pose=fm.Pose(
            position=fm.Vector3(x=t[0], y=t[1], z=t[2]),
            orientation=fm.Quaternion(x=q[0], y=q[1], z=q[2], w=q[3]),
        ),
    )
    got = decode_fox_pose_in_frame(msg.encode())
    assert (got.stamp_ns, got.parent) == (_ns(stamp), frame)
    _same(got.translation, t)
    _same(got.rotation, q)


@FAST
@given(
    st.lists(st.tuples(finite, finite, finite), max_size=20),
    st.sampled_from(["Float32", "Float64", "Int16"]),
    st.integers(0, 6),
    fox_stamps,
    names,
)
def test_protobuf_point_cloud_round_trip(points, typ, pad, stamp, frame):
    import foxglove.messages as fm

    dt = {"Float32": "<f4", "Float64": "<f8", "Int16": "<i2"}[typ]
    size = np.dtype(dt).itemsize
    pts = np.array(points, float).reshape(-1, 3)
    if typ == "Int16":
        pts = np.clip(np.round(pts), -32768, 32767)
    else:
        with np.errstate(over="ignore"):
            pts = pts.astype(dt).astype(float)
        assume(np.isfinite(pts).all())
    stride = 3 * size + pad
    rec = np.zeros((len(pts), stride), np.uint8)
    for i in range(3):
        rec[:, i * size : (i + 1) * size] = pts[:, i].astype(dt).view(np.uint8).reshape(-1, size)
    kind = getattr(fm.PackedElementFieldNumericType, typ)
    msg = fm.PointCloud(
        timestamp=fm.Timestamp(sec=stamp[0], nsec=stamp[1]),
        frame_id=frame,
        point_stride=stride,
        fields=[
            fm.PackedElementField(name=a, offset=i * size, type=kind) for i, a in enumerate("xyz")
        ],
        data=rec.tobytes(),
    )
    got = decode_fox_pointcloud(msg.encode())
    assert (got.stamp_ns, got.frame_id) == (_ns(stamp), frame)
    np.testing.assert_array_equal(got.points, pts)


DECODERS = [
    decode_fox_frame_transform,
    decode_fox_frame_transforms,
    decode_fox_pose_in_frame,
    decode_fox_pointcloud,
]


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=120))
def test_protobuf_random_bytes_are_an_input_error_or_a_message(buf):
    try:
        pb.parse(buf)
    except ALLOWED:
        pass
    for decode in DECODERS:
        try:
            decode(buf)
        except ALLOWED:
            pass


@FAST
@given(fox_items.filter(bool), st.data())
def test_protobuf_cut_off_anywhere_is_an_input_error_or_fewer_fields(items, data):
    import foxglove.messages as fm

    buf = fm.FrameTransforms(transforms=[_fox_tf(*i) for i in items]).encode()
    cut = data.draw(st.integers(0, len(buf)))
    try:
        out = decode_fox_frame_transforms(buf[:cut])
    except ALLOWED:
        return
    assert len(out) <= len(items)


# ---- TF buffer: random trees against matrix products, random edges against cycles ----


def _T_of(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    T = np.eye(4)
    T[:3, :3] = Rotation.random(rng=rng).as_matrix()
    T[:3, 3] = rng.normal(size=3) * 5
    return T


def _sample(stamp, parent, child, T):
    return StampedTransform(
        stamp, parent, child, T[:3, 3], Rotation.from_matrix(T[:3, :3]).as_quat()
    )


@st.composite
def trees(draw):
    """A random tree over frames f0..fn (each frame's parent is an earlier frame)."""
    n = draw(st.integers(1, 7))
    parents = [draw(st.integers(0, i)) for i in range(n)]  # parent of f(i+1)
    seeds = draw(st.lists(st.integers(0, 2**16), min_size=n, max_size=n))
    static = draw(st.lists(st.booleans(), min_size=n, max_size=n))
    return parents, seeds, static


def _up(parents, i):
    path = [i]
    while path[-1] != 0:
        path.append(parents[path[-1] - 1])
    return path


@FAST
@given(trees(), st.data())
def test_tf_lookup_is_the_product_along_the_tree(tree, data):
    parents, seeds, static = tree
    b = TransformBuffer()
    edge = {}
    for i, (p, seed, s) in enumerate(zip(parents, seeds, static, strict=True), start=1):
        edge[i] = _T_of(seed)
        b.add(_sample(0, f"f{p}", f"f{i}", edge[i]), static=s)
    n = len(parents)
    src = data.draw(st.integers(0, n))
    dst = data.draw(st.integers(0, n))

    def to_root(i):
        T = np.eye(4)
        for j in reversed(_up(parents, i)[:-1]):
            T = T @ edge[j]
        return T

    want = np.linalg.inv(to_root(dst)) @ to_root(src)
    np.testing.assert_allclose(b.lookup(f"f{dst}", f"f{src}", 0), want, atol=1e-9)
    assert b.root(f"f{src}") == "f0"


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 5), st.integers(0, 5)), max_size=12))
def test_tf_random_edges_stay_a_tree_or_name_a_real_cycle(edges):
    b = TransformBuffer()
    parent: dict[int, int] = {}
    for p, c in edges:
        try:
            b.add(StampedTransform(0, f"f{p}", f"f{c}", (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0)))
        except TfCycleError as e:
            cyc = [int(f[1:]) for f in e.cycle]
            assert cyc[0] == cyc[-1] == c and cyc[-2] == p
            for a, ch in zip(cyc[:-2], cyc[1:-1], strict=True):  # all but the new edge exist
                assert parent[ch] == a
            continue
        parent[c] = p
    for f in range(6):  # every frame reaches a root without repeating a frame
        path = b.path_to_root(f"f{f}")
        assert len(path) == len(set(path)) and b.parent(path[-1]) is None


@FAST
@given(st.tuples(*[anyfloat] * 3), st.tuples(*[anyfloat] * 4))
def test_tf_non_poses_are_refused_and_poses_kept(t, q):
    b = TransformBuffer()
    n = float(np.sqrt(sum(v * v for v in q))) if np.isfinite(q).all() else float("nan")
    ok = bool(np.all(np.abs(t) <= MAX_ABS_COORD) and np.isfinite(n) and n >= 1e-12)
    assert b.add(StampedTransform(0, "map", "base_link", t, q)) == ok
    assert (b.parent("base_link") == "map") == ok
    if ok:
        T = b.lookup("map", "base_link", 0)
        assert np.isfinite(T).all()
        np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-9)


@pytest.mark.parametrize("typename", ["tf2_msgs/msg/TFMessage"])
def test_a_big_endian_tf_message_is_read(typename):
    item = ((1, 2), "map", "base_link", (1.0, 2.0, 3.0), (0.0, 0.0, 0.0, 1.0))
    (got,) = decode_tf_message(_tf_cdr([item], little=False))
    assert got.stamp_ns == 1_000_000_002 and got.child == "base_link"
