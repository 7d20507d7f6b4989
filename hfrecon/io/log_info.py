"""What a log holds: topics (schema, encoding, count, rate, span), the TF tree, and which
topics the frame source would use (`hfrecon info`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hfrecon.errors import InputError
from hfrecon.io.fls_schema import topic_codec
from hfrecon.io.log_types import Stop, TopicInfo
from hfrecon.io.mcap_log import open_log
from hfrecon.io.messages import CLOUD, IMAGE, POSE, TF
from hfrecon.io.sources import SourceChoice, choose_sources, is_static_topic
from hfrecon.io.tf import StampedTransform, TfCycleError, TransformBuffer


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
    cycle: str | None = None  # the TF cycle that makes the log unusable, named
    images: dict[str, str] = field(default_factory=dict)  # FLS image topic -> its first ping

    @property
    def duration_s(self) -> float:
        """Log-time span in seconds."""
        if self.start_ns is None or self.end_ns is None:
            return 0.0
        return (self.end_ns - self.start_ns) / 1e9


def rate_hz(t: TopicInfo) -> float | None:
    """Mean message rate of a topic over its own span, None with fewer than 2 messages."""
    if not t.count or t.count < 2 or t.first_ns is None or t.last_ns is None:
        return None
    if t.last_ns == t.first_ns:
        return None
    return (t.count - 1) / ((t.last_ns - t.first_ns) / 1e9)


def summarise_log(
    path: str | Path,
    *,
    points_topic: str | None = None,
    pose_topic: str | None = None,
    fixed_frame: str | None = None,
) -> LogSummary:
    """Scan the whole log once: per-topic counts and spans, TF edges, first cloud frame, and
    the fixed frame `process` would pick (the same rule on the same tree: `world_frame`)."""
    log = open_log(path)
    try:
        choice, choice_error = choose_sources(log.topics, points_topic, pose_topic), None
    except InputError as e:
        if points_topic or pose_topic:  # a flag that does not fit the log is the user's error
            raise
        choice, choice_error = None, str(e)  # ambiguous or missing: info still shows the log
    counts = {t: TopicInfo(i.topic, i.schema, i.schema_encoding, i.message_encoding, 0)
              for t, i in log.topics.items()}  # fmt: skip
    notes: list[str] = []
    codecs, definitions = _codecs(log, notes)
    tree = _Tree(choice)
    images: dict[str, str] = {}
    for topic, t, data in log.messages(None):
        info = counts[topic]
        info.count = (info.count or 0) + 1
        info.first_ns = t if info.first_ns is None else min(info.first_ns, t)
        info.last_ns = t if info.last_ns is None else max(info.last_ns, t)
        codec = codecs[topic]
        if codec is None or codec.encoding != info.message_encoding:
            continue
        try:
            decoded = codec.decode(data)
            if codec.kind == IMAGE and topic not in images:
                images[topic] = f"{describe_image(decoded)}; definition: {definitions[topic]}"
            tree.message(codec.kind, topic, decoded)
        except (InputError, ValueError) as e:
            notes.append(f"malformed message on {topic}: {e}")
    if tree.cycle:
        notes.insert(0, tree.cycle)
    if tree.bad_poses:
        notes.append(
            f"{tree.bad_poses} pose sample(s) with NaN/inf or absurd (> 1e9 m) values or a zero "
            "quaternion"
        )
    if log.bad_chunks:
        notes.append(f"{log.bad_chunks} damaged MCAP chunk(s) skipped ({log.bad_chunk_reason})")
    if fixed_frame is None and choice is not None and not tree.cycle:
        fixed_frame = tree.fixed_frame()
    return LogSummary(
        path=log.path,
        size=log.size,
        topics=sorted(counts.values(), key=lambda i: i.topic),
        start_ns=log.start_ns,
        end_ns=log.end_ns,
        tf_edges=sorted((p, c, s) for c, (p, s) in tree.edges.items()),
        choice=choice,
        choice_error=choice_error,
        sensor_frame=tree.sensor_frame,
        fixed_frame=fixed_frame,
        stop=log.stop,
        notes=notes[:5],
        cycle=tree.cycle,
        images=images,
    )


def _codecs(log, notes: list[str]) -> tuple[dict, dict[str, str]]:
    """Each topic's codec (an FLS image topic's by the definition the log embeds) and which
    definition each image topic uses; one hfrecon cannot read is a note, its topic not decoded."""
    codecs, definitions = {}, {}
    for t in log.topics:
        try:
            codecs[t], definition = topic_codec(log, t)
        except InputError as e:
            codecs[t], definition = None, None
            notes.append(str(e))
        if definition is not None:
            definitions[t] = definition
    return codecs, definitions


def describe_image(img) -> str:
    """One FLS ping in a line: beams x bins, range span and step, aperture, pixel type."""
    from hfrecon.msgdefs import IMAGE_DTYPES

    r = img.ranges
    step = (r[-1] - r[0]) / (len(r) - 1) if len(r) > 1 else 0.0
    tx = img.tx_beamwidths
    if len(tx):
        aperture = f"{np.degrees(np.median(tx)):.1f} deg vertical (ping_info)"
    else:
        aperture = "vertical aperture not logged ([sonar] elevation_aperture_deg)"
    d = img.directions
    az = np.degrees(np.arctan2(d[:, 1], d[:, 0]))
    kind = np.dtype(IMAGE_DTYPES[img.dtype_code]).name
    return (
        f"{img.beams} beams x {img.bins} bins, {r[0]:.2f}..{r[-1]:.2f} m by {step:.3f} m, "
        f"azimuth {az.min():.1f}..{az.max():.1f} deg, {aperture}, {kind}"
    )


class _Tree:
    """The frame tree as the frame source builds it, message by message (edges, poses of a pose
    topic, the first cloud's frame), and the world frame at the first cloud that reaches one."""

    def __init__(self, choice: SourceChoice | None):
        self.choice = choice
        self.buf = TransformBuffer()
        self.edges: dict[str, tuple[str, bool]] = {}  # every TF edge seen, for the table
        self.sensor_frame: str | None = None
        self.world: str | None = None
        self.cycle: str | None = None
        self.bad_poses = 0

    def message(self, kind: str, topic: str, decoded) -> None:
        c = self.choice
        chosen = c is None or topic in c.topics
        if kind == TF:
            for tf in decoded:
                self.edges[tf.child] = (tf.parent, is_static_topic(topic))
                if chosen and c is not None:
                    self._add(tf, c.is_static(topic), topic)
        elif kind in (CLOUD, IMAGE) and chosen and c is not None:
            if self.sensor_frame is None:
                self.sensor_frame = decoded.frame_id
            if self.world is None and self.cycle is None:
                self.world = self.buf.world_frame(decoded.frame_id, c.moving)
        elif kind == POSE and chosen and c is not None and self.sensor_frame is not None:
            body = self.buf.static_root(self.sensor_frame)
            child = decoded.child or body
            tf = StampedTransform(
                decoded.stamp_ns, decoded.parent, child, decoded.translation, decoded.rotation
            )
            self._add(tf, False, topic)

    def _add(self, tf: StampedTransform, static: bool, topic: str) -> None:
        if self.cycle is not None:
            return
        try:
            if not self.buf.add(tf, static=static):
                self.bad_poses += 1
        except TfCycleError as e:
            self.cycle = f"{e} (edge {tf.parent} -> {tf.child} on {topic})"

    def fixed_frame(self) -> str | None:
        """The world of the first cloud that reached one; else what the whole tree gives."""
        if self.world is None and self.sensor_frame is not None and self.choice is not None:
            return self.buf.world_frame(self.sensor_frame, self.choice.moving)
        return self.world
