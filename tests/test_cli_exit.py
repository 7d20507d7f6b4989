"""The console script ends without the interpreter's teardown (hfrecon.cli.exit_now), but with
its exit code, its whole output and its exit handlers."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

from hfrecon import cli

ROOT = Path(__file__).parents[1]

CHILD = """
import atexit, sys, threading, time
from hfrecon import cli

class Torn:
    def __del__(self):  # runs in the interpreter's teardown of this module, not before
        sys.__stderr__.write("TORN\\n")

keep = Torn()
atexit.register(lambda: open(sys.argv[1], "w").write("handler ran"))
mode, code = sys.argv[2], int(sys.argv[3])

def run(argv=None):
    print("x" * 200_000)  # more than a pipe's buffer: written only once flushed
    if mode == "thread":  # a non-daemon thread still working when run returns
        def late():
            time.sleep(0.5)
            open(sys.argv[1] + ".thread", "w").write("done")
        threading.Thread(target=late).start()
    return code

cli.run = run
cli.main()
"""


def _child(tmp_path, mode: str, code: int):
    mark = tmp_path / "mark"
    path = os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])
    done = subprocess.run(
        [sys.executable, "-c", CHILD, str(mark), mode, str(code)],
        capture_output=True,
        text=True,
        env=dict(os.environ, PYTHONPATH=path),
    )
    return done, mark


@pytest.mark.parametrize("code", [0, 1, 130])
def test_the_exit_code_the_output_and_the_exit_handlers_stay(tmp_path, code):
    done, mark = _child(tmp_path, "plain", code)
    assert done.returncode == code
    assert done.stdout == "x" * 200_000 + "\n"
    assert mark.read_text() == "handler ran"
    assert "TORN" not in done.stderr  # no teardown: the fast way out was taken


def test_a_running_non_daemon_thread_gets_the_interpreters_exit(tmp_path):
    done, mark = _child(tmp_path, "thread", 0)
    assert done.returncode == 0 and mark.read_text() == "handler ran"
    assert (tmp_path / "mark.thread").read_text() == "done"  # it was waited for
    assert "TORN" in done.stderr


def test_a_stream_that_cannot_be_flushed_gets_the_interpreters_exit(monkeypatch):
    class Closed:
        def flush(self):
            raise BrokenPipeError(32, "Broken pipe")

    def no_fast_exit(code):
        raise AssertionError("os._exit with an unflushed stream")

    monkeypatch.setattr(sys, "stdout", Closed())
    monkeypatch.setattr(os, "_exit", no_fast_exit)
    with pytest.raises(SystemExit) as e:
        cli.exit_now(3)
    assert e.value.code == 3
