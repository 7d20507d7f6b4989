"""numba's cached kernels that runs call, loaded in a run's set-up, not at their first call in the
frame loop.

A process's first run used to pay numba's first use inside its first frames: the CPU target's
registries (~0.2 s) and one cache entry per kernel signature (5-30 ms each; 27 on the side pass),
0.4-0.6 s of the first run's wall on the pipeline's thread, in the frame loop where the real-time
factor is counted. `load_cached` loads them during the set-up instead (the issue's set-up holds
"log index, prior load, numba JIT"): the signatures that earlier runs called (`remember`
records them at each run's end in a small file beside numba's cache, `RECORD`) and that numba's
on-disk cache holds for today's source: exactly what the first call would load (the same cache
entry, so the same machine code and bits). Not every cached signature: the test suite caches
kernels no run calls (61 signatures in a tested tree against the side pass's 27, 0.8-1.0 s to
load). An entry of other code (a stale index) is skipped, so nothing compiles here; a signature
not loaded compiles or loads at its first call as before. A loaded one never serves a call of
other types: numba compiles or loads an exact match for every new argument type while it may
compile (tested).

It runs on the calling thread on purpose: the loads hold the GIL nearly all the time (the
registries are Python imports, the entries unpickle in Python), so a thread beside the imports
or the first frames took as long again and slowed its neighbour (issue-18-firstrun-20.md), and
numba's registry refresh is not safe outside its compiler lock. On the main thread each load
holds numba's compiler lock, so `jit_signals` holds a Ctrl-C until the load is done.
"""

from __future__ import annotations

import importlib
import json
import logging
import os
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

log_ = logging.getLogger(__name__)

# every module with `cache=True` kernels that a run calls from Python (tests/test_warmup.py
# checks the list against the package's sources); counts' pass kernel is made on first use
KERNEL_MODULES = (
    "hfrecon.mapping._perm",
    "hfrecon.mapping._learn",
    "hfrecon.mapping._cellblocks",
    "hfrecon.mapping._seabed_kernels",
    "hfrecon.mapping._insert",
    "hfrecon.mapping._lattice",
    "hfrecon.mapping._bayes",
    "hfrecon.mapping._bayes_fused",
    "hfrecon.mapping._splat",
    "hfrecon.mapping._kernels",
    "hfrecon.mapping._cellhash",
    "hfrecon.mapping._scan",
    "hfrecon.mapping.hit_ratio",
    "hfrecon.fuse_kernels",
    "hfrecon.ridge_kernels",
    "hfrecon.out_kernels",
)


RECORD = "hfrecon-run-kernels.json"  # in each cache folder: {"module.qualname": [signatures]}


def load_cached(modules: tuple[str, ...] = KERNEL_MODULES) -> Warm:
    """Load the recorded, cached signatures of every kernel of `modules` into its dispatcher.
    The result counts them and `remember`s, after the run, what the run called besides. A numba
    without the cache internals used here, or a file it cannot read, loads nothing more (the
    first calls load as before)."""
    t0 = time.perf_counter()
    n = 0
    try:
        kernels = list(_dispatchers(modules))
        records: dict[Path, dict] = {}
        for d in kernels:
            folder = Path(d._cache._cache_path)
            wanted = _record(records, folder).get(_name(d), ())
            n += _load(d, set(wanted)) if wanted else 0
    except Exception as e:  # another numba's internals, an unreadable file: as before
        if _interrupted(e):  # numba turned a Ctrl-C into its own error: still the Ctrl-C
            raise
        log_.debug("kernel warm-up skipped: %s", e)
        return Warm(n, time.perf_counter() - t0, {})
    before = {d: set(d.overloads) for d in kernels}
    return Warm(n, time.perf_counter() - t0, before)


@dataclass
class Warm:
    """What `load_cached` did: signatures loaded, seconds, each kernel's signatures after it."""

    loaded: int
    seconds: float
    before: dict = field(default_factory=dict)

    def remember(self) -> None:
        """Add the signatures the run called for the first time in this process to the record
        of their cache folder (an atomic replace; a folder that cannot be written keeps none:
        those load at their first call, as before)."""
        new: dict[Path, dict[str, set[str]]] = {}
        try:
            for d, had in self.before.items():
                called = {str(sig) for sig in list(d.overloads) if sig not in had}
                if called:
                    folder = Path(d._cache._cache_path)
                    new.setdefault(folder, {}).setdefault(_name(d), set()).update(called)
            for folder, names in new.items():
                _write(folder, names)
        except Exception as e:  # a record is a help, never a reason for a finished run to fail
            log_.debug("kernel record not written: %s", e)


def _interrupted(e: BaseException) -> bool:
    seen: set[int] = set()
    link: BaseException | None = e
    while link is not None and id(link) not in seen:
        if isinstance(link, KeyboardInterrupt):
            return True
        seen.add(id(link))
        link = link.__cause__ or link.__context__
    return False


def _dispatchers(modules: tuple[str, ...]) -> Iterator:
    from numba.core.dispatcher import Dispatcher

    for name in modules:
        module = importlib.import_module(name)
        for obj in list(vars(module).values()):
            cache = getattr(obj, "_cache", None)  # cache=False: numba's NullCache, not enabled
            if isinstance(obj, Dispatcher) and obj.py_func.__module__ == name:
                if getattr(cache, "_enabled", False):
                    yield obj


def _name(dispatcher) -> str:
    return f"{dispatcher.py_func.__module__}.{dispatcher.py_func.__qualname__}"


def _record(records: dict[Path, dict], folder: Path) -> dict:
    if folder not in records:
        try:
            records[folder] = json.loads((folder / RECORD).read_text())
        except (OSError, ValueError):
            records[folder] = {}
    return records[folder]


def _write(folder: Path, names: dict[str, set[str]]) -> None:
    old = _record({}, folder)
    data = {k: sorted(set(old.get(k, ())) | names.get(k, set())) for k in {*old, *names}}
    with tempfile.NamedTemporaryFile("w", dir=folder, suffix=".partial", delete=False) as f:
        try:
            json.dump(data, f, indent=0, sort_keys=True)
            f.close()
            os.replace(f.name, folder / RECORD)
        except BaseException:
            f.close()
            os.unlink(f.name)
            raise


def _load(dispatcher, wanted: set[str]) -> int:
    """The `wanted` signatures in `dispatcher`'s cache index whose key matches today's bytecode
    and machine, loaded (`Dispatcher.compile` finds each in the cache); the number loaded."""
    from numba.core.compiler_lock import global_compiler_lock

    cache = dispatcher._cache
    n = 0
    with global_compiler_lock:  # the index and numba's registries are read under it
        codegen = dispatcher.targetctx.codegen()
        for key in cache._cache_file._load_index():
            sig = key[0]
            if str(sig) not in wanted or tuple(sig) in dispatcher.overloads:
                continue
            if key != cache._index_key(sig, codegen):
                continue  # an entry of other code: never compile here
            dispatcher.compile(sig)
            n += 1
    return n
