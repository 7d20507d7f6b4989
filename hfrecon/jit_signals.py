"""Ctrl-C (and SIGTERM/SIGHUP while hfrecon.atomic turns them into interrupts) waits while numba
compiles or loads a kernel, and is raised the moment it is done.

An interrupt raised inside numba's compiler does not unwind cleanly: llvmlite's ctypes callbacks
swallow it ("Exception ignored on calling ctypes callback function", and the run goes on), or numba
raises its own RuntimeError while cleaning up (a traceback instead of exit 130). The first run on a
new machine compiles for seconds, so a user's Ctrl-C lands there. While numba's compiler lock is
held by the main thread (numba's "numba:compiler_lock" events bracket every compile, cache load
and cache save), these signals are only recorded; on release the previous handlers come back and
the first recorded signal is raised again.

`deferred()` holds them the same way around other work that must not be cut in the middle: the
run's first imports (an interrupt inside `import torch` leaves torch half imported, and the run
once ended by SIGABRT, -6, instead of exit 143).
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from numba.core import event

_SIGNALS = tuple(getattr(signal, n) for n in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, n))


class _DeferWhileCompiling(event.Listener):
    def __init__(self) -> None:
        self.depth = 0  # the compiler lock is re-entrant: nested events
        self.saved: dict[int, Any] = {}
        self.pending: list[int] = []

    def on_start(self, event: Any) -> None:
        self.hold()

    def on_end(self, event: Any) -> None:
        self.release()

    def hold(self) -> None:
        """Record the interrupts from now on (nested holds count; main thread only)."""
        if threading.current_thread() is not threading.main_thread():
            return  # only the main thread runs Python signal handlers (and may set them)
        self.depth += 1
        if self.depth == 1:
            for sig in _SIGNALS:
                if callable(signal.getsignal(sig)):  # an ignored or default signal stays so
                    self.saved[sig] = signal.signal(sig, self._record)

    def release(self) -> None:
        """The outermost release puts the handlers back and raises the first recorded signal."""
        if threading.current_thread() is not threading.main_thread() or self.depth == 0:
            return
        self.depth -= 1
        if self.depth:
            return
        saved, self.saved = self.saved, {}
        for sig, handler in saved.items():
            signal.signal(sig, handler)
        pending, self.pending = self.pending, []
        if pending:
            signal.raise_signal(pending[0])  # the restored handler raises it, outside numba

    def _record(self, signum: int, frame: Any) -> None:
        self.pending.append(signum)


_listener: _DeferWhileCompiling | None = None


def install() -> None:
    """Defer the interrupts while numba compiles (once per process; idempotent)."""
    global _listener
    if _listener is None:
        _listener = _DeferWhileCompiling()
        event.register("numba:compiler_lock", _listener)


@contextmanager
def deferred() -> Iterator[None]:
    """Interrupts that arrive inside the block are raised when it ends (as while numba compiles;
    the same count, so a compile inside the block raises nothing before the block's end)."""
    install()
    assert _listener is not None
    _listener.hold()
    try:
        yield
    finally:
        _listener.release()
