"""A minimal ROS 2 CDR (XCDR1) reader for the few fixed message layouts hfrecon decodes.

Alignment is relative to the start of the payload after the 4-byte encapsulation header, as in
Fast-CDR; encapsulation kinds 0x0000 (big-endian) and 0x0001 (little-endian) are accepted."""

from __future__ import annotations

import struct

from hfrecon.errors import InputError

_LE_KINDS = {1: True, 0: False}  # plain CDR; 2/3 (PL_CDR) and 6+ (XCDR2) are not ROS 2 defaults


class CdrReader:
    """Sequential reader over one CDR-encoded message."""

    __slots__ = ("buf", "pos", "bo")

    def __init__(self, buf: bytes | memoryview):
        if len(buf) < 4:
            raise InputError("CDR message shorter than its 4-byte encapsulation header")
        kind = buf[1]
        if buf[0] != 0 or kind not in _LE_KINDS:
            raise InputError(
                f"unsupported CDR encapsulation 0x{buf[0]:02x}{kind:02x}; hfrecon reads plain CDR"
            )
        self.buf = buf
        self.pos = 4
        self.bo = "<" if _LE_KINDS[kind] else ">"

    def align(self, n: int) -> None:
        """Skip padding so the next value starts at a multiple of n (relative to the payload)."""
        rel = self.pos - 4
        self.pos += (-rel) % n

    def _unpack(self, fmt: str, size: int, align: int):
        self.align(align)
        try:
            vals = struct.unpack_from(self.bo + fmt, self.buf, self.pos)
        except struct.error as e:
            raise InputError(f"CDR message truncated at byte {self.pos}") from e
        self.pos += size
        return vals

    def u8(self) -> int:
        """One uint8/bool."""
        return self._unpack("B", 1, 1)[0]

    def u32(self) -> int:
        """One uint32."""
        return self._unpack("I", 4, 4)[0]

    def i32(self) -> int:
        """One int32."""
        return self._unpack("i", 4, 4)[0]

    def f64s(self, n: int) -> tuple[float, ...]:
        """n float64 values."""
        return self._unpack(f"{n}d", 8 * n, 8)

    def string(self) -> str:
        """A CDR string (uint32 length including the NUL, bytes, NUL)."""
        n = self.u32()
        end = self.pos + n
        if end > len(self.buf):
            raise InputError(f"CDR string runs past the end of the message at byte {self.pos}")
        raw = bytes(self.buf[self.pos : end - 1]) if n > 0 else b""
        self.pos = end
        return raw.decode("utf-8", errors="replace")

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
        sec = self.i32()
        nsec = self.u32()
        return sec * 1_000_000_000 + nsec

    def header(self) -> tuple[int, str]:
        """A std_msgs/Header: (stamp_ns, frame_id)."""
        return self.stamp_ns(), self.string()
