"""FLS images by the definition the MCAP embeds (issue 19): the standard one decodes as the
bundled decoder does (bit for bit), a driver's variant decodes through its own definition, no
schema data falls back to the bundled one, and a definition without a field hfrecon needs is a
one-line error."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from mcap_factory import Ros2LogWriter
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from test_fls import STORE, TYPE, encode, fan

from hfrecon import msgdefs
from hfrecon.cli import run
from hfrecon.errors import InputError
from hfrecon.io import fls_schema
from hfrecon.io.log_info import summarise_log
from hfrecon.io.mcap_log import open_log
from hfrecon.io.mcap_source import FrameSource
from hfrecon.io.sonar_image import decode_projected_sonar_image

TOPIC = "/oculus/image"
SEP = "=" * 80 + "\n"
STANDARD = STORE.generate_msgdef(TYPE, ros_version=2)[0]
# what rosbag2 embeds: each .msg file verbatim (comments, blank lines, package-relative names)
VERBATIM = msgdefs.msg_text(TYPE) + "".join(
    f"{SEP}MSG: {t.replace('/msg/', '/')}\n{msgdefs.msg_text(t)}" for t in msgdefs.BUNDLED[:-1]
)
# a driver's own variant: a string inserted in the middle of PingInfo (moves every later field
# and its alignment), a field added between beam_directions and ranges, an unrelated field renamed
VARIANT = "\n".join(
    [
        "std_msgs/Header header",
        "PingInfo ping_info",
        "geometry_msgs/Vector3[] beam_directions",
        "uint8 ping_mode",
        "float32[] ranges",
        "SonarImageData image",
        SEP + "MSG: marine_acoustic_msgs/PingInfo",
        "float32 frequency",
        "string model  # the head's model name",
        "float32 sound_speed",
        "float32[] tx_beamwidths",
        "float32[] rx_beamwidths_rad",
        SEP + "MSG: marine_acoustic_msgs/SonarImageData",
        "bool is_bigendian",
        "uint32 dtype",
        "uint32 beam_count",
        "uint8[] data",
        "float64 gain_db",
        SEP + "MSG: std_msgs/Header",
        "builtin_interfaces/Time stamp",
        "string vehicle",
        "string frame_id",
        SEP + "MSG: builtin_interfaces/Time",
        "int32 sec",
        "uint32 nanosec",
        SEP + "MSG: geometry_msgs/Vector3",
        "float64 x",
        "float64 y",
        "float64 z",
    ]
)
PX = np.zeros((200, 8), np.uint16)
PX[100:104] = 60000  # a return at 6 m in every beam
PX[150:152, :4] = 30000  # and a weaker second one in half the beams
RANGES = 1.0 + 0.05 * np.arange(200)


def stamp(i: int) -> int:
    return 10**9 + i * 10**8


def variant_store(text: str):
    store = get_typestore(Stores.EMPTY)
    store.register(get_types_from_msg(text, TYPE))
    return store


def header(T, sec: int, nsec: int):
    """A Header of the store's definition (with or without the variant's `vehicle`)."""
    cls = T["std_msgs/msg/Header"]
    extra = ("old",) if "vehicle" in cls.__dataclass_fields__ else ()
    return cls(T["builtin_interfaces/msg/Time"](sec, nsec), *extra, "sonar")


def encode_variant(
    store, i: int, *, little_endian: bool = True, ranges: type = np.float32
) -> bytes:
    """One ping of the VARIANT definition, the same content as `encode(PX, ...)`."""
    T = store.types
    sec, nsec = divmod(stamp(i), 10**9)
    msg = T[TYPE](
        header(T, sec, nsec),
        T["marine_acoustic_msgs/msg/PingInfo"](
            7.5e5, "M750d", 1500.0, np.array([0.35], np.float32), np.zeros(0, np.float32)
        ),
        [T["geometry_msgs/msg/Vector3"](*map(float, d)) for d in fan(8)],
        3,
        np.asarray(RANGES, np.float32).astype(ranges),
        T["marine_acoustic_msgs/msg/SonarImageData"](
            False, 2, 8, np.frombuffer(PX.astype("<u2").tobytes(), np.uint8), 12.5
        ),
    )
    return bytes(store.serialize_cdr(msg, TYPE, little_endian=little_endian))


def standard_ping(i: int) -> bytes:
    return encode(PX, code=2, directions=fan(8), ranges=RANGES, stamp_ns=stamp(i), tx=(0.35,))


def write_log(path: Path, schema: bytes, ping, *, pings: int = 6) -> Path:
    with Ros2LogWriter(path) as w:
        w.write_tf(0, [("base_link", "sonar", np.eye(4))], static=True)
        for i in range(pings):
            w.write_tf(stamp(i) - 10**7, [("map", "base_link", np.eye(4))])
            w.write_tf(stamp(i) + 10**7, [("map", "base_link", np.eye(4))])
            w.write_raw(TOPIC, TYPE, ping(i), stamp(i), schema_data=schema)
    return path


def frames(path: Path) -> list:
    return list(FrameSource(path, points_topic=TOPIC))


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """Frames of a log without schema data: the bundled decoder, as before issue 19's schema
    work, the reference for the others."""
    path = write_log(tmp_path_factory.mktemp("ref") / "none.mcap", b"", standard_ping)
    return path, frames(path)


def assert_same_frames(a: list, b: list) -> None:
    assert len(a) == len(b) == 6
    for fa, fb in zip(a, b, strict=True):
        assert fa.stamp_ns == fb.stamp_ns
        np.testing.assert_array_equal(fa.T_world_sensor, fb.T_world_sensor)
        assert fa.points.tobytes() == fb.points.tobytes()
        assert fa.weights is not None and fb.weights is not None
        assert fa.weights.tobytes() == fb.weights.tobytes()


def test_without_schema_data_the_bundled_definition_decodes(reference):
    path, ref = reference
    codec, definition = fls_schema.topic_codec(open_log(path), TOPIC)
    assert definition == fls_schema.NONE
    assert codec is not None and codec.decode is decode_projected_sonar_image
    assert sum(len(f.points) for f in ref) > 0
    assert summarise_log(path).images[TOPIC].endswith("definition: bundled (none embedded)")


@pytest.mark.parametrize("text", [STANDARD, VERBATIM], ids=["generated", "verbatim"])
def test_the_standard_embedded_definition_decodes_as_today(reference, tmp_path, text):
    """Comments, blank lines and package-relative names do not make a variant."""
    path = write_log(tmp_path / "std.mcap", text.encode(), standard_ping)
    codec, definition = fls_schema.topic_codec(open_log(path), TOPIC)
    assert definition == fls_schema.SAME
    assert codec is not None and codec.decode is decode_projected_sonar_image
    assert_same_frames(frames(path), reference[1])
    assert "definition: embedded = bundled" in summarise_log(path).images[TOPIC]


@pytest.mark.parametrize("little_endian", [True, False])
def test_a_variant_decodes_through_its_embedded_definition(reference, tmp_path, little_endian):
    store = variant_store(VARIANT)
    path = write_log(
        tmp_path / "variant.mcap",
        VARIANT.encode(),
        lambda i: encode_variant(store, i, little_endian=little_endian),
    )
    log = open_log(path)
    codec, definition = fls_schema.topic_codec(log, TOPIC)
    assert definition == fls_schema.VARIANT and codec is not None
    buf = next(d for _, _, d in log.messages([TOPIC]))
    img, want = codec.decode(buf), decode_projected_sonar_image(standard_ping(0))
    for name in ("stamp_ns", "frame_id", "dtype_code", "frequency", "sound_speed"):
        assert getattr(img, name) == getattr(want, name), name
    for name in ("directions", "ranges", "intensity", "tx_beamwidths", "rx_beamwidths"):
        np.testing.assert_array_equal(getattr(img, name), getattr(want, name), err_msg=name)
    assert img.intensity.dtype == want.intensity.dtype
    assert_same_frames(frames(path), reference[1])
    assert "definition: embedded variant" in summarise_log(path).images[TOPIC]


def test_the_bundled_layout_would_misread_the_variant(tmp_path):
    """Why the embedded definition matters: read as the published layout, the variant's pings
    are refused (or garbage); this is what happened before."""
    store = variant_store(VARIANT)
    path = write_log(tmp_path / "v.mcap", b"", lambda i: encode_variant(store, i))
    src = FrameSource(path, points_topic=TOPIC)
    with pytest.raises(InputError, match="no usable cloud"):
        list(src)
    assert src.stats.malformed_messages == 6


NEEDED = [
    ("uint32 beam_count\n", "", "image.beam_count"),
    ("string frame_id\n", "", "header.frame_id"),
    ("float64 z\n", "", "beam_directions.z"),
    ("float32[] ranges\n", "float32 ranges\n", "ranges"),
    ("uint8[] data\n", "float32[] data\n", "image.data"),
]


@pytest.mark.parametrize(("old", "new", "field"), NEEDED, ids=[n[2] for n in NEEDED])
def test_a_definition_without_a_needed_field_is_one_line(tmp_path, old, new, field):
    text = (VARIANT + "\n").replace(old, new, 1)
    assert text != VARIANT + "\n"
    path = write_log(tmp_path / "bad.mcap", text.encode(), standard_ping, pings=2)
    with pytest.raises(InputError) as e:
        FrameSource(path, points_topic=TOPIC)
    msg = str(e.value)
    assert field in msg and TOPIC in msg and "\n" not in msg
    # `info` still shows the log and says why the topic cannot be read
    s = summarise_log(path)
    assert TOPIC not in s.images and any(field in n for n in s.notes)


def test_a_missing_field_through_the_cli_is_an_error_line(tmp_path, capsys):
    text = VARIANT.replace("uint32 beam_count\n", "")
    path = write_log(tmp_path / "bad.mcap", text.encode(), standard_ping, pings=2)
    code = run(["process", str(path), "--points-topic", TOPIC, "--out", str(tmp_path / "run")])
    err = capsys.readouterr().err
    assert code == 1 and "Traceback" not in err
    assert "error:" in err and "image.beam_count" in err
    assert not (tmp_path / "run").exists() or not any((tmp_path / "run").iterdir())


def test_optional_fields_may_be_missing(tmp_path):
    """ping_info is read when present; a driver that leaves it out still decodes."""
    text = VARIANT.replace("PingInfo ping_info\n", "")
    store = variant_store(text)
    T = store.types

    def ping(i):
        sec, nsec = divmod(stamp(i), 10**9)
        msg = T[TYPE](
            T["std_msgs/msg/Header"](T["builtin_interfaces/msg/Time"](sec, nsec), "", "sonar"),
            [T["geometry_msgs/msg/Vector3"](*map(float, d)) for d in fan(8)],
            0,
            np.asarray(RANGES, np.float32),
            T["marine_acoustic_msgs/msg/SonarImageData"](
                True, 2, 8, np.frombuffer(PX.astype(">u2").tobytes(), np.uint8), 0.0
            ),
        )
        return bytes(store.serialize_cdr(msg, TYPE))

    path = write_log(tmp_path / "noping.mcap", text.encode(), ping, pings=1)
    codec, definition = fls_schema.topic_codec(open_log(path), TOPIC)
    assert definition == fls_schema.VARIANT and codec is not None
    img = codec.decode(ping(0))
    assert img.frequency == 0.0 and len(img.tx_beamwidths) == 0
    np.testing.assert_array_equal(img.intensity, PX)


def test_an_undefined_dependency_is_named(tmp_path):
    text = VARIANT.replace("PingInfo ping_info", "PingInfo ping_info\nacme_msgs/Gain gain")
    path = write_log(tmp_path / "dep.mcap", text.encode(), standard_ping, pings=1)
    with pytest.raises(InputError, match="acme_msgs/msg/Gain"):
        FrameSource(path, points_topic=TOPIC)


def test_a_variant_with_a_wider_field_type_decodes(reference, tmp_path):
    """Same names, another base type (float64[] ranges): read by name, values as logged."""
    text = VARIANT.replace("float32[] ranges", "float64[] ranges")
    store = variant_store(text)
    path = write_log(
        tmp_path / "wide.mcap", text.encode(), lambda i: encode_variant(store, i, ranges=np.float64)
    )
    assert fls_schema.topic_codec(open_log(path), TOPIC)[1] == fls_schema.VARIANT
    assert_same_frames(frames(path), reference[1])


def test_a_variant_that_leaves_out_a_dependency_takes_the_bundled_one(reference, tmp_path):
    """A writer that embeds only the types it changed: the others are the published ones."""
    text = VARIANT.split(SEP + "MSG: std_msgs/Header")[0]
    store = variant_store(VARIANT)
    path = write_log(tmp_path / "part.mcap", text.encode(), lambda i: encode_variant(store, i))
    with pytest.raises(InputError):  # the Header the variant's bytes carry is not the bundled one
        list(FrameSource(path, points_topic=TOPIC))
    std_header = VARIANT.replace("string vehicle\n", "")
    store = variant_store(std_header)
    path = write_log(
        tmp_path / "part2.mcap",
        std_header.split(SEP + "MSG: std_msgs/Header")[0].encode(),
        lambda i: encode_variant(store, i),
    )
    assert fls_schema.topic_codec(open_log(path), TOPIC)[1] == fls_schema.VARIANT
    assert_same_frames(frames(path), reference[1])
