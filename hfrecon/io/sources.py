"""Which topics of a log carry the point clouds and the poses (found by schema name)."""

from __future__ import annotations

from dataclasses import dataclass

from hfrecon.errors import AmbiguousSourceError, InputError
from hfrecon.io.log_types import TopicInfo
from hfrecon.io.messages import CLOUD, IMAGE, POSE, TF, codec_for

ENCODINGS = "cdr (ROS 2), ros1 (ROS 1) and protobuf (Foxglove)"
MEASUREMENTS = "/hfrecon/measurements"  # the cloud topic of hfrecon's own MCAP output


@dataclass(frozen=True)
class SourceChoice:
    """The chosen topics. pose_mode "tf": the TF tree (all TF topics) gives the sensor pose;
    "topic": one PoseStamped/Odometry/PoseInFrame topic plus the static TF topics."""

    points_topic: str
    pose_mode: str
    pose_topic: str | None
    tf_topics: tuple[str, ...]
    static_topics: tuple[str, ...]
    why: str

    @property
    def moving(self) -> bool:
        """Whether the poses move (a pose topic or a dynamic TF topic), not static TF only."""
        return self.pose_mode == "topic" or any(t not in self.static_topics for t in self.tf_topics)

    @property
    def topics(self) -> tuple[str, ...]:
        """Every topic the frame source reads."""
        extra = (self.pose_topic,) if self.pose_topic else ()
        return (self.points_topic, *extra, *self.tf_topics)

    def is_static(self, topic: str) -> bool:
        """Whether a TF topic carries static transforms."""
        return topic in self.static_topics


def is_static_topic(topic: str) -> bool:
    """ROS convention: static transforms are published on /tf_static (latched)."""
    return "tf_static" in topic


def _listing(topics: list[TopicInfo]) -> str:
    return (
        ", ".join(f"{t.topic} ({t.schema})" for t in sorted(topics, key=lambda t: t.topic))
        or "none"
    )


def _of_kind(topics: dict[str, TopicInfo], kind: str) -> list[TopicInfo]:
    return [
        t
        for t in topics.values()
        if (c := codec_for(t.schema, t.message_encoding)) and c.kind == kind and t.count != 0
    ]


def _check_encoding(t: TopicInfo) -> None:
    codec = codec_for(t.schema, t.message_encoding)
    if codec is None or codec.encoding != t.message_encoding:
        raise InputError(
            f"topic {t.topic} ({t.schema}) has message encoding {t.message_encoding!r}; "
            f"hfrecon reads {ENCODINGS}"
        )


def _pick_points(topics: dict[str, TopicInfo], points_topic: str | None) -> TopicInfo:
    clouds = _measurements(topics, points_topic)
    if points_topic is not None:
        t = topics.get(points_topic)
        if t is None or t not in clouds:
            raise InputError(
                f"--points-topic {points_topic} is not a point-cloud topic of this log; "
                f"point-cloud topics: {_listing(clouds)}"
            )
        return t
    if not clouds:
        raise InputError(
            "log has no point-cloud topic (sensor_msgs/msg/PointCloud2 or foxglove.PointCloud); "
            f"its topics: {_listing(list(topics.values()))}"
        )
    own = [t for t in clouds if t.topic == MEASUREMENTS]
    if len(clouds) > 1 and own:  # hfrecon's own output: its measurements, not its grids
        return own[0]
    if len(clouds) > 1:
        raise AmbiguousSourceError(
            f"several point-cloud topics: {_listing(clouds)}; pick one with --points-topic"
        )
    return clouds[0]


def _measurements(topics: dict[str, TopicInfo], points_topic: str | None) -> list[TopicInfo]:
    """The point-cloud topics; FLS image topics (issue 19) when named or when there is no cloud."""
    clouds = _of_kind(topics, CLOUD)
    images = _of_kind(topics, IMAGE)
    if points_topic is not None or not clouds:
        return clouds + images
    return clouds


def choose_sources(
    topics: dict[str, TopicInfo], points_topic: str | None = None, pose_topic: str | None = None
) -> SourceChoice:
    """Pick the cloud topic and the pose source; raise InputError/AmbiguousSourceError."""
    cloud = _pick_points(topics, points_topic)
    _check_encoding(cloud)
    tfs = _of_kind(topics, TF)
    poses = _of_kind(topics, POSE)
    static = tuple(t.topic for t in tfs if is_static_topic(t.topic))
    dynamic = [t for t in tfs if not is_static_topic(t.topic)]
    for t in tfs:
        _check_encoding(t)
    all_tf = tuple(t.topic for t in tfs)
    if pose_topic is not None:
        t = topics.get(pose_topic)
        if t is not None and t in tfs:
            return SourceChoice(cloud.topic, "tf", None, all_tf, static, "--pose-topic (TF)")
        if t is None or t not in poses:
            raise InputError(
                f"--pose-topic {pose_topic} is not a pose or TF topic of this log; "
                f"candidates: {_listing(poses + tfs)}"
            )
        _check_encoding(t)
        return SourceChoice(cloud.topic, "topic", t.topic, static, static, "--pose-topic")
    if dynamic:
        why = f"preferred over {_listing(poses)}" if poses else "the log's TF tree"
        return SourceChoice(cloud.topic, "tf", None, all_tf, static, why)
    if len(poses) > 1:
        raise AmbiguousSourceError(
            f"several pose topics and no /tf: {_listing(poses)}; pick one with --pose-topic"
        )
    if poses:
        _check_encoding(poses[0])
        return SourceChoice(cloud.topic, "topic", poses[0].topic, static, static, "only pose topic")
    if static:
        return SourceChoice(cloud.topic, "tf", None, all_tf, static, "static TF only")
    raise InputError(
        "log has no poses: no /tf (tf2_msgs/msg/TFMessage, foxglove.FrameTransform(s)), "
        "PoseStamped, Odometry or foxglove.PoseInFrame topic; "
        f"its topics: {_listing(list(topics.values()))}"
    )
