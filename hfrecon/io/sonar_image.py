"""ROS 2 `marine_acoustic_msgs/msg/ProjectedSonarImage` (CDR) -> `SonarImage`: beam directions,
range bins and the (ranges, beams) intensity array of a forward-looking sonar ping.

The layout is the published one (hfrecon/msgdefs holds its .msg texts): header, ping_info
(frequency, sound_speed, tx/rx beamwidths), beam_directions (Vector3[]), ranges (float32[]) and
image (is_bigendian, dtype, beam_count, uint8[] data). Pixels are stored range-major, beam index
fastest: data[range_bin * beam_count + beam]. Every SonarImageData dtype code is read (8/16/32/
64-bit integers, float32/64, either byte order); inconsistent sizes raise InputError, which the
frame source counts as a malformed message."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hfrecon.errors import InputError
from hfrecon.io.cdr import CUT_OFF, CdrReader, cut_off
from hfrecon.msgdefs import IMAGE_DTYPES

MAX_PIXELS = 1 << 26  # a ping larger than this (64 Mi pixels) is damage, not a sonar


@dataclass(frozen=True)
class SonarImage:
    """One decoded FLS ping.

    directions: (B, 3) float64 unit beam directions in frame_id; ranges: (R,) float64 bin
    centres, m; intensity: (R, B) in the message's own numeric type (see `normalised`);
    tx/rx_beamwidths: radians as logged (empty when the driver reports none)."""

    stamp_ns: int
    frame_id: str
    directions: np.ndarray
    ranges: np.ndarray
    intensity: np.ndarray
    dtype_code: int
    tx_beamwidths: np.ndarray
    rx_beamwidths: np.ndarray
    frequency: float = 0.0
    sound_speed: float = 0.0

    @property
    def beams(self) -> int:
        """Number of beams."""
        return int(self.directions.shape[0])

    @property
    def bins(self) -> int:
        """Number of range bins."""
        return int(self.ranges.shape[0])

    def normalised(self) -> np.ndarray:
        """(R, B) float32 intensities on [0, 1] for integer types (full scale of the type;
        signed types clipped at 0), float images as logged with NaN/inf set to 0."""
        a = self.intensity
        if a.dtype.kind in "ui":
            info = np.iinfo(a.dtype)
            return np.clip(a.astype(np.float32) / np.float32(info.max), 0.0, 1.0)
        with np.errstate(invalid="ignore", over="ignore"):
            out = a.astype(np.float32)
        out[~np.isfinite(out)] = 0.0
        return out


def _seq_array(r: CdrReader, base: str, width: int, align: int, what: str) -> np.ndarray:
    """A sequence of `width`-element records of numpy `base` at the reader, as a float64 copy."""
    n = r.u32()
    item = np.dtype(base).itemsize
    pos = r.pos + ((4 - r.pos) & (align - 1)) if n else r.pos  # offsets count from byte 4
    end = pos + n * width * item
    if end > len(r.buf):
        raise InputError(
            f"ProjectedSonarImage {what} ({n} entries) run past the end of the message"
        )
    a = np.frombuffer(r.buf, r.bo + base, n * width, pos).astype(np.float64)
    r.pos = end
    return a.reshape(n, width) if width > 1 else a


def decode_projected_sonar_image(buf) -> SonarImage:
    """Decode one CDR-encoded ProjectedSonarImage; InputError on a malformed one."""
    r = CdrReader(buf)
    try:
        stamp_ns, frame_id = r.header()
        freq, speed = np.frombuffer(r.buf, r.bo + "f4", 2, r.pos + (-r.pos & 3))
        r.pos = r.pos + (-r.pos & 3) + 8
        tx = _seq_array(r, "f4", 1, 4, "tx_beamwidths")
        rx = _seq_array(r, "f4", 1, 4, "rx_beamwidths")
        directions = _seq_array(r, "f8", 3, 8, "beam_directions")
        ranges = _seq_array(r, "f4", 1, 4, "ranges")
        big_endian = bool(r.u8())
        dtype_code = r.u32()
        beam_count = r.u32()
        data = r.byte_seq()
    except (*CUT_OFF, ValueError) as e:  # frombuffer past the end raises ValueError
        raise cut_off("ProjectedSonarImage", e) from None
    return image_from_fields(
        stamp_ns,
        frame_id,
        directions,
        ranges,
        ImageData(big_endian, dtype_code, beam_count, data),
        tx,
        rx,
        float(freq),
        float(speed),
    )


@dataclass(frozen=True)
class ImageData:
    """The SonarImageData fields as logged (data: the raw pixel bytes)."""

    is_bigendian: bool
    dtype: int
    beam_count: int
    data: bytes | memoryview | np.ndarray


def image_from_fields(
    stamp_ns: int,
    frame_id: str,
    directions: np.ndarray,
    ranges: np.ndarray,
    image: ImageData,
    tx: np.ndarray,
    rx: np.ndarray,
    frequency: float,
    sound_speed: float,
) -> SonarImage:
    """A SonarImage from decoded fields (by this module's decoder or by a definition embedded in
    the log, hfrecon.io.fls_schema): the same checks whichever decoded them."""
    dtype_code, beam_count, data = image.dtype, image.beam_count, image.data
    if dtype_code not in IMAGE_DTYPES:
        raise InputError(f"ProjectedSonarImage has unknown image dtype code {dtype_code}")
    beams, bins = len(directions), len(ranges)
    if beam_count != beams:
        raise InputError(
            f"ProjectedSonarImage image.beam_count {beam_count} but {beams} beam_directions"
        )
    dt = np.dtype((">" if image.is_bigendian else "<") + IMAGE_DTYPES[dtype_code])
    if beams * bins > MAX_PIXELS or len(data) != beams * bins * dt.itemsize:
        raise InputError(
            f"ProjectedSonarImage data holds {len(data)} bytes; {bins} ranges x {beams} beams of "
            f"{dt.name} need {beams * bins * dt.itemsize}"
        )
    if beams == 0 or bins == 0:
        raise InputError("ProjectedSonarImage has no beams or no range bins")
    intensity = np.frombuffer(data, dt).reshape(bins, beams)
    return SonarImage(
        stamp_ns,
        frame_id,
        directions,
        ranges,
        intensity,
        dtype_code,
        tx,
        rx,
        frequency,
        sound_speed,
    )
