"""Which definition decodes an FLS image topic: the one the log embeds, or hfrecon's bundled one.

An MCAP schema record of encoding "ros2msg" carries the top-level .msg text followed by a
"=====...\\nMSG: pkg/Type" section per dependency. Parsed by rosbags (which drops comments and
whitespace and resolves package-relative names), it is compared with the bundled definitions
(hfrecon/msgdefs): the same -> hfrecon's own decoder of the published layout
(hfrecon.io.sonar_image); different (a driver's own variant) -> rosbags deserialises with the
embedded types and the fields hfrecon reads are taken by name. Encoding "ros2idl" (the .idl
texts, each dependency after a "=====...\nIDL: pkg/msg/Type" line) is parsed section by section
by rosbags' IDL parser (preprocessor lines such as #include dropped: rosbags does not read them)
and then treated the same way. No schema data, or another schema encoding -> the bundled
decoder. A definition without a field hfrecon needs is refused when the topic is opened (one
InputError naming the field), not per message."""

from __future__ import annotations

import dataclasses
import functools
import re
from collections.abc import Callable

import numpy as np
from rosbags.interfaces import Nodetype

from hfrecon.errors import InputError
from hfrecon.io.messages import IMAGE, Codec, codec_for
from hfrecon.io.sonar_image import ImageData, SonarImage, image_from_fields
from hfrecon.msgdefs import BUNDLED, SONAR_IMAGE, msg_text

SAME, VARIANT, NONE = "embedded = bundled", "embedded variant", "bundled (none embedded)"
# field paths hfrecon reads, from the message down; a sequence field's path continues into
# its element type (beam_directions.x: x of each Vector3)
REQUIRED = (
    "header.stamp.sec",
    "header.stamp.nanosec",
    "header.frame_id",
    "beam_directions.x",
    "beam_directions.y",
    "beam_directions.z",
    "ranges",
    "image.is_bigendian",
    "image.dtype",
    "image.beam_count",
    "image.data",
)
# read when present (the bundled decoder reads them too); absent: 0 / empty, as a driver that
# reports none
OPTIONAL = (
    "ping_info.frequency",
    "ping_info.sound_speed",
    "ping_info.tx_beamwidths",
    "ping_info.rx_beamwidths",
)
_NUMERIC = {
    "bool",
    "byte",
    "char",
    "int8",
    "uint8",
    "int16",
    "uint16",
    "int32",
    "uint32",
    "int64",
    "uint64",
    "float32",
    "float64",
}
_BYTES = {"uint8", "byte", "char", "int8"}
_SEQ = (Nodetype.ARRAY, Nodetype.SEQUENCE)
ENCODINGS = ("ros2msg", "ros2idl")  # schema encodings read; others: the bundled definition
# the line pair that starts each dependency of a ros2idl schema (the MCAP format registry)
_IDL_SECTION = re.compile(r"^={10,}[ \t]*\r?\nIDL:[^\n]*(?:\n|$)", re.MULTILINE)


def full_name(name: str) -> str:
    """pkg/Type -> pkg/msg/Type (the name a rosbags store and hfrecon's codecs use)."""
    parts = name.split("/")
    return f"{parts[0]}/msg/{parts[1]}" if len(parts) == 2 else name


@functools.cache
def bundled_types() -> dict:
    """The bundled definitions, parsed: type name -> (constants, fields)."""
    from rosbags.typesys import get_types_from_msg

    out: dict = {}
    for typename in BUNDLED:
        out.update(get_types_from_msg(msg_text(typename), typename))
    return out


def parse_embedded(name: str, data: bytes, encoding: str = "ros2msg") -> dict:
    """The types an embedded definition (ros2msg or ros2idl) holds; InputError when it does not
    parse (or, ros2idl, when it does not define `name` itself)."""
    if encoding == "ros2idl":
        return parse_idl(name, data)
    from rosbags.typesys import get_types_from_msg

    try:
        return dict(get_types_from_msg(bytes(data).decode("utf-8"), full_name(name)))
    except Exception as e:  # rosbags raises its own TypesysError, and parser errors
        why = " ".join(str(e).split())  # one line
        raise InputError(
            f"the embedded definition of {name} does not parse ({why}"[:199] + ")"
        ) from None


def parse_idl(name: str, data: bytes) -> dict:
    """The types of a ros2idl schema: each section parsed on its own by rosbags (which reads
    neither the section lines nor preprocessor directives, so both are blanked out)."""
    from rosbags.typesys import get_types_from_idl

    try:
        text = bytes(data).decode("utf-8")
    except UnicodeDecodeError:
        raise InputError(f"the embedded ros2idl definition of {name} is not UTF-8") from None
    types: dict = {}
    for k, section in enumerate(_IDL_SECTION.split(text)):
        lines = section.splitlines()
        body = "\n".join("" if ln.lstrip().startswith("#") else ln for ln in lines)
        if not body.strip():
            continue
        try:
            types.update(get_types_from_idl(body))
        except Exception as e:  # rosbags' TypesysError (its text quotes the whole input)
            first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
            raise InputError(
                f"the embedded ros2idl definition of {name} does not parse (section {k + 1}: "
                f"{first.rstrip(':')})"
            ) from None
    if full_name(name) not in types:
        raise InputError(
            f"the embedded ros2idl definition of {name} does not define {full_name(name)}"
        )
    return types


def _element(node) -> tuple:
    """The element type of a sequence/array field, the field itself otherwise."""
    kind, rest = node
    return rest[0] if kind in _SEQ else node


def _field(types: dict, typename: str, path: str):
    """The type node at a dotted field path, None when a field on it is missing."""
    node = (Nodetype.NAME, typename)
    for part in path.split("."):
        kind, ref = _element(node)
        if kind != Nodetype.NAME or ref not in types:
            return None
        fields = dict(types[ref][1])
        if part not in fields:
            return None
        node = fields[part]
    return node


def _base(node) -> str | None:
    """The base type name of a field or its elements (e.g. 'float32'), None for a message."""
    kind, ref = _element(node)
    return ref[0] if kind == Nodetype.BASE else None


def check_fields(types: dict, name: str) -> tuple[str, ...]:
    """InputError for the first field hfrecon needs that the definition lacks (or holds as a
    type hfrecon cannot read); the optional fields it has."""
    typename = full_name(name)
    for path in REQUIRED:
        node = _field(types, typename, path)
        if node is None:
            raise InputError(
                f"the embedded definition of {name} has no field {path}, which hfrecon needs"
            )
        base = _base(node)
        want = {"header.frame_id": {"string"}, "image.data": _BYTES}.get(path, _NUMERIC)
        is_seq = node[0] in _SEQ
        if base not in want or (path in ("image.data", "ranges")) != is_seq:
            raise InputError(
                f"the embedded definition of {name} gives {path} a type hfrecon cannot read "
                f"({base or 'a message'})"
            )
    return tuple(p for p in OPTIONAL if (node := _field(types, typename, p)) and _base(node))


def _missing_refs(types: dict) -> set[str]:
    refs = set()
    for _consts, fields in types.values():
        for _fname, node in fields:
            kind, ref = _element(node)
            if kind == Nodetype.NAME:
                refs.add(ref)
    return refs - set(types)


def _complete(types: dict, name: str) -> dict:
    """The embedded types and the dependencies they leave out, taken from the bundled ones."""
    bundled = bundled_types()
    types = dict(types)
    while missing := _missing_refs(types):
        unknown = sorted(missing - set(bundled))
        if unknown:
            raise InputError(
                f"the embedded definition of {name} uses {unknown[0]} but does not define it"
            )
        types.update({m: bundled[m] for m in missing})
    return types


def _store(types: dict, name: str):
    """A rosbags type store of exactly these types."""
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.EMPTY)
    try:
        store.register(types)
    except Exception as e:  # rosbags' TypesysError
        raise InputError(f"the embedded definition of {name} cannot be used ({e})"[:200]) from None
    return store


def _get(obj, path: str):
    for part in path.split("."):
        obj = getattr(obj, part)
    return obj


def _from_object(m, optional: tuple[str, ...]) -> SonarImage:
    """The fields hfrecon reads, by name, from a rosbags-deserialised message."""
    stamp = m.header.stamp
    seen = {p: _get(m, p) for p in optional}
    vecs = m.beam_directions
    directions = np.array([(v.x, v.y, v.z) for v in vecs], np.float64).reshape(len(vecs), 3)
    img = m.image
    data = img.data
    if isinstance(data, np.ndarray):
        data = np.ascontiguousarray(data).view(np.uint8)
    return image_from_fields(
        int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec),
        str(m.header.frame_id),
        directions,
        np.asarray(m.ranges, np.float64).reshape(-1),
        ImageData(bool(img.is_bigendian), int(img.dtype), int(img.beam_count), data),
        np.asarray(seen.get("ping_info.tx_beamwidths", ()), np.float64).reshape(-1),
        np.asarray(seen.get("ping_info.rx_beamwidths", ()), np.float64).reshape(-1),
        float(seen.get("ping_info.frequency", 0.0)),
        float(seen.get("ping_info.sound_speed", 0.0)),
    )


def variant_decoder(types: dict, name: str) -> Callable:
    """A decoder of CDR bytes through an embedded definition (checked: see check_fields)."""
    types = _complete(types, name)
    optional = check_fields(types, name)
    store = _store(types, name)
    typename = full_name(name)

    def decode(buf) -> SonarImage:
        try:
            msg = store.deserialize_cdr(bytes(buf), typename)
        except Exception as e:  # rosbags raises struct, index and its own errors on bad bytes
            raise InputError(f"{name} message does not deserialise ({e})"[:200]) from None
        return _from_object(msg, optional)

    return decode


def image_codec(codec: Codec, name: str, encoding: str, data: bytes) -> tuple[Codec, str]:
    """The codec of an image topic for its schema record, and which definition it uses."""
    if not data:
        return codec, NONE
    if encoding not in ENCODINGS:  # e.g. omgidl: left to the bundled one
        return codec, f"bundled ({encoding or 'unnamed'} definition not read)"
    types = parse_embedded(name, data, encoding)
    bundled = bundled_types()
    if full_name(name) == SONAR_IMAGE and all(bundled.get(t) == d for t, d in types.items()):
        return codec, SAME
    return dataclasses.replace(codec, decode=variant_decoder(types, name)), VARIANT


def topic_codec(log, topic: str) -> tuple[Codec | None, str | None]:
    """The codec of one topic of an open log (`codec_for`, and for an FLS image topic the
    definition it embeds) and, for image topics, which definition decodes it."""
    info = log.topics[topic]
    codec = codec_for(info.schema, info.message_encoding)
    if codec is None or codec.kind != IMAGE:
        return codec, None
    encoding, data = getattr(log, "schema_data", {}).get(topic, ("", b""))
    try:
        return image_codec(codec, info.schema, encoding, data)
    except InputError as e:
        raise InputError(f"{log.path.name}: topic {topic}: {e}") from None
