"""What every log reader gives: messages, topic records, where a damaged file stopped, and the
`Log` Protocol. Apart from the readers (mcap_log, bag_log) so that they do not import each other."""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

Message = tuple[str, int, bytes | memoryview]  # (topic, log time ns, payload)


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

    offset: int | None  # None: a bag, whose reader does not say where
    size: int
    last_log_ns: int | None
    reason: str

    def describe(self) -> str:
        """One line: byte offset, file size and last intact log time."""
        t = "no message" if self.last_log_ns is None else f"log time {self.last_log_ns / 1e9:.3f} s"
        if self.offset is None:
            return f"bag damaged or truncated: reading stopped (last intact {t}; {self.reason})"
        return (
            f"MCAP damaged or truncated: stopped at byte {self.offset} of {self.size} "
            f"(last intact {t}; {self.reason})"
        )


class Log(Protocol):
    """What the frame source and `info` read: topics, span, damage and messages in log order."""

    path: Path
    size: int
    topics: dict[str, TopicInfo]
    start_ns: int | None
    end_ns: int | None
    stop: Stop | None
    bad_chunks: int  # chunks skipped in the last pass (damaged: CRC, compression)
    bad_chunk_reason: str | None

    @property
    def duration_s(self) -> float: ...

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[Message]: ...
