"""Packed point buffers -> (N, 3) float64 xyz, vectorised with numpy structured views.

Decodes ROS 2 `sensor_msgs/msg/PointCloud2` (CDR) with any field layout: padded point_step,
organised clouds with row padding, big-endian data, integer/float32/float64 coordinates. The
same core unpacks Foxglove `PointCloud` data. Non-finite values are returned as they are; the
frame source drops and counts them."""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from hfrecon.errors import InputError
from hfrecon.io.cdr import CUT_OFF, CdrReader, cut_off

# sensor_msgs/PointField datatype codes -> numpy base type
ROS_DATATYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}
AXES = ("x", "y", "z")


@dataclass(frozen=True)
class CloudMsg:
    """A decoded cloud: header stamp, frame and (N, 3) float64 points (may hold NaN/inf)."""

    stamp_ns: int
    frame_id: str
    points: np.ndarray


@functools.lru_cache(maxsize=64)
def _record_dtype(fields: tuple[tuple[str, str, int], ...], itemsize: int) -> np.dtype:
    """Structured dtype of the xyz fields; a log repeats one layout, so build it once."""
    for name, typ, off in fields:
        if off < 0 or off + np.dtype(typ).itemsize > itemsize:
            raise InputError(f"field {name} at offset {off} ({typ}) overruns point_step {itemsize}")
    names, formats, offsets = zip(*fields, strict=True)
    return np.dtype(
        {
            "names": list(names),
            "formats": list(formats),
            "offsets": list(offsets),
            "itemsize": itemsize,
        }
    )


def unpack_xyz(
    data: bytes | memoryview,
    xyz: Sequence[tuple[int, str] | None],
    point_step: int,
    width: int,
    height: int = 1,
    row_step: int | None = None,
    big_endian: bool = False,
) -> np.ndarray:
    """View a packed buffer as (height, width) records and return (N, 3) float64 xyz.

    xyz: for x, y, z the (byte offset, numpy base type such as "f4"), or None for an axis that is
    absent (filled with 0). Each record is point_step bytes, each row row_step bytes."""
    n = width * height
    if n == 0:
        return np.empty((0, 3))
    if point_step <= 0:
        raise InputError(f"point cloud has point_step {point_step}; it must be positive")
    min_row = width * point_step
    if row_step is None or (height == 1 and row_step < min_row):
        row_step = min_row  # some writers leave row_step 0 for unorganised clouds
    if row_step < min_row:
        raise InputError(f"point cloud row_step {row_step} < width*point_step {min_row}")
    need = (height - 1) * row_step + min_row
    if len(data) < need:
        raise InputError(f"point cloud data holds {len(data)} bytes; its layout needs {need}")
    bo = ">" if big_endian else "<"
    present = tuple((a, bo + f[1], f[0]) for a, f in zip(AXES, xyz, strict=True) if f is not None)
    dt = _record_dtype(present, point_step)
    names = dt.names or ()
    rec = np.ndarray((height, width), dt, buffer=data, strides=(row_step, point_step))
    # one strided column copy per axis: long inner loops, ~10x faster than casting (N, 3) views
    out = np.zeros((height, width, 3)) if len(names) < 3 else np.empty((height, width, 3))
    # garbage bytes can be signalling NaNs, whose cast raises FE_INVALID: they arrive as NaN,
    # which the frame source drops and counts
    with np.errstate(invalid="ignore"):
        for axis in names:
            out[:, :, AXES.index(axis)] = rec[axis]
    return out.reshape(n, 3)


def decode_pointcloud2(buf: bytes | memoryview) -> CloudMsg:
    """Decode one CDR-encoded sensor_msgs/msg/PointCloud2 into a CloudMsg."""
    r = CdrReader(buf)
    try:
        stamp_ns, frame_id = r.header()
        height = r.u32()
        width = r.u32()
        fields: dict[str, tuple[int, int]] = {}
        for _ in range(r.u32()):
            name = r.string()
            offset = r.u32()
            datatype = r.u8()
            r.u32()  # count: only the first element of a multi-count field is a coordinate
            fields.setdefault(name, (offset, datatype))
        big_endian = bool(r.u8())
        point_step = r.u32()
        row_step = r.u32()
        data = r.byte_seq()
    except CUT_OFF as e:
        raise cut_off("PointCloud2", e) from None
    return cloud_from_layout(
        stamp_ns, frame_id, height, width, fields, big_endian, point_step, row_step, data
    )


def cloud_from_layout(
    stamp_ns: int,
    frame_id: str,
    height: int,
    width: int,
    fields: dict[str, tuple[int, int]],
    big_endian: bool,
    point_step: int,
    row_step: int,
    data,
) -> CloudMsg:
    """A PointCloud2's parts (fields: name -> (offset, datatype)) -> CloudMsg; shared by the
    CDR decoder and the ROS 1 bag reader."""
    xyz = []
    for axis in AXES:
        if axis not in fields:
            raise InputError(
                f"PointCloud2 in frame {frame_id!r} has no {axis!r} field (fields: "
                f"{', '.join(fields) or 'none'})"
            )
        offset, datatype = fields[axis]
        if datatype not in ROS_DATATYPES:
            raise InputError(f"PointCloud2 field {axis!r} has unknown datatype {datatype}")
        xyz.append((offset, ROS_DATATYPES[datatype]))
    points = unpack_xyz(data, xyz, point_step, width, height, row_step, big_endian)
    return CloudMsg(stamp_ns, frame_id, points)


def with_points(cloud, points: np.ndarray, keep: np.ndarray | None):
    """The cloud to queue: its usable points (thinned to `keep`), with their weights when it has
    them (FLS arcs, finite and within MAX_ABS_COORD by construction: `_usable` drops none)."""
    weights = getattr(cloud, "weights", None)
    if weights is None:
        return CloudMsg(cloud.stamp_ns, cloud.frame_id, points)
    kept = weights[keep] if keep is not None else weights
    return replace(cloud, points=points, weights=kept)  # free rays (FLS) kept whole
