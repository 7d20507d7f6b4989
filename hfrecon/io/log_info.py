"""What a log holds: topics (schema, encoding, count, rate, span), the TF tree, and which
topics the frame source would use (`hfrecon info`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from hfrecon.errors import InputError
from hfrecon.io.mcap_log import McapLog, Stop, TopicInfo
from hfrecon.io.messages import CLOUD, POSE, TF, codec_for
from hfrecon.io.sources import SourceChoice, choose_sources, is_static_topic


@dataclass
class LogSummary:
    """The result of one scan over a log."""

    path: Path
    size: int
    topics: list[TopicInfo]
    start_ns: int | None
    end_ns: int | None
    tf_edges: list[tuple[str, str, bool]]  # (parent, child, static), sorted
    choice: SourceChoice | None
    choice_error: str | None  # why no source could be chosen (ambiguous, missing)
    sensor_frame: str | None
    fixed_frame: str | None
    stop: Stop | None
    notes: list[str] = field(default_factory=list)

    @property
    def duration_s(self) -> float:
        """Log-time span in seconds."""
        if self.start_ns is None or self.end_ns is None:
            return 0.0
        return (self.end_ns - self.start_ns) / 1e9


def rate_hz(t: TopicInfo) -> float | None:
    """Mean message rate of a topic over its own span, None with fewer than 2 messages."""
    if not t.count or t.count < 2 or t.first_ns is None or t.last_ns == t.first_ns:
        return None
    return (t.count - 1) / ((t.last_ns - t.first_ns) / 1e9)


def summarise_log(
    path: str | Path,
    *,
    points_topic: str | None = None,
    pose_topic: str | None = None,
    fixed_frame: str | None = None,
) -> LogSummary:
    """Scan the whole log once: per-topic counts and spans, TF edges, first cloud frame."""
    log = McapLog(path)
    try:
        choice, choice_error = choose_sources(log.topics, points_topic, pose_topic), None
    except InputError as e:
        if points_topic or pose_topic:  # a flag that does not fit the log is the user's error
            raise
        choice, choice_error = None, str(e)  # ambiguous or missing: info still shows the log
    counts = {t: TopicInfo(i.topic, i.schema, i.schema_encoding, i.message_encoding, 0)
              for t, i in log.topics.items()}  # fmt: skip
    edges: dict[str, tuple[str, bool]] = {}
    sensor_frame = pose_frame = None
    notes: list[str] = []
    for schema, channel, msg in log.messages(None):
        info = counts[channel.topic]
        info.count += 1
        t = msg.log_time
        info.first_ns = t if info.first_ns is None else min(info.first_ns, t)
        info.last_ns = t if info.last_ns is None else max(info.last_ns, t)
        codec = codec_for(schema.name) if schema else None
        if codec is None or codec.encoding != channel.message_encoding:
            continue
        chosen = choice is None or channel.topic in choice.topics
        try:
            if codec.kind == TF:
                for tf in codec.decode(msg.data):
                    edges[tf.child] = (tf.parent, is_static_topic(channel.topic))
            elif codec.kind == CLOUD and sensor_frame is None and chosen:
                sensor_frame = codec.decode(msg.data).frame_id
            elif codec.kind == POSE and pose_frame is None and chosen:
                pose_frame = codec.decode(msg.data).parent
        except (InputError, ValueError) as e:
            notes.append(f"malformed message on {channel.topic}: {e}")
    tf_edges = sorted((p, c, s) for c, (p, s) in edges.items())
    if fixed_frame is None and choice is not None and sensor_frame is not None:
        fixed_frame = _root(edges, pose_frame if choice.pose_mode == "topic" else sensor_frame)
    return LogSummary(
        path=log.path,
        size=log.size,
        topics=sorted(counts.values(), key=lambda i: i.topic),
        start_ns=log.start_ns,
        end_ns=log.end_ns,
        tf_edges=tf_edges,
        choice=choice,
        choice_error=choice_error,
        sensor_frame=sensor_frame,
        fixed_frame=fixed_frame,
        stop=log.stop,
        notes=notes[:5],
    )


def _root(edges: dict[str, tuple[str, bool]], frame: str | None) -> str | None:
    seen = set()
    while frame in edges and frame not in seen:
        seen.add(frame)
        frame = edges[frame][0]
    return frame
