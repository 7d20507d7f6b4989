"""Atomic output files: every file is written under `<name>.partial` in its final folder and
renamed over the final name only when complete, so a crash or SIGKILL can leave `*.partial`
files behind but never a half-written file under a final name. Streams that stay open for a
whole run (.rrd, .mcap) are registered here so an interrupt (SIGINT/SIGTERM) removes them."""

from __future__ import annotations

import contextlib
import io
import json
import os
import signal
import threading
import zipfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from hfrecon.errors import OutputError

PARTIAL_SUFFIX = ".partial"

_open_partials: set[Path] = set()
_lock = threading.Lock()


def partial_path(path: Path) -> Path:
    """Where a file is written before it is complete: `<path>.partial` in the same folder."""
    path = Path(path)
    return path.with_name(path.name + PARTIAL_SUFFIX)


def begin_partial(path: Path) -> Path:
    """Register a streamed output; returns its `.partial` path (removed on interrupt)."""
    tmp = partial_path(path)
    with _lock:
        _open_partials.add(tmp)
    return tmp


def commit_partial(path: Path) -> None:
    """Rename the complete `<path>.partial` over `path` (atomic on one file system)."""
    tmp = partial_path(path)
    try:
        os.replace(tmp, path)
    except OSError as e:
        raise OutputError(f"{path}: cannot finish writing ({e.strerror})") from None
    finally:
        with _lock:
            _open_partials.discard(tmp)


def discard_partial(path: Path) -> None:
    """Remove `<path>.partial` if it exists and forget it."""
    tmp = partial_path(path)
    with _lock:
        _open_partials.discard(tmp)
    with contextlib.suppress(FileNotFoundError):
        tmp.unlink()


def discard_all_partials() -> None:
    """Remove every registered partial file (what an interrupt does)."""
    with _lock:
        paths = list(_open_partials)
        _open_partials.clear()
    for tmp in paths:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()


def write_bytes(path: Path, data: bytes) -> None:
    """Write `data` to `path` atomically (temp file in the same folder, fsync, os.replace)."""
    path = Path(path)
    tmp = begin_partial(path)
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
    except OSError as e:
        discard_partial(path)
        raise OutputError(f"{path}: cannot write ({e.strerror})") from None
    commit_partial(path)


def write_text(path: Path, text: str) -> None:
    """Write UTF-8 text atomically."""
    write_bytes(path, text.encode("utf-8"))


def write_json(path: Path, obj: Any) -> None:
    """Write `obj` as indented JSON atomically."""
    write_text(path, json.dumps(obj, indent=2, sort_keys=False, default=_json_default) + "\n")


def write_npz(path: Path, arrays: dict[str, np.ndarray], compresslevel: int = 1) -> None:
    """Write a deflated .npz atomically (built in memory, then one write). Level 1: survey
    grids are mostly 0.5 and compress ~10x at a third of the default level's time."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED, compresslevel=compresslevel) as zf:
        for name, value in arrays.items():
            with zf.open(f"{name}.npy", "w", force_zip64=True) as f:
                np.lib.format.write_array(f, np.asanyarray(value), allow_pickle=False)
    write_bytes(path, buf.getvalue())


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


class Terminated(KeyboardInterrupt):
    """Raised in the main thread on SIGTERM, so it unwinds like Ctrl-C."""


@contextlib.contextmanager
def interrupts_remove_partials() -> Iterator[None]:
    """While active, SIGTERM unwinds like SIGINT, and any interrupt removes the partial files."""

    def _on_term(signum, frame):
        raise Terminated()

    previous = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGTERM, _on_term)
    try:
        yield
    except BaseException:
        discard_all_partials()
        raise
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
