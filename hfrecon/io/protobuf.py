"""A minimal protobuf wire-format reader, enough for the Foxglove schemas hfrecon reads.

Field numbers are those of the published Foxglove `.proto` files (the schema data in the MCAP);
length-delimited fields come back as zero-copy memoryviews."""

from __future__ import annotations

import struct

from hfrecon.errors import InputError


def _varint(buf: memoryview, pos: int) -> tuple[int, int]:
    result = 0
    shift = 0
    while True:
        if pos >= len(buf):
            raise InputError("protobuf message truncated inside a varint")
        b = buf[pos]
        pos += 1
        result |= (b & 0x7F) << shift
        if not b & 0x80:
            return result, pos
        shift += 7
        if shift > 63:
            raise InputError("protobuf varint longer than 10 bytes")


def parse(buf: bytes | memoryview) -> dict[int, list]:
    """Split one message into {field number: [raw values]} (ints, floats as bytes, views)."""
    view = buf if isinstance(buf, memoryview) else memoryview(buf)
    out: dict[int, list] = {}
    pos = 0
    n = len(view)
    while pos < n:
        key, pos = _varint(view, pos)
        field, wire = key >> 3, key & 7
        if wire == 0:
            value, pos = _varint(view, pos)
        elif wire == 1:
            value, pos = view[pos : pos + 8], pos + 8
        elif wire == 2:
            size, pos = _varint(view, pos)
            value, pos = view[pos : pos + size], pos + size
        elif wire == 5:
            value, pos = view[pos : pos + 4], pos + 4
        else:
            raise InputError(f"protobuf wire type {wire} is not supported")
        if pos > n:
            raise InputError("protobuf message truncated inside a field")
        out.setdefault(field, []).append(value)
    return out


def _wrong(num: int) -> InputError:
    return InputError(f"protobuf field {num} has the wrong wire type for its schema")


def _last_bytes(fields: dict[int, list], num: int, size: int | None) -> memoryview | None:
    """The field's last value as the schema's wire type gives it: `size` 8 or 4 bytes
    (fixed64/fixed32) or None (length-delimited); None when absent."""
    vals = fields.get(num)
    if not vals:
        return None
    v = vals[-1]
    if not isinstance(v, memoryview) or (size is not None and len(v) != size):
        raise _wrong(num)
    return v


def get_double(fields: dict[int, list], num: int, default: float = 0.0) -> float:
    """Last value of a double field."""
    v = _last_bytes(fields, num, 8)
    return struct.unpack("<d", v)[0] if v is not None else default


def get_fixed32(fields: dict[int, list], num: int) -> int:
    """Last value of a fixed32 field (0 when absent)."""
    v = _last_bytes(fields, num, 4)
    return struct.unpack("<I", v)[0] if v is not None else 0


def get_varint(fields: dict[int, list], num: int) -> int:
    """Last value of a varint field (0 when absent), int64 two's complement undone."""
    vals = fields.get(num)
    if not vals:
        return 0
    v = vals[-1]
    if not isinstance(v, int):
        raise _wrong(num)
    return v - (1 << 64) if v >= 1 << 63 else v


def get_string(fields: dict[int, list], num: int) -> str:
    """Last value of a string field ('' when absent)."""
    v = _last_bytes(fields, num, None)
    return bytes(v).decode("utf-8", errors="replace") if v is not None else ""


def get_message(fields: dict[int, list], num: int) -> dict[int, list] | None:
    """Last value of a sub-message field, parsed; None when absent."""
    v = _last_bytes(fields, num, None)
    return parse(v) if v is not None else None


def get_messages(fields: dict[int, list], num: int) -> list[memoryview]:
    """Every value of a repeated sub-message field (unparsed)."""
    vals = fields.get(num, [])
    if not all(isinstance(v, memoryview) for v in vals):
        raise _wrong(num)
    return vals
