"""The frame source: a log -> `Frame(stamp_ns, T_world_sensor, points)` in stamp order.

A log is an MCAP file, a ROS 2 bag folder or a ROS 1 .bag (`open_log`); all are read the same.

Streaming: messages are read in log-time order; TF and pose messages fill a bounded transform
buffer, clouds wait in a small look-ahead heap until the poses that bracket their stamp have
arrived, then leave in stamp order. Per-message problems (empty clouds, non-finite points,
duplicate or out-of-order stamps, clouds outside the pose history, malformed messages,
non-finite poses, damaged chunks, clouds thinned to `max_points`) are counted in `stats` and
summarised in `stats.warnings`; problems with the log as a whole (a TF cycle included) raise
InputError."""

from __future__ import annotations

import heapq
import logging
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hfrecon.errors import InputError
from hfrecon.io.fls_frontend import frame_of, front_end_for
from hfrecon.io.fls_schema import topic_codec
from hfrecon.io.mcap_log import open_log
from hfrecon.io.messages import CLOUD, IMAGE, TF, Codec
from hfrecon.io.pointcloud2 import CloudMsg, with_points
from hfrecon.io.sources import SourceChoice, choose_sources
from hfrecon.io.tf import MAX_ABS_COORD, StampedTransform, Status, TfCycleError, TransformBuffer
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
    nonfinite_points: int = 0  # points dropped for NaN/inf (or beyond MAX_ABS_COORD) coordinates
    nonfinite_clouds: int = 0
    nonfinite_poses: int = 0  # TF/pose samples refused: NaN/inf, absurd, zero-norm quaternion
    thinned_clouds: int = 0  # clouds over max_points, thinned evenly to it
    thinned_points: int = 0  # points those clouds lost
    bad_chunks: int = 0  # MCAP chunks skipped: CRC mismatch or undecodable
    duplicate_stamps: int = 0  # clouds dropped: same stamp as an earlier cloud
    out_of_order_stamps: int = 0  # clouds that arrived after a later-stamped one
    dropped_late: int = 0  # out-of-order clouds that came too late to be put back in order
    malformed_messages: int = 0
    truncated: str | None = None  # where a damaged file stopped
    warnings: list[str] = field(default_factory=list)
    bad_chunk_reason: str | None = None
    first_bad_pose: str | None = None
    first_malformed: str | None = None
    fixed_frame: str | None = None  # the world the frames are posed in (as `info` shows it)

    def summarise(self) -> None:
        """Turn the counts into one warning line each (again on every call: a run cut short by
        max_frames calls it itself)."""
        w = [self.first_malformed] if self.first_malformed else []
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
        if self.nonfinite_poses:
            w.append(
                f"{self.nonfinite_poses} pose sample(s) with NaN/inf or absurd (> 1e9 m) values or "
                f"a zero quaternion dropped (first: {self.first_bad_pose})"
            )
        if self.thinned_clouds:
            w.append(
                f"{self.thinned_clouds} cloud(s) over input.max_points thinned evenly "
                f"({self.thinned_points} point(s) left out)"
            )
        if self.bad_chunks:
            w.append(
                f"{self.bad_chunks} damaged MCAP chunk(s) skipped (first: {self.bad_chunk_reason})"
            )
        if self.truncated:
            w.append(self.truncated)
        self.warnings = w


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
        max_points: int | None = None,
        sonar=None,
    ):
        self.log = open_log(path)
        self.choice: SourceChoice = choose_sources(self.log.topics, points_topic, pose_topic)
        self.fixed_frame = fixed_frame  # None: the root of the TF tree, fixed at the first frame
        self.max_gap_ns = int(max_pose_gap_s * 1e9)
        self.max_points = max_points  # None: no cap
        self.stats = SourceStats()
        self._codecs: dict[str, Codec] = {}
        for t in self.choice.topics:  # choose_sources picked each by its codec: none is None
            codec, _ = topic_codec(self.log, t)  # an image topic: by the definition it embeds
            assert codec is not None
            self._codecs[t] = codec
        self.sensor_frame: str | None = None  # the first cloud's frame
        self._body = self._body_frame() if self.choice.pose_mode == "topic" else None
        self._moving = self.choice.moving
        self._fls = front_end_for(self._codecs[self.choice.points_topic], sonar)

    @classmethod
    def from_config(cls, path: str | Path, cfg, sonar=None) -> FrameSource:
        """Build from the `input` section of the pipeline config (and its `sonar` section, for
        FLS image topics; None: its defaults)."""
        return cls(
            path,
            points_topic=cfg.points_topic,
            pose_topic=cfg.pose_topic,
            fixed_frame=cfg.fixed_frame,
            max_pose_gap_s=cfg.max_pose_gap_s,
            max_points=cfg.max_points,
            sonar=sonar,
        )

    @property
    def start_ns(self) -> int:
        """First log time of the file."""
        assert self.log.start_ns is not None  # open_log refuses a log without messages
        return self.log.start_ns

    @property
    def end_ns(self) -> int:
        """Last log time of the file."""
        assert self.log.end_ns is not None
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
        for topic, _t, data in self.log.messages(topics):
            try:
                decoded = self._codecs[topic].decode(data)
            except (InputError, ValueError):
                continue
            if topic == self.choice.points_topic:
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
            try:
                buf.add(tf, static=True)
            except TfCycleError:
                break  # the stream raises it, with where it was found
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
        for topic, _t, data in self.log.messages(self.choice.topics):
            seq += 1
            codec = self._codecs[topic]
            try:
                decoded = codec.decode(data)
            except (InputError, ValueError, TypeError) as e:
                self._malformed(topic, e)
                continue
            self._handle(codec.kind, topic, decoded, seq)
            if self.log.bad_chunks != self.stats.bad_chunks:  # current when a run stops early
                self.stats.bad_chunks = self.log.bad_chunks
                self.stats.bad_chunk_reason = self.log.bad_chunk_reason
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
        elif kind == IMAGE:  # an FLS ping: its returns' elevation arcs, as a weighted cloud
            assert self._fls is not None
            self._push(self._fls.arcs(decoded), seq)
        elif kind == TF:
            static = self.choice.is_static(topic)
            for tf in decoded:
                self._add_pose(tf, static, topic)
        else:  # a pose topic: the pose of the body carrying the sensor (or of child_frame_id)
            child = decoded.child or self._body or decoded.parent + "/pose"
            tf = StampedTransform(
                decoded.stamp_ns, decoded.parent, child, decoded.translation, decoded.rotation
            )
            self._add_pose(tf, False, topic)

    def _malformed(self, topic: str, e: Exception) -> None:
        self.stats.malformed_messages += 1
        if self.stats.malformed_messages == 1:
            self.stats.first_malformed = f"first malformed message on {topic}: {e}"

    def _add_pose(self, tf: StampedTransform, static: bool, topic: str) -> None:
        st = self.stats
        st.pose_messages += 1
        try:
            ok = self._buf.add(tf, static=static)
        except TfCycleError as e:
            why = (
                f" (edge {tf.parent} -> {tf.child} on {topic} at {tf.stamp_ns / 1e9:.3f} s); a "
                "frame tree cannot hold a cycle and which edge is wrong cannot be told from the log"
            )
            raise TfCycleError(e.cycle, f"{self.log.path.name}: ", why) from None
        if not ok:
            st.nonfinite_poses += 1
            if st.first_bad_pose is None:
                st.first_bad_pose = f"{tf.parent} -> {tf.child or '(pose)'} on {topic}"
            return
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
        points = _usable(cloud.points, st)
        keep = None
        if len(points) == 0 and getattr(cloud, "free", None) is None:  # free rays: FLS, kept
            st.empty_clouds += 1
            return
        if self.max_points is not None and len(points) > self.max_points:
            # evenly spaced, in the cloud's own order: beams and ranges keep their pattern
            keep = (np.arange(self.max_points) * len(points)) // self.max_points
            st.thinned_clouds += 1
            st.thinned_points += len(points) - self.max_points
            points = points[keep]
        heapq.heappush(self._pending, (stamp, seq, with_points(cloud, points, keep)))
        self._pending_stamps.add(stamp)

    def _target(self, frame: str) -> str | None:
        """The fixed frame for a lookup, or None while the tree does not reach a world yet."""
        if self.fixed_frame is not None:
            return self.fixed_frame
        return self._buf.world_frame(frame, self._moving)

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
            if status is not Status.READY or target is None:
                self.stats.skipped_no_pose += 1
                continue
            if self.fixed_frame is None:
                self.fixed_frame = target  # one world for the whole run
            self.stats.fixed_frame = target
            T_world_sensor = self._buf.lookup(target, cloud.frame_id, stamp)
            self.stats.frames += 1
            yield frame_of(stamp, T_world_sensor, cloud)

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
        st.bad_chunks, st.bad_chunk_reason = self.log.bad_chunks, self.log.bad_chunk_reason
        st.summarise()
        for w in st.warnings:
            log.warning("%s: %s", self.log.path.name, w)
        if st.frames == 0 and st.skipped_no_pose:
            raise InputError(
                f"{self.log.path.name}: none of {st.clouds} cloud(s) on {self.choice.points_topic} "
                f"could be posed: frame {self.sensor_frame!r} has no transform to "
                f"{self.fixed_frame or 'a fixed frame'} at the cloud stamps "
                f"(TF edges seen: {self._edge_listing()}){self._bad_pose_note()}; "
                "check --fixed-frame/--pose-topic"
            )
        if st.frames == 0:
            why = "; ".join(st.warnings) or "no cloud message could be read"
            raise InputError(
                f"{self.log.path.name}: no usable cloud on {self.choice.points_topic} "
                f"({st.clouds} read: {why})"
            )

    def _bad_pose_note(self) -> str:
        n = self.stats.nonfinite_poses
        return f"; {n} pose sample(s) were NaN/inf, absurd or had a zero quaternion" if n else ""

    def _edge_listing(self) -> str:
        return ", ".join(f"{p}->{c}" for p, c, _ in self._buf.edges()) or "none"


def _usable(points: np.ndarray, st: SourceStats) -> np.ndarray:
    """The points with finite coordinates within MAX_ABS_COORD; the others counted."""
    with np.errstate(all="ignore"):  # NaN, inf and overflow are what this looks for
        # two reductions first: min and max within the bounds say every value is finite and
        # sane (NaN fails the comparison); ~5x cheaper than a mask. (np.dot would be one pass,
        # but BLAS threads stall on a busy machine: 10x slower in scripts/bench_reader.py)
        if len(points) == 0 or (points.min() >= -MAX_ABS_COORD and points.max() <= MAX_ABS_COORD):
            return points
        keep = (np.abs(points) <= MAX_ABS_COORD).all(axis=1)  # NaN compares False: dropped
    if keep.all():
        return points
    st.nonfinite_points += int(len(points) - keep.sum())
    st.nonfinite_clouds += 1
    return points[keep]


def open_frames(
    path: str | Path,
    *,
    points_topic: str | None = None,
    pose_topic: str | None = None,
    fixed_frame: str | None = None,
    max_pose_gap_s: float = 1.0,
    max_points: int | None = None,
) -> FrameSource:
    """Open a log (MCAP, ROS 2 bag folder, ROS 1 .bag) as a stream of Frames (see FrameSource)."""
    return FrameSource(
        path,
        points_topic=points_topic,
        pose_topic=pose_topic,
        fixed_frame=fixed_frame,
        max_pose_gap_s=max_pose_gap_s,
        max_points=max_points,
    )
