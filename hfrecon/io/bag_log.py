"""ROS bags as a `Log` (see mcap_log): a ROS 2 bag folder (metadata.yaml + .mcap or .db3 files)
or a ROS 1 .bag file, read with rosbags' readers.

ROS 2 payloads are CDR and go to the same decoders as an MCAP log's; ROS 1 payloads carry the
"ros1" encoding, whose codecs deserialise them with rosbags. Damage met while reading is recorded
in `stop` (what was read is kept), as for MCAP."""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Iterable, Iterator
from pathlib import Path

from hfrecon.errors import InputError
from hfrecon.io.log_types import Message, Stop, TopicInfo

log = logging.getLogger(__name__)


def _why(e: Exception) -> str:
    return " ".join(f"{type(e).__name__}: {e}".split())[:200]


class BagLog:
    """A ROS 2 bag folder or a ROS 1 .bag; `topics`, `start_ns`, `end_ns` are known at open."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.ros1 = not self.path.is_dir()
        files = [self.path] if self.ros1 else [p for p in self.path.iterdir() if p.is_file()]
        self.size = sum(p.stat().st_size for p in files)
        self.stop: Stop | None = None
        self.bad_chunks = 0  # rosbags does not expose chunk checks; kept for the Log protocol
        self.bad_chunk_reason: str | None = None
        encoding = "ros1" if self.ros1 else "cdr"
        with self._open() as reader:
            self.topics = {}
            for c in reader.connections:
                info = self.topics.get(c.topic)
                if info is None:
                    schema_encoding = "ros1msg" if self.ros1 else "ros2msg"
                    info = TopicInfo(c.topic, c.msgtype, schema_encoding, encoding, 0)
                    self.topics[c.topic] = info
                info.count = (info.count or 0) + c.msgcount
            count = reader.message_count
            # rosbags' end_time lies one nanosecond after the last message
            self.start_ns = reader.start_time if count else None
            self.end_ns = reader.end_time - 1 if count else None
        if not self.topics or self.start_ns is None:
            raise InputError(f"{self.path}: bag holds no messages")

    @contextlib.contextmanager
    def _open(self):
        """An opened rosbags reader; its errors at open become one-line InputErrors."""
        if self.ros1:
            from rosbags.rosbag1 import Reader
        else:
            from rosbags.rosbag2 import Reader
        kind = "ROS 1 bag" if self.ros1 else "ROS 2 bag folder"
        try:
            reader = Reader(self.path)
            reader.open()
        except Exception as e:  # rosbags raises its ReaderError, OSError, yaml and key errors
            raise InputError(f"{self.path}: cannot read this {kind}: {_why(e)}") from None
        try:
            yield reader
        finally:
            reader.close()

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[Message]:
        """(topic, log time ns, payload) of the given topics in log-time order."""
        wanted = None if topics is None else set(topics)
        last = None
        with self._open() as reader:
            conns = [c for c in reader.connections if wanted is None or c.topic in wanted]
            it = reader.messages(connections=conns)
            while True:
                try:
                    conn, stamp, data = next(it)
                except StopIteration:
                    return
                except Exception as e:  # damage: keep what was read, say where it stopped
                    self.stop = Stop(None, self.size, last, _why(e))
                    return
                last = stamp
                yield conn.topic, stamp, data

    @property
    def duration_s(self) -> float:
        """Log-time span in seconds."""
        if self.start_ns is None or self.end_ns is None:
            return 0.0
        return (self.end_ns - self.start_ns) / 1e9
