"""The prior's applicability gate in a process of its own (issue 18: the second core).

A prior run has two independent parts (`pipeline_parts.prior_parts`): the gate (its own encoder
draws and scoring of the whole target cloud) and the model's part (encode, P_g grid, completion
samples). On two threads they contend for the GIL (the flow is many small torch operators:
docs/dev-notes/issue-18-threads.md), so the gate runs here in a child process that holds its own
copy of the prior and of the gate, sent once, pickled, when the pipeline is built. Each prior
run sends the child the cloud, the target and the run's generator and gets the decision back
while the frame loop computes the model's part: the same bits as in the caller (the child
computes with the same code, the same torch threads and the generator's exact state; tested).

The child is `python -m hfrecon.gate_worker` (not multiprocessing: its spawn would re-run the
caller's `__main__`, e.g. the CLI), talking length-prefixed pickles over its stdin/stdout. It
ignores Ctrl-C (the caller decides), and exits when its stdin closes (the caller ended or
dropped the worker). Whenever the child is not there (it failed to start, died, or answered
nonsense), the gate runs in the caller instead, so a run never fails because of the worker.
"""

from __future__ import annotations

import logging
import os
import pickle
import signal
import struct
import subprocess
import sys
import threading
import time
import weakref
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

log_ = logging.getLogger(__name__)
_HEADER = struct.Struct("<Q")


def _send(f: IO[bytes], obj: Any, *, pickled: bool = False) -> None:
    data = obj if pickled else pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
    f.write(_HEADER.pack(len(data)))
    f.write(data)
    f.flush()


def _recv(f: IO[bytes]) -> Any:
    head = f.read(_HEADER.size)
    if len(head) < _HEADER.size:
        raise EOFError("gate worker: stream closed")
    (n,) = _HEADER.unpack(head)
    data = f.read(n)
    if len(data) < n:
        raise EOFError("gate worker: stream closed mid-message")
    return pickle.loads(data)


def _stop(proc: subprocess.Popen, stdin: IO[bytes], *, wait: bool = False) -> None:
    """Close the child's stdin (it exits) and reap it, killing it if it does not go within
    5 s: on a daemon thread unless `wait` (the caller need not sit through torch's exit)."""
    try:
        stdin.close()
    except OSError:
        pass

    def reap() -> None:
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()

    if wait:
        reap()
    else:
        threading.Thread(target=reap, name="hfrecon-gate-reap", daemon=True).start()


class GateWorker:
    """Callable like the gate it wraps (`gate(prior, cloud, target, rng)`), plus `submit`,
    which starts the call in the child and returns a function that waits for its result."""

    def __init__(self, gate, prior) -> None:
        self.gate, self.prior = gate, prior  # the caller's copies: the fallback
        self.enabled = getattr(gate, "enabled", True)
        self._proc: subprocess.Popen | None = None
        self._sender: threading.Thread | None = None
        self.fallbacks = 0  # prior runs whose gate ran in the caller instead
        self.child_cpu_s = 0.0  # CPU seconds the child spent on the gate (not in the caller's)
        self._outstanding = False  # a request sent whose answer was not read yet
        try:
            payload = pickle.dumps((gate, prior), protocol=pickle.HIGHEST_PROTOCOL)
            # this hfrecon first, then the caller's import path (as multiprocessing's spawn
            # passes it), so the child unpickles the same classes the caller pickled
            root = str(Path(__file__).resolve().parents[1])
            env = dict(os.environ)
            env["PYTHONPATH"] = os.pathsep.join([root, *(p for p in sys.path if p)])
            self._proc = subprocess.Popen(
                [sys.executable, "-m", "hfrecon.gate_worker"],
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                env=env,
            )
        except (OSError, pickle.PicklingError, TypeError, AttributeError) as e:
            log_.warning("gate worker not started (%s); the gate runs in the frame loop", e)
            return
        proc = self._proc
        assert proc.stdin is not None
        weakref.finalize(self, _stop, proc, proc.stdin)
        # the child reads the model only after importing torch: do not wait for it here
        self._sender = threading.Thread(
            target=self._send_quietly, args=(payload,), name="hfrecon-gate-send", daemon=True
        )
        self._sender.start()

    def _send_quietly(self, obj: Any) -> None:
        try:
            assert self._proc is not None and self._proc.stdin is not None
            _send(self._proc.stdin, obj, pickled=True)
        except (OSError, ValueError):
            self._drop()

    def _drop(self, *, wait: bool = False) -> None:
        proc, self._proc = self._proc, None
        if proc is not None and proc.stdin is not None:
            _stop(proc, proc.stdin, wait=wait)

    def close(self) -> None:
        """Stop the child and wait for it to go (the gate then runs in the caller)."""
        if self._sender is not None:
            self._sender.join()
        self._drop(wait=True)

    def __call__(self, prior, cloud, target, rng):
        """The decision, computed here (as the wrapped gate)."""
        return self.gate(prior, cloud, target, rng)

    def submit(self, prior, cloud, target, rng) -> Callable[[], Any]:
        """Start the gate on the child; the returned function waits for the decision. `prior`
        (the caller's view of the prior) and a copy of `rng` taken now compute it here instead
        when the child is gone. A request whose answer was never collected (the caller was
        interrupted) leaves the child's state unknown: the child is then dropped."""
        import copy

        mine = copy.deepcopy(rng)

        def local():
            self.fallbacks += 1
            return self.gate(prior, cloud, target, mine)

        if self._outstanding:
            self._drop()
        proc, payload = self._proc, self._sender
        if proc is None or proc.stdin is None or proc.stdout is None:
            return local
        request = pickle.dumps((cloud, target, rng), protocol=pickle.HIGHEST_PROTOCOL)
        failed: list[BaseException] = []

        def send() -> None:  # a big cloud fills the pipe until the child reads it
            try:
                if payload is not None:  # the child reads the model first, after its imports
                    payload.join()
                assert proc.stdin is not None
                _send(proc.stdin, request, pickled=True)
            except (OSError, ValueError) as e:
                failed.append(e)

        sender = threading.Thread(target=send, name="hfrecon-gate-request", daemon=True)
        sender.start()
        self._outstanding = True

        def result():
            sender.join()
            if failed:
                self._outstanding = False
                self._drop()
                return local()
            try:
                assert proc.stdout is not None
                status, value, cpu = _recv(proc.stdout)
                self.child_cpu_s += float(cpu)
            except (EOFError, OSError, pickle.UnpicklingError, ValueError, TypeError):
                log_.warning("gate worker lost; the gate runs in the frame loop")
                self._drop()
                return local()
            finally:
                self._outstanding = False
            if status == "error":
                raise value
            return value

        return result


def _serve(inp: IO[bytes], out: IO[bytes]) -> None:
    """The child's loop: the (gate, prior) first, then one decision per request (the prior's
    calibration cache is a memo: whatever it holds, a latent's calibration is the same bits)."""
    gate, prior = _recv(inp)
    while True:
        try:
            cloud, target, rng = _recv(inp)
        except EOFError:
            return
        c0 = time.thread_time()
        try:
            reply = ("ok", gate(prior, cloud, target, rng))
        except Exception as e:  # noqa: BLE001 - handed to the caller, who raises it
            try:
                pickle.dumps(e)
            except Exception:  # noqa: BLE001 - an exception that cannot travel
                e = RuntimeError(f"gate worker: {type(e).__name__}: {e}")
            reply = ("error", e)
        _send(out, (*reply, time.thread_time() - c0))


def main() -> None:
    """Entry of the child process."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the caller handles Ctrl-C and stops us
    out = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)  # anything printed goes to stderr, not into the reply stream
    try:
        _serve(sys.stdin.buffer, out)
    except (EOFError, BrokenPipeError):
        pass


if __name__ == "__main__":
    main()
