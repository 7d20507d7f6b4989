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


def test_an_interrupt_inside_a_deferred_block_is_raised_at_its_end():
    from hfrecon import jit_signals

    seen = []
    try:
        with jit_signals.deferred():  # as around the run's first imports (torch's)
            assert _compile_window(signal.SIGINT) == ["compiled"]  # a compile inside: held on
            signal.raise_signal(signal.SIGINT)
            for _ in range(1000):
                time.sleep(0)
            seen.append("imported")
    except KeyboardInterrupt:
        seen.append("KeyboardInterrupt")
    assert seen == ["imported", "KeyboardInterrupt"]
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_the_run_imports_torch_before_its_outputs_open_when_the_workers_need_it(tmp_path):
    # the output workers (OutputQueue) read torch's thread count; imported only there, a
    # Ctrl-C landing in that import mid-run cut torch in half (the run aborted, -6)
    import subprocess
    import sys

    code = (
        "import sys\n"
        "from hfrecon.config import load_config\n"
        "from hfrecon.run import _import_modules\n"
        'cfg = load_config(None, [\'fusion.experts=["hilbert", "mirror"]\'])\n'
        "_import_modules(cfg)\n"
        "print('torch' in sys.modules)\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.stdout.strip() == "True", done.stderr
