"""PointCloud2 decoding: every layout, exact values, a property test over random layouts."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap_factory import _T, LAYOUTS, TYPESTORE, pack_points

from hfrecon.errors import InputError
from hfrecon.io.pointcloud2 import decode_pointcloud2, unpack_xyz

CODE = {"i1": 1, "u1": 2, "i2": 3, "u2": 4, "i4": 5, "u4": 6, "f4": 7, "f8": 8}


def cdr_cloud(
    fields,
    *,
    height,
    width,
    point_step,
    row_step,
    data,
    big_endian=False,
    frame="sonar_link",
    stamp_ns=1_500_000_007,
    cdr_le=True,
) -> bytes:
    """Serialise a PointCloud2 with rosbags (an encoder independent of hfrecon)."""
    msg = _T["sensor_msgs/msg/PointCloud2"](
        header=_T["std_msgs/msg/Header"](
            stamp=_T["builtin_interfaces/msg/Time"](
                sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9
            ),
            frame_id=frame,
        ),
        height=height,
        width=width,
        fields=[
            _T["sensor_msgs/msg/PointField"](name=n, offset=o, datatype=CODE[t], count=1)
            for n, o, t in fields
        ],
        is_bigendian=big_endian,
        point_step=point_step,
        row_step=row_step,
        data=np.frombuffer(data, dtype=np.uint8),
        is_dense=True,
    )
    return bytes(TYPESTORE.serialize_cdr(msg, "sensor_msgs/msg/PointCloud2", little_endian=cdr_le))


def encode(points, **kw) -> bytes:
    p = pack_points(points, **kw)
    return cdr_cloud(
        p.fields,
        height=p.height,
        width=p.width,
        point_step=p.point_step,
        row_step=p.row_step,
        data=p.data,
        big_endian=p.big_endian,
    )


def f32(points: np.ndarray) -> np.ndarray:
    return points.astype(np.float32).astype(np.float64)


POINTS = np.random.default_rng(1).normal(size=(24, 3)) * 7


@pytest.mark.parametrize("layout", sorted(LAYOUTS))
@pytest.mark.parametrize("big_endian", [False, True])
def test_every_named_layout_decodes_exactly(layout, big_endian):
    msg = decode_pointcloud2(encode(POINTS, layout=layout, big_endian=big_endian))
    fields = LAYOUTS[layout][0]
    types = {n: t for n, _, t in fields}
    expected = np.stack(
        [POINTS[:, i].astype(types[a]).astype(np.float64) for i, a in enumerate("xyz")], axis=1
    )
    assert msg.stamp_ns == 1_500_000_007 and msg.frame_id == "sonar_link"
    assert msg.points.dtype == np.float64 and msg.points.shape == (24, 3)
    np.testing.assert_array_equal(msg.points, expected)


def test_pcl_pointxyzi_is_32_bytes_with_padding():
    assert LAYOUTS["pcl_xyzi"][1] == 32
    msg = decode_pointcloud2(encode(POINTS, layout="pcl_xyzi"))
    np.testing.assert_array_equal(msg.points, f32(POINTS))


def test_organised_cloud_with_row_padding():
    # 4 rows x 6 columns, 13 junk bytes at the end of every row
    msg = decode_pointcloud2(encode(POINTS, layout="xyzi", height=4, row_pad=13))
    np.testing.assert_array_equal(msg.points, f32(POINTS))


def test_big_endian_cdr_encapsulation():
    p = pack_points(POINTS, layout="xyz64")
    buf = cdr_cloud(
        p.fields, height=1, width=24, point_step=24, row_step=24 * 24, data=p.data, cdr_le=False
    )
    assert buf[1] == 0  # CDR_BE
    np.testing.assert_array_equal(decode_pointcloud2(buf).points, POINTS)


def test_nan_and_inf_are_returned_for_the_source_to_drop():
    pts = POINTS.copy()
    pts[3, 1] = np.nan
    pts[5, 2] = np.inf
    out = decode_pointcloud2(encode(pts, layout="xyz")).points
    assert np.isnan(out[3, 1]) and np.isinf(out[5, 2])
    np.testing.assert_array_equal(np.isfinite(out).all(axis=1).sum(), 22)


def test_empty_cloud_is_zero_points():
    msg = decode_pointcloud2(encode(np.empty((0, 3)), layout="xyz"))
    assert msg.points.shape == (0, 3)


def test_missing_axis_is_an_input_error():
    fields = [("x", 0, "f4"), ("y", 4, "f4"), ("intensity", 8, "f4")]
    buf = cdr_cloud(fields, height=1, width=2, point_step=12, row_step=24, data=bytes(24))
    with pytest.raises(InputError, match="no 'z' field"):
        decode_pointcloud2(buf)


def test_short_data_is_an_input_error():
    buf = cdr_cloud(
        LAYOUTS["xyz"][0], height=1, width=5, point_step=12, row_step=60, data=bytes(48)
    )
    with pytest.raises(InputError, match="needs 60"):
        decode_pointcloud2(buf)


def test_field_past_point_step_is_an_input_error():
    fields = [("x", 0, "f4"), ("y", 4, "f4"), ("z", 10, "f4")]
    buf = cdr_cloud(fields, height=1, width=1, point_step=12, row_step=12, data=bytes(12))
    with pytest.raises(InputError, match="overruns point_step"):
        decode_pointcloud2(buf)


def test_cut_off_message_is_an_input_error():
    buf = encode(POINTS, layout="xyz")
    with pytest.raises(InputError):
        decode_pointcloud2(buf[:40])


def test_unpack_missing_axis_fills_zero():
    data = np.array([[1, 2], [3, 4]], dtype="<f4").tobytes()
    out = unpack_xyz(data, [(0, "f4"), (4, "f4"), None], 8, 2)
    np.testing.assert_array_equal(out, [[1, 2, 0], [3, 4, 0]])


# ---- property test: random valid layouts against a struct-based reference ----

TYPES = ["f4", "f8", "i2", "u2", "i4", "u1"]
STRUCT = {"f4": "f", "f8": "d", "i2": "h", "u2": "H", "i4": "i", "u4": "I", "u1": "B", "i1": "b"}


@st.composite
def layouts(draw):
    names = draw(st.permutations(["x", "y", "z", "intensity", "ring"]))
    fields, off = [], 0
    for name in names:
        typ = draw(st.sampled_from(TYPES))
        off += draw(st.integers(0, 5))  # any padding, unaligned offsets included
        fields.append((name, off, typ))
        off += np.dtype(typ).itemsize
    point_step = off + draw(st.integers(0, 9))
    height = draw(st.integers(1, 3))
    width = draw(st.integers(0, 5))
    row_pad = draw(st.integers(0, 11)) if height > 1 else 0
    big = draw(st.booleans())
    seed = draw(st.integers(0, 2**16))
    return fields, point_step, height, width, row_pad, big, seed


def _value(rng, typ):
    if typ[0] == "f":
        return float(np.float32(rng.normal() * 100)) if typ == "f4" else rng.normal() * 1e3
    info = np.iinfo(typ)
    return int(rng.integers(info.min, info.max, endpoint=True))


@settings(max_examples=150, deadline=None)
@given(layouts())
def test_random_layouts_match_struct_reference(layout):
    fields, point_step, height, width, row_pad, big, seed = layout
    rng = np.random.default_rng(seed)
    row_step = width * point_step + row_pad
    buf = bytearray(rng.integers(0, 256, height * row_step, dtype=np.uint8).tobytes())
    bo = ">" if big else "<"
    expected = np.zeros((height * width, 3))
    for r in range(height):
        for c in range(width):
            base = r * row_step + c * point_step
            for name, off, typ in fields:
                v = _value(rng, typ)
                struct.pack_into(bo + STRUCT[typ], buf, base + off, v)
                if name in ("x", "y", "z"):
                    expected[r * width + c, "xyz".index(name)] = v
    msg = decode_pointcloud2(
        cdr_cloud(
            fields,
            height=height,
            width=width,
            point_step=point_step,
            row_step=row_step,
            data=bytes(buf),
            big_endian=big,
        )
    )
    np.testing.assert_array_equal(msg.points, expected)
