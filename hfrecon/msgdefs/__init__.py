"""ROS 2 message definitions bundled with hfrecon (the published .msg texts), for the messages
hfrecon reads but rosbags' type stores leave out: marine_acoustic_msgs' ProjectedSonarImage and
its parts. The simulator registers them to write FLS images; the reader decodes their layout."""

from __future__ import annotations

from importlib import resources

SONAR_IMAGE = "marine_acoustic_msgs/msg/ProjectedSonarImage"
# SonarImageData.DTYPE_* codes -> numpy base type (the constants of SonarImageData.msg)
IMAGE_DTYPES = {
    0: "u1",
    1: "i1",
    2: "u2",
    3: "i2",
    4: "u4",
    5: "i4",
    6: "u8",
    7: "i8",
    8: "f4",
    9: "f8",
}
# dependencies first: a type store can only register a type whose field types it knows
BUNDLED = (
    "builtin_interfaces/msg/Time",
    "std_msgs/msg/Header",
    "geometry_msgs/msg/Vector3",
    "marine_acoustic_msgs/msg/PingInfo",
    "marine_acoustic_msgs/msg/SonarImageData",
    SONAR_IMAGE,
)


def msg_text(typename: str) -> str:
    """The .msg text of one bundled type (`pkg/msg/Name`)."""
    pkg, _, name = typename.split("/")
    return (resources.files(__name__) / pkg / f"{name}.msg").read_text(encoding="utf-8")


def register(store) -> None:
    """Add the bundled types a rosbags type store lacks (it keeps its own std/geometry ones)."""
    from rosbags.typesys import get_types_from_msg

    for typename in BUNDLED:
        if typename not in store.types:
            store.register(get_types_from_msg(msg_text(typename), typename))
