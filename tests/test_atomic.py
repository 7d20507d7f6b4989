"""hfrecon.atomic: nothing half-written under a final name, no partial left after an error or
an interrupt (SIGINT, SIGTERM, SIGHUP), data and rename fsynced."""

from __future__ import annotations

import os
import signal
import stat
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from hfrecon import atomic
from hfrecon.errors import OutputError


def test_writer_that_raises_leaves_neither_final_nor_partial(tmp_path):
    path = tmp_path / "out.bin"
    with pytest.raises(ZeroDivisionError), atomic.atomic_open(path) as f:
        f.write(b"half")
        _ = 1 / 0
    assert os.listdir(tmp_path) == []


def test_failed_rewrite_keeps_the_old_file(tmp_path):
    path = tmp_path / "out.txt"
    atomic.write_text(path, "old")
    with pytest.raises(RuntimeError), atomic.atomic_path(path) as tmp:
        tmp.write_text("new, half")
        raise RuntimeError("writer failed")
    assert os.listdir(tmp_path) == ["out.txt"] and path.read_text() == "old"


def test_os_error_in_the_writer_is_an_output_error(tmp_path):
    path = tmp_path / "x.npy"
    with pytest.raises(OutputError, match="x.npy: cannot write"), atomic.atomic_open(path) as f:
        f.write(b"a")
        raise OSError(28, "No space left on device")
    assert os.listdir(tmp_path) == []


def test_writer_that_writes_nothing_is_an_error(tmp_path):
    with pytest.raises(OutputError, match="produced no file"), atomic.atomic_path(tmp_path / "a"):
        pass
    assert os.listdir(tmp_path) == []


def test_missing_folder_is_an_output_error(tmp_path):
    with pytest.raises(OutputError, match="cannot write"):
        atomic.write_bytes(tmp_path / "no" / "such" / "a.bin", b"x")


def test_file_and_folder_are_fsynced(tmp_path, monkeypatch):
    kinds = []
    real = os.fsync

    def counting(fd):
        kinds.append("dir" if stat.S_ISDIR(os.fstat(fd).st_mode) else "file")
        real(fd)

    monkeypatch.setattr(os, "fsync", counting)
    atomic.write_bytes(tmp_path / "a.bin", b"abc")
    assert kinds == ["file", "dir"]
    kinds.clear()
    tmp = atomic.begin_partial(tmp_path / "s.mcap")
    tmp.write_bytes(b"stream")
    atomic.commit_partial(tmp_path / "s.mcap")
    assert kinds == ["file", "dir"]
    assert sorted(os.listdir(tmp_path)) == ["a.bin", "s.mcap"]


def test_write_torch_round_trip(tmp_path):
    import torch

    path = tmp_path / "w.pt"
    atomic.write_torch(path, {"a": torch.arange(3), "b": [1, 2.5]})
    back = torch.load(path, weights_only=True)
    assert back["a"].tolist() == [0, 1, 2] and back["b"] == [1, 2.5]
    assert os.listdir(tmp_path) == ["w.pt"]


def test_handlers_are_restored_and_foreign_handlers_kept(tmp_path):
    before = signal.getsignal(signal.SIGTERM)
    with atomic.interrupts_remove_partials(), atomic.atomic_open(tmp_path / "a") as f:
        f.write(b"x")
        if before is signal.SIG_DFL:
            assert signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL
    assert signal.getsignal(signal.SIGTERM) is before

    def own(signum, frame):
        pass

    previous = signal.signal(signal.SIGHUP, own)
    try:
        with atomic.atomic_open(tmp_path / "b") as f:
            assert signal.getsignal(signal.SIGHUP) is own  # the application's handler stays
            f.write(b"y")
    finally:
        signal.signal(signal.SIGHUP, previous)


_CHILD = textwrap.dedent(
    """
    import sys, time
    from pathlib import Path
    from hfrecon import atomic

    folder, mode = Path(sys.argv[1]), sys.argv[2]
    if mode == "atomic_open":
        with atomic.atomic_open(folder / "out.bin") as f:
            f.write(b"half")
            f.flush()
            print("ready", flush=True)
            time.sleep(30)
    else:  # a stream under interrupts_remove_partials, as process and simulate hold it
        with atomic.interrupts_remove_partials():
            atomic.begin_partial(folder / "out.mcap").write_bytes(b"half")
            print("ready", flush=True)
            time.sleep(30)
    """
)


@pytest.mark.parametrize("mode", ["atomic_open", "stream"])
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP, signal.SIGINT])
def test_interrupt_in_a_subprocess_leaves_no_partial(tmp_path, mode, sig):
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    child = subprocess.Popen(
        [sys.executable, "-c", _CHILD, str(tmp_path), mode],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env=env,
        text=True,
    )
    assert child.stdout is not None
    try:
        assert child.stdout.readline().strip() == "ready"
        assert len(os.listdir(tmp_path)) == 1  # the partial file exists while writing
        child.send_signal(sig)
        _, err = child.communicate(timeout=20)
    finally:
        if child.poll() is None:
            child.kill()
    assert child.returncode != 0
    assert "Terminated" in err or "KeyboardInterrupt" in err  # unwound, not killed outright
    assert os.listdir(tmp_path) == []


def test_write_npz_and_json_leave_only_final_files(tmp_path):
    atomic.write_npz(tmp_path / "g.npz", {"g": np.arange(4.0)})
    atomic.write_json(tmp_path / "a.json", {"x": np.float32(2.5), "p": tmp_path})
    assert sorted(os.listdir(tmp_path)) == ["a.json", "g.npz"]
    np.testing.assert_array_equal(np.load(tmp_path / "g.npz")["g"], np.arange(4.0))
