"""Ctrl-C during a numba compile is held until the compile is done (hfrecon.jit_signals)."""

import signal
import time

from numba.core import event

import hfrecon.mapping  # noqa: F401 - installs the listener, as every run does
from hfrecon.atomic import Terminated, interrupts_remove_partials


def _compile_window(signum: int, nested: bool = False) -> list[str]:
    """What happens when `signum` arrives while the compiler lock is held (as numba brackets it)."""
    seen = []
    event.start_event("numba:compiler_lock")
    if nested:
        event.start_event("numba:compiler_lock")
    signal.raise_signal(signum)
    for _ in range(1000):  # bytecode boundaries: an undeferred handler would raise here
        time.sleep(0)
    seen.append("compiled")
    if nested:
        event.end_event("numba:compiler_lock")
        seen.append("inner released")
    try:
        event.end_event("numba:compiler_lock")
        for _ in range(1000):
            time.sleep(0)
    except KeyboardInterrupt as e:
        seen.append(type(e).__name__)
    return seen


def test_ctrl_c_waits_for_the_compile_then_is_raised():
    assert _compile_window(signal.SIGINT) == ["compiled", "KeyboardInterrupt"]
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # handler restored


def test_nested_compiles_raise_once_at_the_outermost_release():
    assert _compile_window(signal.SIGINT, nested=True) == [
        "compiled",
        "inner released",
        "KeyboardInterrupt",
    ]


def test_sigterm_under_the_run_guard_waits_too():
    with interrupts_remove_partials():  # SIGTERM raises Terminated (a KeyboardInterrupt) here
        assert _compile_window(signal.SIGTERM) == ["compiled", Terminated.__name__]
