"""Atomic output files, the one place hfrecon writes a file.

Every file is written under `<name>.partial` in its final folder (the one temp-name pattern),
fsynced, renamed over the final name with os.replace and the folder fsynced, so a crash or
SIGKILL can leave a `*.partial` file behind but never a half-written file under a final name.
On an error or an interrupt (SIGINT, SIGTERM, SIGHUP) the partial file is removed: while an
atomic write or `interrupts_remove_partials()` is active, SIGTERM and SIGHUP (whose default
action would kill the process without any cleanup) unwind like Ctrl-C instead.

Ways to write:
- `write_bytes` / `write_text` / `write_json` / `write_npz` / `write_torch`: a whole file at once.
- `write_partial` (each file, any thread) then `commit_written` (all of them, one folder fsync):
  several whole files finished together (the run's grid files).
- `atomic_open(path)`: a binary file object for writers that take one (np.save, torch.save,
  savefig); `atomic_path(path)`: the partial path itself for writers that take a file name.
- `begin_partial` / `commit_partial` / `discard_partial`: streams that stay open across calls
  (.rrd, .mcap); the caller holds `interrupts_remove_partials()` around them.

One writer per final path at a time: two processes writing the same file share its partial name.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import signal
import threading
import zipfile
import zlib
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

import numpy as np

from hfrecon.errors import OutputError

PARTIAL_SUFFIX = ".partial"
# signals whose default action ends the process without unwinding; SIGHUP is absent on Windows
UNWOUND_SIGNALS = tuple(
    getattr(signal, name) for name in ("SIGTERM", "SIGHUP") if hasattr(signal, name)
)

_open_partials: set[Path] = set()
_lock = threading.Lock()
_holds = 0
_previous: dict[int, Any] = {}


class Terminated(KeyboardInterrupt):
    """Raised in the main thread on SIGTERM or SIGHUP, so it unwinds like Ctrl-C."""

    def __init__(self, signum: int = signal.SIGTERM):
        super().__init__(signum)
        self.signum = int(signum)


def _raise_terminated(signum, frame):
    raise Terminated(signum)


def _hold_signals() -> None:
    """First hold: SIGTERM/SIGHUP left at their default raise Terminated instead (main thread)."""
    global _holds
    if threading.current_thread() is not threading.main_thread():
        return  # signals are delivered to the main thread; only it can install handlers
    with _lock:
        _holds += 1
        if _holds > 1:
            return
        for sig in UNWOUND_SIGNALS:
            # an ignored signal or an application's own handler is left as it is
            if signal.getsignal(sig) is signal.SIG_DFL:
                _previous[sig] = signal.signal(sig, _raise_terminated)


def _release_signals() -> None:
    """Last release: the handlers replaced by `_hold_signals` come back."""
    global _holds
    if threading.current_thread() is not threading.main_thread():
        return
    with _lock:
        _holds -= 1
        if _holds > 0:
            return
        for sig, handler in _previous.items():
            signal.signal(sig, handler)
        _previous.clear()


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


def _fsync_file(path: Path) -> None:
    # fsync acts on the file, not the descriptor: this flushes what any writer wrote to it
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def fsync_quietly(path: Path) -> None:
    """fsync a folder (a rename in it durable) or a file (what any writer wrote to it so far);
    nothing where it cannot be opened or the file system cannot fsync it."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def commit_partial(path: Path) -> None:
    """fsync the complete `<path>.partial`, rename it over `path`, fsync the folder."""
    path = Path(path)
    tmp = partial_path(path)
    try:
        _fsync_file(tmp)
        os.replace(tmp, path)
    except OSError as e:
        discard_partial(path)
        raise OutputError(f"{path}: cannot finish writing ({e.strerror})") from None
    finally:
        with _lock:
            _open_partials.discard(tmp)
    fsync_quietly(path.parent)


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


@contextlib.contextmanager
def interrupts_remove_partials() -> Iterator[None]:
    """While active, SIGTERM and SIGHUP unwind like SIGINT, and any exception or interrupt
    removes every registered partial file. Nests (the outermost one restores the handlers)."""
    _hold_signals()
    try:
        yield
    except BaseException:
        discard_all_partials()
        raise
    finally:
        _release_signals()


@contextlib.contextmanager
def atomic_path(path: Path) -> Iterator[Path]:
    """Yield the partial path to write `path` under; on success it is fsynced and renamed over
    `path`, on an error or interrupt it is removed and `path` is left as it was. An OSError in
    the body (a full disk, a missing folder) becomes an OutputError naming `path`."""
    path = Path(path)
    _hold_signals()
    try:
        tmp = begin_partial(path)
        try:
            yield tmp
            if not tmp.is_file():
                raise OutputError(f"{path}: the writer produced no file")
            commit_partial(path)
        except BaseException as e:
            discard_partial(path)
            if isinstance(e, OSError):
                raise OutputError(f"{path}: cannot write ({e.strerror or e})") from None
            raise
    finally:
        _release_signals()


@contextlib.contextmanager
def atomic_open(path: Path) -> Iterator[IO[bytes]]:
    """A binary file object writing `path` atomically (see `atomic_path`)."""
    with atomic_path(path) as tmp:
        try:
            f = open(tmp, "wb")  # noqa: SIM115 (closed below, before the rename)
        except OSError as e:
            raise OutputError(f"{path}: cannot write ({e.strerror})") from None
        with f:
            yield f


def write_bytes(path: Path, data: bytes) -> None:
    """Write `data` to `path` atomically (temp file in the same folder, fsync, os.replace)."""
    with atomic_open(path) as f:
        f.write(data)


def write_partial(path: Path, data: bytes, *, keep: int = 0) -> None:
    """Write `data` to `path`'s registered `.partial` file and fsync it, leaving `path` as it is
    until `commit_written` (several files finished together: one folder fsync). Any thread may
    call it; on an error the partial file is removed and an OSError becomes an OutputError.
    `keep` > 0: the partial's first `keep` bytes are `data`'s already (written before): only
    the rest is written after them."""
    path = Path(path)
    tmp = begin_partial(path)
    try:
        with open(tmp, "r+b" if keep else "wb") as f:
            f.seek(keep)
            f.write(memoryview(data)[keep:])
            f.truncate()
            f.flush()
            os.fsync(f.fileno())
    except BaseException as e:
        discard_partial(path)
        if isinstance(e, OSError):
            raise OutputError(f"{path}: cannot write ({e.strerror or e})") from None
        raise


def commit_written(paths: list[Path]) -> None:
    """Rename each path's complete, fsynced `.partial` (from `write_partial`) over it, then
    fsync each folder once. If a rename fails, the partials not yet renamed are removed."""
    paths = [Path(p) for p in paths]
    for i, path in enumerate(paths):
        tmp = partial_path(path)
        try:
            os.replace(tmp, path)
        except OSError as e:
            for rest in paths[i:]:
                discard_partial(rest)
            raise OutputError(f"{path}: cannot finish writing ({e.strerror})") from None
        with _lock:
            _open_partials.discard(tmp)
    for folder in dict.fromkeys(p.parent for p in paths):
        fsync_quietly(folder)


def write_text(path: Path, text: str) -> None:
    """Write UTF-8 text atomically."""
    write_bytes(path, text.encode("utf-8"))


def write_json(path: Path, obj: Any) -> None:
    """Write `obj` as indented JSON atomically."""
    write_text(path, json.dumps(obj, indent=2, sort_keys=False, default=json_default) + "\n")


def write_npz(path: Path, arrays: dict[str, np.ndarray], compresslevel: int = 1) -> None:
    """Write a deflated .npz atomically (built in memory, then one write). Level 1: survey
    grids are mostly 0.5 and compress ~10x at a third of the default level's time. The members
    are deflated on parallel threads (zlib releases the GIL): the bytes are those of one
    `zipfile` pass (same container, the same deflate streams; `tests/test_atomic.py`)."""
    write_bytes(path, npz_bytes(arrays, compresslevel))


def npz_bytes(
    arrays: dict[str, np.ndarray], compresslevel: int = 1, deflated: dict[str, bytes] | None = None
) -> bytes:
    """The .npz file of `arrays` (`np.load` reads it), deflated at `compresslevel`; `deflated`:
    members deflated already (`npy_deflated` of that same array at that level), by name."""
    members = [(f"{name}.npy", _npy_parts(np.asanyarray(value))) for name, value in arrays.items()]
    known = deflated or {}
    todo = [parts for (_, parts), key in zip(members, arrays, strict=True) if key not in known]
    done = iter(_deflate_all(todo, compresslevel))
    streams = [known[key] if key in known else next(done) for key in arrays]
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED, compresslevel=compresslevel) as zf:
        for (name, parts), stream in zip(members, streams, strict=True):
            with zf.open(name, "w", force_zip64=True) as f:
                if hasattr(f, "_compressor"):  # zipfile's own deflate, computed beforehand
                    f._compressor = _Deflated(stream)  # pyright: ignore[reportAttributeAccessIssue]
                for part in parts:
                    f.write(part)
    return buf.getvalue()


def npy_deflated(array: np.ndarray, compresslevel: int = 1) -> bytes:
    """The deflate stream `npz_bytes` writes for `array` as a member (for its `deflated`)."""
    return _deflate(_npy_parts(np.asanyarray(array)), compresslevel)


def _npy_parts(a: np.ndarray) -> tuple:
    """The .npy file of `a` as (header, data) pieces: a C-ordered plain array's data is its
    own buffer (no copy; the grids are 10 MB each), anything else `write_array`'s bytes."""
    head = io.BytesIO()
    if not (a.dtype.hasobject or not a.flags.c_contiguous or a.itemsize == 0 or a.size == 0):
        try:  # version 1.0 is what write_array picks first, whenever the header fits it
            np.lib.format.write_array_header_1_0(head, np.lib.format.header_data_from_array_1_0(a))
            return head.getvalue(), a.reshape(-1).data.cast("B")
        except ValueError:
            head = io.BytesIO()
    np.lib.format.write_array(head, a, allow_pickle=False)
    return (head.getvalue(),)


class _Deflated:
    """A raw deflate compressor whose whole output is already known (zipfile's interface)."""

    def __init__(self, stream: bytes) -> None:
        self._stream = stream

    def compress(self, data) -> bytes:
        out, self._stream = self._stream, b""
        return out

    def flush(self) -> bytes:
        return b""


def _deflate(parts, level: int) -> bytes:
    """The raw deflate stream zipfile writes for the concatenated `parts` (zlib's output does
    not depend on how the input is split into calls)."""
    c = zlib.compressobj(level, zlib.DEFLATED, -15)
    return b"".join([c.compress(p) for p in parts]) + c.flush()


def _deflate_all(blobs: list[tuple], level: int) -> list[bytes]:
    """Each blob's (its parts') deflate stream, on up to one thread per core (the biggest
    first)."""
    workers = min(len(blobs), os.cpu_count() or 1)
    if workers < 2:
        return [_deflate(b, level) for b in blobs]
    from concurrent.futures import ThreadPoolExecutor

    size = [sum(len(p) for p in b) for b in blobs]
    with ThreadPoolExecutor(max_workers=workers, thread_name_prefix="hfrecon-npz") as pool:
        futures = {
            i: pool.submit(_deflate, blobs[i], level)
            for i in sorted(range(len(blobs)), key=lambda i: -size[i])
        }
        return [futures[i].result() for i in range(len(blobs))]


def write_torch(path: Path, obj: Any) -> None:
    """torch.save `obj` to `path` atomically (torch is imported only here)."""
    import torch

    with atomic_open(path) as f:
        torch.save(obj, f)


def json_default(obj: Any) -> Any:
    """json.dumps(default=...) for numpy arrays and scalars and paths."""
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")
