"""The frame source: an MCAP log -> `Frame(stamp_ns, T_world_sensor, points)` in stamp order.

Streaming: messages are read in log-time order; TF and pose messages fill a bounded transform
buffer, clouds wait in a small look-ahead heap until the poses that bracket their stamp have
arrived, then leave in stamp order. Per-message problems (empty clouds, non-finite points,
duplicate or out-of-order stamps, clouds outside the pose history, malformed messages) are
counted in `stats` and summarised in `stats.warnings`; problems with the log as a whole raise
InputError."""

from __future__ import annotations

import heapq
import logging
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hfrecon.errors import InputError
from hfrecon.io.mcap_log import McapLog
from hfrecon.io.messages import CLOUD, TF, codec_for
from hfrecon.io.pointcloud2 import CloudMsg
from hfrecon.io.sources import SourceChoice, choose_sources
from hfrecon.io.tf import StampedTransform, Status, TransformBuffer
from hfrecon.types import Frame

log = logging.getLogger(__name__)
MAX_PENDING = 32  # clouds waiting for a pose; bounds memory when poses stop arriving
PRUNE_EVERY = 64  # messages between TF history prunes


@dataclass
class SourceStats:
    """Counts of one pass over the log."""

    clouds: int = 0  # cloud messages read
    frames: int = 0  # frames yielded
    pose_messages: int = 0
    skipped_no_pose: int = 0  # clouds outside the pose history (or never connected)
    empty_clouds: int = 0  # clouds with no (finite) point
    nonfinite_points: int = 0  # points dropped for NaN/inf coordinates
    nonfinite_clouds: int = 0
    duplicate_stamps: int = 0  # clouds dropped: same stamp as an earlier cloud
    out_of_order_stamps: int = 0  # clouds that arrived after a later-stamped one
    dropped_late: int = 0  # out-of-order clouds that came too late to be put back in order
    malformed_messages: int = 0
    truncated: str | None = None  # where a damaged file stopped
    warnings: list[str] = field(default_factory=list)

    def summarise(self) -> None:
        """Turn the counts into one warning line each."""
        w = []
        if self.empty_clouds:
            w.append(f"{self.empty_clouds} empty cloud(s) skipped")
        if self.nonfinite_points:
            w.append(
                f"{self.nonfinite_points} non-finite point(s) dropped from "
                f"{self.nonfinite_clouds} cloud(s)"
            )
        if self.duplicate_stamps:
            w.append(f"{self.duplicate_stamps} cloud(s) with a duplicate stamp dropped")
        if self.out_of_order_stamps:
            w.append(
                f"{self.out_of_order_stamps} cloud(s) arrived out of stamp order "
                f"({self.dropped_late} too late to reorder, dropped)"
            )
        if self.skipped_no_pose:
            w.append(f"{self.skipped_no_pose} cloud(s) outside the pose history skipped")
        if self.malformed_messages:
            w.append(f"{self.malformed_messages} malformed message(s) skipped")
        if self.truncated:
            w.append(self.truncated)
        self.warnings = self.warnings[:1] + w if self.warnings else w


class FrameSource:
    """Iterating yields `Frame`s in stamp order; see the module docstring."""

    def __init__(
        self,
        path: str | Path,
        *,
        points_topic: str | None = None,
        pose_topic: str | None = None,
        fixed_frame: str | None = None,
        max_pose_gap_s: float = 1.0,
    ):
        self.log = McapLog(path)
        self.choice: SourceChoice = choose_sources(self.log.topics, points_topic, pose_topic)
        self.fixed_frame = fixed_frame  # None: the root of the TF tree, fixed at the first frame
        self.max_gap_ns = int(max_pose_gap_s * 1e9)
        self.stats = SourceStats()
        self._codecs = {t: codec_for(self.log.topics[t].schema) for t in self.choice.topics}
        self.sensor_frame: str | None = None  # the first cloud's frame
        self._body = self._body_frame() if self.choice.pose_mode == "topic" else None
        c = self.choice
        self._moving = c.pose_mode == "topic" or any(t not in c.static_topics for t in c.tf_topics)

    @classmethod
    def from_config(cls, path: str | Path, cfg) -> FrameSource:
        """Build from the `input` section of the pipeline config."""
        return cls(
            path,
            points_topic=cfg.points_topic,
            pose_topic=cfg.pose_topic,
            fixed_frame=cfg.fixed_frame,
            max_pose_gap_s=cfg.max_pose_gap_s,
        )

    @property
    def start_ns(self) -> int:
        """First log time of the file."""
        return self.log.start_ns

    @property
    def end_ns(self) -> int:
        """Last log time of the file."""
        return self.log.end_ns

    @property
    def duration_s(self) -> float:
        """Log-time span in seconds."""
        return self.log.duration_s

    # ---- set-up ----

    def _peek(self) -> tuple[str | None, list[StampedTransform]]:
        """The first cloud's frame and the static transforms logged before it."""
        statics: list[StampedTransform] = []
        topics = [self.choice.points_topic, *self.choice.static_topics]
        for _s, channel, msg in self.log.messages(topics):
            try:
                decoded = self._codecs[channel.topic].decode(msg.data)
            except (InputError, ValueError):
                continue
            if channel.topic == self.choice.points_topic:
                return decoded.frame_id, statics
            statics.extend(decoded)
        return None, statics

    def _body_frame(self) -> str | None:
        """The rigid body a pose topic describes: the top of the sensor's static chain."""
        self.sensor_frame, statics = self._peek()
        if self.sensor_frame is None:
            return None
        buf = TransformBuffer()
        for tf in statics:
            buf.add(tf, static=True)
        return buf.static_root(self.sensor_frame)

    # ---- streaming ----

    def __iter__(self) -> Iterator[Frame]:
        self.stats = SourceStats()
        self._buf = TransformBuffer(self.max_gap_ns)
        self._pending: list[tuple[int, int, CloudMsg]] = []
        self._pending_stamps: set[int] = set()
        self._last_out: int | None = None
        self._max_in: int | None = None
        self._newest_pose: int | None = None
        seq = 0
        for _s, channel, msg in self.log.messages(self.choice.topics):
            seq += 1
            codec = self._codecs[channel.topic]
            try:
                decoded = codec.decode(msg.data)
            except (InputError, ValueError, TypeError) as e:
                self._malformed(channel.topic, e)
                continue
            self._handle(codec.kind, channel.topic, decoded, seq)
            if self._pending:
                yield from self._release(final=False)
            if seq % PRUNE_EVERY == 0:
                self._prune()
        yield from self._release(final=True)
        self._finish()

    def _handle(self, kind: str, topic: str, decoded, seq: int) -> None:
        """Route one decoded message: clouds to the look-ahead heap, poses to the buffer."""
        if kind == CLOUD:
            self._push(decoded, seq)
        elif kind == TF:
            static = self.choice.is_static(topic)
            for tf in decoded:
                self._add_pose(tf, static)
        else:  # a pose topic: the pose of the body carrying the sensor (or of child_frame_id)
            child = decoded.child or self._body or decoded.parent + "/pose"
            tf = StampedTransform(
                decoded.stamp_ns, decoded.parent, child, decoded.translation, decoded.rotation
            )
            self._add_pose(tf, False)

    def _malformed(self, topic: str, e: Exception) -> None:
        self.stats.malformed_messages += 1
        if self.stats.malformed_messages == 1:
            self.stats.warnings.append(f"first malformed message on {topic}: {e}")

    def _add_pose(self, tf: StampedTransform, static: bool) -> None:
        self.stats.pose_messages += 1
        self._buf.add(tf, static=static)
        if not static:
            s = tf.stamp_ns
            self._newest_pose = s if self._newest_pose is None else max(self._newest_pose, s)

    def _push(self, cloud: CloudMsg, seq: int) -> None:
        st = self.stats
        st.clouds += 1
        if self.sensor_frame is None:
            self.sensor_frame = cloud.frame_id
        stamp = cloud.stamp_ns
        if stamp in self._pending_stamps or stamp == self._last_out:
            st.duplicate_stamps += 1
            return
        if self._max_in is not None and stamp < self._max_in:
            st.out_of_order_stamps += 1
            if self._last_out is not None and stamp < self._last_out:
                st.dropped_late += 1
                return
        self._max_in = stamp if self._max_in is None else max(self._max_in, stamp)
        points = cloud.points
        # one reduction first: a sum is finite when every value is (overflow only costs the
        # exact check below), and it is ~3x cheaper than a full isfinite mask
        if (
            not np.isfinite(np.add.reduce(points, axis=None))
            and not (keep := np.isfinite(points).all(axis=1)).all()
        ):
            st.nonfinite_points += int(len(points) - keep.sum())
            st.nonfinite_clouds += 1
            points = points[keep]
        if len(points) == 0:
            st.empty_clouds += 1
            return
        heapq.heappush(self._pending, (stamp, seq, CloudMsg(stamp, cloud.frame_id, points)))
        self._pending_stamps.add(stamp)

    def _target(self, frame: str) -> str | None:
        """The fixed frame for a lookup, or None while the tree does not reach a world yet."""
        if self.fixed_frame is not None:
            return self.fixed_frame
        path = self._buf.path_to_root(frame)
        if len(path) == 1:  # not connected to anything yet
            return None
        # the world lies above a moving edge: a root reached through static edges only is the
        # vehicle itself, whose /tf or pose topic has not arrived yet
        if self._moving and not self._buf.has_dynamic_edge(path):
            return None
        return path[-1]

    def _release(self, final: bool) -> Iterator[Frame]:
        while self._pending:
            stamp, _, cloud = self._pending[0]
            target = self._target(cloud.frame_id)
            status = Status.WAIT
            if target is not None:
                status = self._buf.status(target, cloud.frame_id, stamp)
            if status is Status.WAIT and not final and len(self._pending) <= MAX_PENDING:
                return
            heapq.heappop(self._pending)
            self._pending_stamps.discard(stamp)
            self._last_out = stamp
            if status is not Status.READY:
                self.stats.skipped_no_pose += 1
                continue
            if self.fixed_frame is None:
                self.fixed_frame = target  # one world for the whole run
            T_world_sensor = self._buf.lookup(target, cloud.frame_id, stamp)
            self.stats.frames += 1
            yield Frame(stamp, T_world_sensor, cloud.points)

    def _prune(self) -> None:
        if self._pending:
            horizon = self._pending[0][0]
        elif self._last_out is not None:
            horizon = self._last_out
        elif self._newest_pose is not None:  # no cloud yet: keep a window for a late first one
            horizon = self._newest_pose - 10 * self.max_gap_ns
        else:
            return
        self._buf.prune(horizon)

    def _finish(self) -> None:
        st = self.stats
        if self.log.stop is not None:
            st.truncated = self.log.stop.describe()
        st.summarise()
        for w in st.warnings:
            log.warning("%s: %s", self.log.path.name, w)
        if st.frames == 0 and st.skipped_no_pose:
            raise InputError(
                f"{self.log.path.name}: none of {st.clouds} cloud(s) on {self.choice.points_topic} "
                f"could be posed: frame {self.sensor_frame!r} has no transform to "
                f"{self.fixed_frame or 'a fixed frame'} at the cloud stamps "
                f"(TF edges seen: {self._edge_listing()}); check --fixed-frame/--pose-topic"
            )

    def _edge_listing(self) -> str:
        return ", ".join(f"{p}->{c}" for p, c, _ in self._buf.edges()) or "none"


def open_frames(
    path: str | Path,
    *,
    points_topic: str | None = None,
    pose_topic: str | None = None,
    fixed_frame: str | None = None,
    max_pose_gap_s: float = 1.0,
) -> FrameSource:
    """Open an MCAP log as a stream of Frames (see FrameSource)."""
    return FrameSource(
        path,
        points_topic=points_topic,
        pose_topic=pose_topic,
        fixed_frame=fixed_frame,
        max_pose_gap_s=max_pose_gap_s,
    )
