"""An opened MCAP file: its topics, time span and a message iterator that survives damage.

An intact file is read through its summary (indexed, log-time order). A file without a summary,
or whose end is cut off, is scanned linearly once at open; iteration then reads what is intact
and records where it stopped (`stop`) instead of raising. Every chunk's CRC is checked: a chunk
that fails it (or does not decompress) is skipped and counted in `bad_chunks`, never used.
`open_log` opens any log hfrecon reads (MCAP, ROS 2 bag folder, ROS 1 .bag) as a `Log`."""

from __future__ import annotations

import heapq
import logging
from collections.abc import Iterable, Iterator
from pathlib import Path

from hfrecon.errors import InputError
from hfrecon.io.log_types import Log, Message, Stop, TopicInfo

log = logging.getLogger(__name__)
MAGIC = b"\x89MCAP0\r\n"
ROS1_MAGIC = b"#ROSBAG V2.0"
LOGS = "an .mcap log, a ROS 2 bag folder (metadata.yaml) or a ROS 1 .bag"


def open_log(path: str | Path) -> Log:
    """Open an MCAP file, a ROS 2 bag folder or a ROS 1 bag; InputError for anything else."""
    path = Path(path)
    if path.is_dir() or path.name == "metadata.yaml":
        folder = path if path.is_dir() else path.parent
        if not (folder / "metadata.yaml").is_file():
            raise InputError(f"{path}: is a folder without metadata.yaml, not a log; pass {LOGS}")
        from hfrecon.io.bag_log import BagLog

        return BagLog(folder)
    if not path.exists():
        raise InputError(f"{path}: no such file; pass {LOGS}")
    if not path.is_file():
        raise InputError(f"{path}: not a regular file; pass {LOGS}")
    with open(path, "rb") as f:
        head = f.read(len(ROS1_MAGIC))
    if head.startswith(ROS1_MAGIC):
        from hfrecon.io.bag_log import BagLog

        return BagLog(path)
    return McapLog(path)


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
            raise InputError(f"{self.path}: no such file; pass {LOGS}")
        self.size = self.path.stat().st_size
        with open(self.path, "rb") as f:
            head = f.read(len(MAGIC))
        if head != MAGIC:
            raise InputError(
                f"{self.path}: not an MCAP file or ROS bag (bad magic bytes); pass {LOGS}"
            )
        self.bad_chunks = 0  # chunks skipped: CRC mismatch or undecodable
        self.bad_chunk_reason: str | None = None  # the first one's
        self._summary = None
        self.topics: dict[str, TopicInfo] = {}
        # topic -> (schema encoding, schema data) of its first channel: the definition the log
        # embeds (hfrecon.io.fls_schema reads it for FLS images)
        self.schema_data: dict[str, tuple[str, bytes]] = {}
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
        self._summary = summary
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
            self._keep_schema(ch.topic, schema)
        if stats.message_count:
            self.start_ns, self.end_ns = stats.message_start_time, stats.message_end_time
        return True

    def _keep_schema(self, topic: str, schema) -> None:
        if schema is not None and topic not in self.schema_data:
            self.schema_data[topic] = (schema.encoding, bytes(schema.data))

    def _scan(self) -> None:
        for _schema, channel, msg in self._records(None):
            info = self.topics.get(channel.topic)
            if info is None:
                info = self.topics[channel.topic] = TopicInfo(
                    channel.topic,
                    _schema.name if _schema else "",
                    _schema.encoding if _schema else "",
                    channel.message_encoding,
                    0,
                )
            info.count = (info.count or 0) + 1
            self._keep_schema(channel.topic, _schema)
            t = msg.log_time
            info.first_ns = t if info.first_ns is None else min(info.first_ns, t)
            info.last_ns = t if info.last_ns is None else max(info.last_ns, t)
            self.start_ns = t if self.start_ns is None else min(self.start_ns, t)
            self.end_ns = t if self.end_ns is None else max(self.end_ns, t)

    # ---- reading ----

    def _bad_chunk(self, offset: int, e: Exception) -> None:
        self.bad_chunks += 1
        if self.bad_chunk_reason is None:
            self.bad_chunk_reason = f"chunk at byte {offset}: {_damage(e)}"

    def _records(self, topics: list[str] | None) -> Iterator:
        """(schema, channel, message) in file order, read linearly; chunks CRC-checked."""
        from mcap.records import Channel, Chunk, Schema
        from mcap.records import Message as McapMessage
        from mcap.stream_reader import StreamReader, breakup_chunk

        schemas: dict[int, Schema] = {}
        channels: dict[int, Channel] = {}
        last = None
        self.bad_chunks, self.bad_chunk_reason = 0, None  # counted once per pass
        with open(self.path, "rb") as f:
            records = StreamReader(f, emit_chunks=True).records
            while True:
                good = f.tell()
                try:
                    rec = next(records)
                except StopIteration:
                    return
                except Exception as e:  # damage: keep what was read, say where it stopped
                    self.stop = Stop(good, self.size, last, _damage(e))
                    return
                inner = [rec]
                if isinstance(rec, Chunk):
                    try:
                        inner = breakup_chunk(rec, validate_crc=True)
                    except Exception as e:  # a CRC mismatch or a chunk that does not inflate
                        self._bad_chunk(good, e)
                        continue
                for r in inner:
                    if isinstance(r, Schema):
                        schemas[r.id] = r
                    elif isinstance(r, Channel):
                        channels[r.id] = r
                    elif isinstance(r, McapMessage) and (ch := channels.get(r.channel_id)):
                        if topics is None or ch.topic in topics:
                            last = r.log_time
                            yield schemas.get(ch.schema_id), ch, r

    def _indexed(self, topics: list[str] | None) -> Iterator[Message]:
        """Messages in log-time order through the chunk index (ties: file position, as mcap's
        own reader orders them); a chunk that fails its CRC is skipped, the others are read."""
        from mcap.data_stream import ReadDataStream
        from mcap.records import Chunk
        from mcap.records import Message as McapMessage
        from mcap.stream_reader import breakup_chunk

        summary = self._summary
        assert summary is not None  # indexed: _read_summary kept it
        names = {cid: ch.topic for cid, ch in summary.channels.items()}
        wanted = set(names) if topics is None else {c for c, t in names.items() if t in topics}
        heap: list[tuple] = []
        for ci in summary.chunk_indexes:
            offsets = ci.message_index_offsets
            if not offsets or wanted.intersection(offsets):
                heap.append((ci.message_start_time, ci.chunk_start_offset, -1, ci))
        heapq.heapify(heap)
        with open(self.path, "rb") as f:
            while heap:
                t, offset, i, item = heapq.heappop(heap)
                if i >= 0:
                    yield item
                    continue
                try:
                    f.seek(offset + 1 + 8)  # past the chunk record's opcode and length
                    records = breakup_chunk(Chunk.read(ReadDataStream(f)), validate_crc=True)
                except Exception as e:  # CRC mismatch, bad compression, cut-off record
                    self._bad_chunk(offset, e)
                    continue
                for k, r in enumerate(records):
                    if isinstance(r, McapMessage) and r.channel_id in wanted:
                        msg = (names[r.channel_id], r.log_time, r.data)
                        heapq.heappush(heap, (r.log_time, offset, k, msg))

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[Message]:
        """(topic, log time ns, payload) of the given topics; log-time order when indexed."""
        topics = None if topics is None else list(topics)
        if self.indexed:
            self.bad_chunks, self.bad_chunk_reason = 0, None  # counted once per pass
            yield from self._indexed(topics)
            return
        for _schema, channel, msg in self._records(topics):
            yield channel.topic, msg.log_time, msg.data

    @property
    def duration_s(self) -> float:
        """Log-time span in seconds."""
        if self.start_ns is None or self.end_ns is None:
            return 0.0
        return (self.end_ns - self.start_ns) / 1e9
