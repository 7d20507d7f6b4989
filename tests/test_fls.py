"""FLS images (issue 19): decoding ProjectedSonarImage, the per-ping front end, arcs, weights.

Messages are encoded with rosbags' typestore from hfrecon's bundled .msg texts, an encoder
independent of hfrecon's own CDR decoder."""

from __future__ import annotations

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore

from hfrecon import msgdefs
from hfrecon.config import SonarConfig
from hfrecon.counts import HitCountGrid
from hfrecon.errors import InputError
from hfrecon.io.fls_frontend import FlsFrontEnd
from hfrecon.io.messages import IMAGE, codec_for
from hfrecon.io.sonar_image import SonarImage, decode_projected_sonar_image

STORE = get_typestore(Stores.ROS2_HUMBLE)
msgdefs.register(STORE)
T = STORE.types
TYPE = msgdefs.SONAR_IMAGE


def fan(beams: int, fov_deg: float = 90.0) -> np.ndarray:
    """Unit beam directions in the x-y plane (REP-103: x forward, z up)."""
    az = np.radians(np.linspace(-fov_deg / 2, fov_deg / 2, beams))
    return np.stack([np.cos(az), np.sin(az), np.zeros_like(az)], 1)


def encode(
    pixels: np.ndarray,
    *,
    code: int,
    directions: np.ndarray,
    ranges: np.ndarray,
    big_endian: bool = False,
    tx: tuple[float, ...] = (),
    cdr_little_endian: bool = True,
    beam_count: int | None = None,
    stamp_ns: int = 1_700_000_000_123_456_789,
    frame_id: str = "sonar",
) -> bytes:
    """One ProjectedSonarImage, CDR-encoded by rosbags; pixels (R, B) in their own dtype."""
    bo = ">" if big_endian else "<"
    raw = np.ascontiguousarray(pixels.astype(pixels.dtype.newbyteorder(bo)))
    sec, nsec = divmod(stamp_ns, 10**9)
    msg = T[TYPE](
        T["std_msgs/msg/Header"](T["builtin_interfaces/msg/Time"](sec, nsec), frame_id),
        T["marine_acoustic_msgs/msg/PingInfo"](
            7.5e5, 1500.0, np.asarray(tx, np.float32), np.zeros(0, np.float32)
        ),
        [T["geometry_msgs/msg/Vector3"](*map(float, d)) for d in directions],
        np.asarray(ranges, np.float32),
        T["marine_acoustic_msgs/msg/SonarImageData"](
            big_endian,
            code,
            pixels.shape[1] if beam_count is None else beam_count,
            np.frombuffer(raw.tobytes(), np.uint8),
        ),
    )
    return bytes(STORE.serialize_cdr(msg, TYPE, little_endian=cdr_little_endian))


@pytest.mark.parametrize("code", sorted(msgdefs.IMAGE_DTYPES))
@pytest.mark.parametrize("big_endian", [False, True])
def test_every_dtype_code_decodes_to_the_same_pixels(code, big_endian):
    dt = np.dtype(msgdefs.IMAGE_DTYPES[code])
    rng = np.random.default_rng(code)
    top = 200 if dt.kind in "ui" else 1.0
    pixels = (rng.random((37, 5)) * top).astype(dt)  # odd sizes: no alignment luck
    ranges = 0.5 + 0.1 * np.arange(37)
    buf = encode(pixels, code=code, directions=fan(5), ranges=ranges, big_endian=big_endian)
    img = decode_projected_sonar_image(buf)
    assert (img.bins, img.beams, img.frame_id) == (37, 5, "sonar")
    assert img.stamp_ns == 1_700_000_000_123_456_789
    np.testing.assert_array_equal(img.intensity, pixels)
    np.testing.assert_allclose(img.ranges, ranges.astype(np.float32))
    np.testing.assert_allclose(img.directions, fan(5))
    norm = img.normalised()
    assert norm.dtype == np.float32 and norm.shape == (37, 5)
    if dt.kind == "u":
        np.testing.assert_allclose(norm, pixels / np.iinfo(dt).max, rtol=1e-6)


def test_big_endian_cdr_and_ping_info():
    px = np.arange(12, dtype=np.uint16).reshape(4, 3) * 1000
    buf = encode(px, code=2, directions=fan(3), ranges=np.arange(4.0), tx=(0.35,),
                 cdr_little_endian=False)  # fmt: skip
    img = decode_projected_sonar_image(buf)
    np.testing.assert_array_equal(img.intensity, px)
    np.testing.assert_allclose(img.tx_beamwidths, [0.35], rtol=1e-6)
    assert img.frequency == pytest.approx(7.5e5) and img.sound_speed == pytest.approx(1500.0)


def test_the_codec_is_registered_as_an_image():
    codec = codec_for(TYPE, "cdr")
    assert codec is not None and codec.kind == IMAGE and codec.encoding == "cdr"


def _good() -> bytes:
    return encode(np.zeros((6, 4), np.uint8), code=0, directions=fan(4), ranges=np.arange(6.0))


@pytest.mark.parametrize(
    "bad, words",
    [
        (_good()[:-7], "cut off|runs past"),
        (_good()[:40], "cut off|runs past"),
        (encode(np.zeros((6, 4), np.uint8), code=0, directions=fan(4), ranges=np.arange(5.0)),
         "need"),
        (encode(np.zeros((6, 4), np.uint8), code=12, directions=fan(4), ranges=np.arange(6.0)),
         "dtype code 12"),
        (encode(np.zeros((6, 4), np.uint8), code=0, directions=fan(4), ranges=np.arange(6.0),
                beam_count=3), "beam_count"),
        (encode(np.zeros((0, 4), np.uint8), code=0, directions=fan(4), ranges=np.arange(0.0)),
         "no beams or no range bins"),
        (b"\x00\x01\x00", "shorter"),
    ],
)  # fmt: skip
def test_malformed_images_raise_one_line_input_errors(bad, words):
    import re

    with pytest.raises(InputError) as e:
        decode_projected_sonar_image(bad)
    assert "\n" not in str(e.value) and re.search(words, str(e.value))


# ---- the front end ----


def front_end(**kw) -> FlsFrontEnd:
    return FlsFrontEnd.from_config(SonarConfig(**kw))


def synthetic_ping(beams=24, bins=500, step=0.05, seed=0):
    """Speckled noise with known returns: (image, first-return range per beam (NaN: none),
    the beams with a second, weaker return and its range)."""
    rng = np.random.default_rng(seed)
    ranges = 0.3 + step * np.arange(bins)
    img = rng.exponential(2.0, (bins, beams))
    img[:4] += 200.0  # transducer ringing in the near field (< 0.5 m)
    first = np.full(beams, np.nan)
    second = {}
    for b in range(beams):
        if b % 5 == 4:
            continue  # a beam that sees nothing
        r = 6.0 + 0.2 * b
        k = int(round((r - ranges[0]) / step))
        img[k : k + 6, b] += 180.0 * rng.gamma(4, 0.25, 6)  # a few bins of speckled return
        img[2 * k : 2 * k + 3, b] += 150.0  # multipath ghost at twice the range
        first[b] = ranges[k]
        if b % 3 == 0:
            k2 = k + 80  # 4 m further: a second surface in the beam
            img[k2 : k2 + 5, b] += 150.0
            second[b] = ranges[k2]
    px = np.clip(img, 0, 255).astype(np.uint8)
    sonar = SonarImage(0, "sonar", fan(beams), ranges, px, 0, np.zeros(0), np.zeros(0))
    return sonar, first, second


def test_first_return_per_beam_found_and_near_field_and_empty_beams_ignored():
    img, first, _ = synthetic_ping()
    ret = front_end(max_returns=1).detect(img)
    hit = np.isfinite(first)
    assert sorted(ret.beam.tolist()) == np.nonzero(hit)[0].tolist()  # no empty beam detected
    # the leading edge, within a bin or two (the range smoothing spreads it by one bin)
    err = ret.range - first[ret.beam]
    assert np.all(np.abs(err) <= 0.1), err
    assert np.all(ret.range > 0.5)  # ringing at 0.3-0.45 m suppressed


def test_more_returns_keep_the_second_surface_and_drop_the_ghost():
    img, first, second = synthetic_ping()
    fe = front_end(max_returns=3)
    ret = fe.detect(img)
    for b in np.nonzero(np.isfinite(first))[0]:
        got = np.sort(ret.range[ret.beam == b])
        want = [first[b]] + ([second[b]] if b in second else [])
        assert len(got) == len(want), (b, got, want)
        np.testing.assert_allclose(got, want, atol=0.1)
    assert fe.stats.ghosts > 0  # the 2x-range copies were seen and dropped


def test_bins_at_impossible_ranges_hold_no_return():
    img, first, _ = synthetic_ping()
    r = img.ranges.copy()
    k = int(np.nanargmin(np.abs(r - first[0])))
    r[k - 2 : k + 8] = [np.nan, np.inf, 1e30, -1.0, 3e38, 1e10, np.nan, 2e9, np.inf, 1e12]
    arcs = front_end(max_returns=3).arcs(SonarImage(**{**img.__dict__, "ranges": r}))
    assert np.isfinite(arcs.points).all() and np.abs(arcs.points).max() < 1e3


def test_a_ping_of_noise_only_has_no_returns():
    rng = np.random.default_rng(3)
    px = np.clip(rng.exponential(2.0, (400, 16)), 0, 255).astype(np.uint8)
    img = SonarImage(0, "s", fan(16), 1 + 0.05 * np.arange(400), px, 0, np.zeros(0), np.zeros(0))
    assert len(front_end().detect(img).beam) == 0
    blank = SonarImage(0, "s", fan(16), img.ranges, px * 0, 0, np.zeros(0), np.zeros(0))
    assert len(front_end().arcs(blank).points) == 0


@pytest.mark.parametrize("m", [1, 5, 8])
def test_arcs_span_the_aperture_and_weigh_one_hit_per_return(m):
    img, first, _ = synthetic_ping()
    img = SonarImage(**{**img.__dict__, "tx_beamwidths": np.array([np.radians(12.0)])})
    fe = front_end(max_returns=1, arc_samples=m, elevation_aperture_deg=30.0)
    arcs = fe.arcs(img)
    n = int(np.isfinite(first).sum())
    assert arcs.points.shape == (n * m, 3) and arcs.weights.shape == (n * m,)
    np.testing.assert_allclose(arcs.weights.reshape(n, m).sum(axis=1), 1.0)
    assert arcs.weights.sum() == pytest.approx(n)
    pts = arcs.points.reshape(n, m, 3)
    r = np.linalg.norm(pts, axis=2)
    np.testing.assert_allclose(r, r[:, :1] * np.ones((1, m)))  # one range per arc
    el = np.degrees(np.arcsin(pts[..., 2] / r))
    half = 6.0 * (1 - 1 / m)  # the aperture from ping_info: 12 deg, stratified samples
    np.testing.assert_allclose(el.max(axis=1), half, atol=1e-6)
    np.testing.assert_allclose(el.min(axis=1), -half, atol=1e-6)
    az_pts = np.arctan2(pts[..., 1], pts[..., 0])
    np.testing.assert_allclose(az_pts, az_pts[:, :1] * np.ones((1, m)), atol=1e-9)  # one beam
    off = front_end(arc_samples=m, elevation_aperture_deg=30.0, aperture_from_message=False)
    np.testing.assert_allclose(off.apertures(img), np.radians(30.0))


def test_the_fan_plane_comes_from_the_beams_whatever_the_axes():
    """A NED-style or a tilted fan: elevation turns each beam out of its own fan plane."""
    img, _, _ = synthetic_ping(beams=8)
    R = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]], float)  # the fan in the x-z plane
    tilted = SonarImage(**{**img.__dict__, "directions": img.directions @ R.T})
    arcs = front_end(max_returns=1, arc_samples=4).arcs(tilted)
    assert np.ptp(arcs.points[:, 1]) > 0.1  # the arcs leave the fan plane (y = 0) ...
    back = arcs.points @ R  # ... exactly as the x-y fan's arcs leave z = 0
    ref = front_end(max_returns=1, arc_samples=4).arcs(img)
    np.testing.assert_allclose(np.abs(back), np.abs(ref.points), atol=1e-9)


def test_hit_counts_take_weights():
    g = HitCountGrid(lower=np.zeros(3), resolution=1.0, shape=(4, 4, 4), reflection=None)
    pts = np.array([[0.5, 0.5, 0.5]] * 4 + [[2.5, 0.5, 0.5]])
    g.add(pts, weights=np.array([0.25, 0.25, 0.25, 0.25, 0.5]))
    g.add(pts[:1])
    from hfrecon.types import GridSpec

    c = g.counts(GridSpec(np.full(3, 0.5), 1.0, (4, 4, 4)))
    assert c[0, 0, 0] == pytest.approx(2.0) and c[2, 0, 0] == pytest.approx(0.5)
    assert g.total == 2  # 2.5 hits, rounded
