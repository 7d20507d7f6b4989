"""An opened MCAP file: its topics, time span and a message iterator that survives damage.

An intact file is read through its summary (indexed, log-time order). A file without a summary,
or whose end is cut off, is scanned linearly once at open; iteration then reads what is intact
and records where it stopped (`stopped_at`) instead of raising."""

from __future__ import annotations

import logging
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

from hfrecon.errors import InputError

log = logging.getLogger(__name__)
MAGIC = b"\x89MCAP0\r\n"


@dataclass
class TopicInfo:
    """One topic: schema name and encodings, message count and log-time span (ns)."""

    topic: str
    schema: str
    schema_encoding: str
    message_encoding: str
    count: int | None = None
    first_ns: int | None = None
    last_ns: int | None = None


@dataclass(frozen=True)
class Stop:
    """Where a damaged file stopped being readable."""

    offset: int
    size: int
    last_log_ns: int | None
    reason: str

    def describe(self) -> str:
        """One line: byte offset, file size and last intact log time."""
        t = "no message" if self.last_log_ns is None else f"log time {self.last_log_ns / 1e9:.3f} s"
        return (
            f"MCAP damaged or truncated: stopped at byte {self.offset} of {self.size} "
            f"(last intact {t}; {self.reason})"
        )


def _damage(e: Exception) -> str:
    import struct

    from mcap.exceptions import EndOfFile

    if isinstance(e, (EndOfFile, struct.error)):
        return "the file ends inside a record"
    return f"{type(e).__name__}: {e}"[:120]


class McapLog:
    """An MCAP file opened for reading; `topics`, `start_ns`, `end_ns` are known at open."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        if not self.path.is_file():
            raise InputError(f"{self.path}: no such file; pass an .mcap log")
        self.size = self.path.stat().st_size
        with open(self.path, "rb") as f:
            head = f.read(len(MAGIC))
        if head != MAGIC:
            raise InputError(f"{self.path}: not an MCAP file (bad magic bytes); pass an .mcap log")
        self.topics: dict[str, TopicInfo] = {}
        self.start_ns: int | None = None
        self.end_ns: int | None = None
        self.stop: Stop | None = None  # set when the file is damaged
        self.indexed = self._read_summary()
        if not self.indexed:
            self._scan()
        if not self.topics or self.start_ns is None:
            why = f": {self.stop.describe()}" if self.stop else ""
            raise InputError(f"{self.path}: MCAP file holds no readable messages{why}")

    # ---- opening ----

    def _read_summary(self) -> bool:
        from mcap.reader import SeekingReader

        try:
            with open(self.path, "rb") as f:
                summary = SeekingReader(f).get_summary()
        except Exception as e:  # a cut-off end shows up as any of mcap's record errors
            log.debug("no usable summary in %s: %s", self.path, e)
            return False
        if summary is None or not summary.chunk_indexes or summary.statistics is None:
            return False
        stats = summary.statistics
        for cid, ch in summary.channels.items():
            schema = summary.schemas.get(ch.schema_id)
            info = self.topics.setdefault(
                ch.topic,
                TopicInfo(
                    ch.topic,
                    schema.name if schema else "",
                    schema.encoding if schema else "",
                    ch.message_encoding,
                    0,
                ),
            )
            info.count = (info.count or 0) + stats.channel_message_counts.get(cid, 0)
        if stats.message_count:
            self.start_ns, self.end_ns = stats.message_start_time, stats.message_end_time
        return True

    def _scan(self) -> None:
        for _schema, channel, msg in self._linear(None):
            info = self.topics.get(channel.topic)
            if info is None:
                info = self.topics[channel.topic] = TopicInfo(
                    channel.topic,
                    _schema.name if _schema else "",
                    _schema.encoding if _schema else "",
                    channel.message_encoding,
                    0,
                )
            info.count += 1
            t = msg.log_time
            info.first_ns = t if info.first_ns is None else min(info.first_ns, t)
            info.last_ns = t if info.last_ns is None else max(info.last_ns, t)
            self.start_ns = t if self.start_ns is None else min(self.start_ns, t)
            self.end_ns = t if self.end_ns is None else max(self.end_ns, t)

    # ---- reading ----

    def _linear(self, topics: list[str] | None) -> Iterator:
        from mcap.reader import NonSeekingReader

        last = None
        with open(self.path, "rb") as f:
            it = NonSeekingReader(f).iter_messages(topics=topics, log_time_order=False)
            while True:
                good = f.tell()
                try:
                    item = next(it)
                except StopIteration:
                    return
                except Exception as e:  # damage: keep what was read, say where it stopped
                    self.stop = Stop(good, self.size, last, _damage(e))
                    return
                last = item[2].log_time
                yield item

    def messages(self, topics: Iterable[str] | None = None) -> Iterator:
        """(schema, channel, message) of the given topics; log-time order when indexed."""
        topics = None if topics is None else list(topics)
        if not self.indexed:
            yield from self._linear(topics)
            return
        from mcap.reader import SeekingReader

        last = None
        with open(self.path, "rb") as f:
            it = SeekingReader(f).iter_messages(topics=topics, log_time_order=True)
            while True:
                try:
                    item = next(it)
                except StopIteration:
                    return
                except Exception as e:  # a damaged chunk in an indexed file
                    self.stop = Stop(f.tell(), self.size, last, _damage(e))
                    return
                last = item[2].log_time
                yield item

    @property
    def duration_s(self) -> float:
        """Log-time span in seconds."""
        if self.start_ns is None or self.end_ns is None:
            return 0.0
        return (self.end_ns - self.start_ns) / 1e9
