"""FLS images whose MCAP embeds the definition as ROS 2 IDL (schema encoding "ros2idl", issue 19).

The IDL texts are made here from the bundled .msg definitions the way rosidl_adapter writes them
(modules, `_Constants` modules, #include lines, @verbatim comments, `sequence<...>`), each
dependency after a line of 80 '=' and `IDL: pkg/msg/Type` (the MCAP format registry). The pings
themselves are serialised by rosbags, independent of hfrecon's decoder."""

from __future__ import annotations

import numpy as np
import pytest
from rosbags.interfaces import Nodetype
from test_fls_schema import (
    TOPIC,
    TYPE,
    assert_same_frames,
    encode_variant,
    frames,
    reference,  # noqa: F401  (the module fixture)
    stamp,
    standard_ping,
    variant_store,
)

from hfrecon.errors import InputError
from hfrecon.io import fls_schema
from hfrecon.io.log_info import summarise_log
from hfrecon.io.mcap_log import open_log
from hfrecon.io.mcap_source import FrameSource
from hfrecon.io.sonar_image import decode_projected_sonar_image
from hfrecon.msgdefs import BUNDLED

SEP = "=" * 80
IDL_NAMES = {"bool": "boolean", "byte": "octet", "char": "uint8", "float32": "float",
             "float64": "double"}  # fmt: skip


def _type(node) -> str:
    kind, ref = node
    if kind == Nodetype.NAME:
        return ref.replace("/", "::")
    base, bound = ref
    name = IDL_NAMES.get(base, str(base))
    return f"string<{bound}>" if name == "string" and bound else name


def _member(name: str, node) -> str:
    kind, ref = node
    if kind == Nodetype.SEQUENCE:
        return f"sequence<{_type(ref[0])}{f', {ref[1]}' if ref[1] else ''}> {name};"
    if kind == Nodetype.ARRAY:
        return f"{_type(ref[0])} {name}[{ref[1]}];"
    return f"{_type(node)} {name};"


def idl_text(typename: str, consts, fields) -> str:
    """One .idl file as rosidl_adapter writes it for a .msg."""
    pkg, sub, name = typename.split("/")
    deps = set()
    for _, (kind, ref) in fields:
        elem = ref[0] if kind in (Nodetype.SEQUENCE, Nodetype.ARRAY) else (kind, ref)
        if elem[0] == Nodetype.NAME:
            deps.add(elem[1])
    out = ["// generated from rosidl_adapter/resource/msg.idl.em",
           f"// with input from {pkg}/{sub}/{name}.msg", ""]  # fmt: skip
    out += [f'#include "{d}.idl"' for d in sorted(deps)]
    out += ["", f"module {pkg} {{", f"  module {sub} {{"]
    if consts:
        out.append(f"    module {name}_Constants {{")
        out += [f"      const {IDL_NAMES.get(t, t)} {c} = {v};" for c, t, v in consts]
        out.append("    };")
    out += ['    @verbatim (language="comment", text=', f'      "The {name} message.")']
    out.append(f"    struct {name} {{")
    for fname, node in fields:
        out += ['      @verbatim (language="comment", text=', '        "A field.")']
        out += [f"      {_member(fname, node)}", ""]
    out += ["    };", "  };", "};", ""]
    return "\n".join(out)


def schema(types: dict, top: str = TYPE) -> str:
    """A ros2idl schema: the top-level type's IDL, then each dependency's section."""
    parts = [idl_text(top, *types[top])]
    parts += [f"{SEP}\nIDL: {t}\n{idl_text(t, *types[t])}" for t in types if t != top]
    return "\n".join(parts)


def write_log(path, text: str, ping, pings: int = 6):
    from mcap_factory import Ros2LogWriter

    with Ros2LogWriter(path) as w:
        w.write_tf(0, [("base_link", "sonar", np.eye(4))], static=True)
        for i in range(pings):
            w.write_tf(stamp(i) - 10**7, [("map", "base_link", np.eye(4))])
            w.write_tf(stamp(i) + 10**7, [("map", "base_link", np.eye(4))])
            w.write_raw(TOPIC, TYPE, ping(i), stamp(i), schema_data=text.encode(),
                        schema_encoding="ros2idl")  # fmt: skip
    return path


def standard_types() -> dict:
    bundled = fls_schema.bundled_types()
    return {t: bundled[t] for t in (TYPE, *BUNDLED[:-1])}


def test_the_standard_idl_definition_is_the_bundled_one(reference, tmp_path):  # noqa: F811
    text = schema(standard_types())
    assert "#include" in text and "SonarImageData_Constants" in text and f"{SEP}\nIDL: " in text
    path = write_log(tmp_path / "idl.mcap", text, standard_ping)
    codec, definition = fls_schema.topic_codec(open_log(path), TOPIC)
    assert definition == fls_schema.SAME
    assert codec is not None and codec.decode is decode_projected_sonar_image
    assert_same_frames(frames(path), reference[1])
    assert "definition: embedded = bundled" in summarise_log(path).images[TOPIC]


def _parsed(text: str) -> dict:
    """The types of a .msg text (test_fls_schema.VARIANT), to write them as IDL."""
    from rosbags.typesys import get_types_from_msg

    return dict(get_types_from_msg(text, TYPE))


def test_a_variant_idl_definition_decodes_through_its_types(reference, tmp_path):  # noqa: F811
    from test_fls_schema import VARIANT

    store = variant_store(VARIANT)
    path = write_log(
        tmp_path / "v.mcap", schema(_parsed(VARIANT)), lambda i: encode_variant(store, i)
    )
    codec, definition = fls_schema.topic_codec(open_log(path), TOPIC)
    assert definition == fls_schema.VARIANT and codec is not None
    assert_same_frames(frames(path), reference[1])
    assert "definition: embedded variant" in summarise_log(path).images[TOPIC]


def test_an_idl_without_a_needed_field_is_one_line(tmp_path):
    types = standard_types()
    consts, fields = types["marine_acoustic_msgs/msg/SonarImageData"]
    types["marine_acoustic_msgs/msg/SonarImageData"] = (
        consts, [f for f in fields if f[0] != "beam_count"]
    )  # fmt: skip
    path = write_log(tmp_path / "bad.mcap", schema(types), standard_ping, pings=1)
    with pytest.raises(InputError) as e:
        FrameSource(path, points_topic=TOPIC)
    msg = str(e.value)
    assert "image.beam_count" in msg and TOPIC in msg and "\n" not in msg


@pytest.mark.parametrize(
    "text, words",
    [
        ("module x { module msg { struct Y { int32 a; }; }; };",
         "does not define marine_acoustic_msgs/msg/ProjectedSonarImage"),
        ("module marine_acoustic_msgs { struct ProjectedSonarImage { float x } };",
         "does not parse"),
        (f"{SEP}\nIDL: a/msg/B\nthis is not IDL", "does not parse \\(section 2"),
    ],
    ids=["no-such-type", "syntax", "bad-section"],
)  # fmt: skip
def test_an_unusable_idl_is_one_line(tmp_path, text, words):
    path = write_log(tmp_path / "bad.mcap", text, standard_ping, pings=1)
    with pytest.raises(InputError, match=words) as e:
        FrameSource(path, points_topic=TOPIC)
    assert "\n" not in str(e.value) and "ros2idl" in str(e.value)
    s = summarise_log(path)  # info still shows the log, with a note
    assert TOPIC not in s.images and any("ros2idl" in n for n in s.notes)


def test_another_schema_encoding_is_left_to_the_bundled_one(reference, tmp_path):  # noqa: F811
    from mcap_factory import Ros2LogWriter

    path = tmp_path / "omg.mcap"
    with Ros2LogWriter(path) as w:
        w.write_tf(0, [("base_link", "sonar", np.eye(4))], static=True)
        for i in range(6):
            w.write_tf(stamp(i) - 10**7, [("map", "base_link", np.eye(4))])
            w.write_tf(stamp(i) + 10**7, [("map", "base_link", np.eye(4))])
            w.write_raw(TOPIC, TYPE, standard_ping(i), stamp(i), schema_data=b"module x {};",
                        schema_encoding="omgidl")  # fmt: skip
    codec, definition = fls_schema.topic_codec(open_log(path), TOPIC)
    assert definition == "bundled (omgidl definition not read)"
    assert codec is not None and codec.decode is decode_projected_sonar_image
    assert_same_frames(frames(path), reference[1])
