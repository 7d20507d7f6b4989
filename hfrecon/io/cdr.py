"""A minimal ROS 2 CDR (XCDR1) reader for the few fixed message layouts hfrecon decodes.

Alignment is relative to the start of the payload after the 4-byte encapsulation header, as in
Fast-CDR; encapsulation kinds 0x0000 (big-endian) and 0x0001 (little-endian) are accepted.
Methods are written for speed (a TF message is ~10 reads): precompiled structs, inline
alignment. A read past the end raises one of CUT_OFF; decoders turn it into `cut_off(...)`."""

from __future__ import annotations

import struct

from hfrecon.errors import InputError

_STRUCTS = {
    bo: (
        struct.Struct(bo + "I").unpack_from,
        struct.Struct(bo + "iI").unpack_from,
        struct.Struct(bo + "3d").unpack_from,
        struct.Struct(bo + "7d").unpack_from,
    )
    for bo in "<>"
}


CUT_OFF = (struct.error, IndexError)  # what a read past the end of a message raises


def cut_off(what: str, e: Exception) -> InputError:
    """The one-line error for a message that ends early."""
    return InputError(f"{what} message is cut off ({e})")


class CdrReader:
    """Sequential reader over one CDR-encoded message."""

    __slots__ = ("buf", "pos", "bo", "_u32", "_stamp", "_d3", "_d7")

    def __init__(self, buf: bytes | memoryview):
        if len(buf) < 4:
            raise InputError("CDR message shorter than its 4-byte encapsulation header")
        if buf[0] != 0 or buf[1] > 1:  # PL_CDR (2, 3) and XCDR2 (6+) are not ROS 2 defaults
            raise InputError(
                f"unsupported CDR encapsulation 0x{buf[0]:02x}{buf[1]:02x}; hfrecon reads plain CDR"
            )
        self.buf = buf
        self.pos = 4
        self.bo = "<" if buf[1] == 1 else ">"
        self._u32, self._stamp, self._d3, self._d7 = _STRUCTS[self.bo]

    def u8(self) -> int:
        """One uint8/bool."""
        v = self.buf[self.pos]
        self.pos += 1
        return v

    def u32(self) -> int:
        """One uint32."""
        pos = self.pos + (-self.pos & 3)  # payload starts at 4, so 4-alignment is absolute
        self.pos = pos + 4
        return self._u32(self.buf, pos)[0]

    def f64s(self, n: int) -> tuple[float, ...]:
        """3 or 7 float64 values (a vector; a pose: position + quaternion)."""
        pos = self.pos + ((4 - self.pos) & 7)
        self.pos = pos + 8 * n
        return (self._d3 if n == 3 else self._d7)(self.buf, pos)

    def string(self) -> str:
        """A CDR string (uint32 length including the NUL, bytes, NUL)."""
        n = self.u32()
        start = self.pos
        end = start + n
        if end > len(self.buf):
            raise InputError(f"CDR string runs past the end of the message at byte {start}")
        self.pos = end
        return str(self.buf[start : end - 1], "utf-8", "replace") if n > 1 else ""

    def byte_seq(self) -> memoryview:
        """A sequence<uint8> as a zero-copy view."""
        n = self.u32()
        end = self.pos + n
        if end > len(self.buf):
            raise InputError(
                f"CDR byte sequence of {n} bytes runs past the end of the message ({len(self.buf)})"
            )
        view = memoryview(self.buf)[self.pos : end]
        self.pos = end
        return view

    def stamp_ns(self) -> int:
        """A builtin_interfaces/Time as integer nanoseconds."""
        pos = self.pos + (-self.pos & 3)
        self.pos = pos + 8
        sec, nsec = self._stamp(self.buf, pos)
        return sec * 1_000_000_000 + nsec

    def header(self) -> tuple[int, str]:
        """A std_msgs/Header: (stamp_ns, frame_id)."""
        return self.stamp_ns(), self.string()
