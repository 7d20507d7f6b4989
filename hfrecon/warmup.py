"""numba's cached kernels loaded in a run's set-up, not at their first call in the frame loop.

A process's first run used to pay numba's first use inside its first frames: the CPU target's
registries (~0.2 s) and one cache entry per kernel signature (5-30 ms each; 27 on the side pass),
0.4-0.6 s of the first run's wall on the pipeline's thread, in the frame loop where the real-time
factor is counted. `load_cached` loads them during the set-up instead (the issue's set-up holds
"log index, prior load, numba JIT"): every signature that numba's on-disk cache holds for
today's source of each kernel, exactly what the first call would load (the same cache entry, so
the same machine code and bits); an entry of other code (a stale index) is skipped, and a
signature the cache lacks compiles at its first call as before. A signature loaded but never
called is harmless: numba compiles or loads an exact match for every new argument type while it
may compile (tested), so an extra overload never serves a call meant for another signature.

It runs on the calling thread on purpose: the loads hold the GIL nearly all the time (the
registries are Python imports, the entries unpickle in Python), so a thread beside the imports
or the first frames took as long again and slowed its neighbour (issue-18-firstrun-20.md), and
numba's registry refresh is not safe outside its compiler lock. On the main thread each load
holds numba's compiler lock, so `jit_signals` holds a Ctrl-C until the load is done.
"""

from __future__ import annotations

import importlib
import logging
import time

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


def load_cached(modules: tuple[str, ...] = KERNEL_MODULES) -> tuple[int, float]:
    """Load the cached signatures of every kernel of `modules` into its dispatcher: (how many
    were loaded, seconds). A numba without the cache internals used here loads nothing (the
    first calls load as before); the run never fails for it."""
    t0 = time.perf_counter()
    try:
        from numba.core.dispatcher import Dispatcher
    except ImportError:  # pragma: no cover - numba is a dependency
        return 0, 0.0
    n = 0
    for name in modules:
        module = importlib.import_module(name)
        for obj in list(vars(module).values()):
            if isinstance(obj, Dispatcher) and obj.py_func.__module__ == name:
                try:
                    n += _load(obj)
                except (AttributeError, TypeError) as e:  # another numba's internals
                    log_.debug("kernel warm-up skipped: %s", e)
                    return n, time.perf_counter() - t0
    return n, time.perf_counter() - t0


def _load(dispatcher) -> int:
    """The signatures in `dispatcher`'s cache index whose key matches today's bytecode and
    machine, loaded (`Dispatcher.compile` finds each in the cache); the number loaded."""
    cache = dispatcher._cache
    if not getattr(cache, "_enabled", False):  # cache=False: numba's NullCache
        return 0
    from numba.core.compiler_lock import global_compiler_lock

    n = 0
    with global_compiler_lock:  # the index and numba's registries are read under it
        codegen = dispatcher.targetctx.codegen()
        for key in cache._cache_file._load_index():
            sig = key[0]
            if tuple(sig) in dispatcher.overloads or key != cache._index_key(sig, codegen):
                continue  # loaded already, or an entry of other code: never compile here
            dispatcher.compile(sig)
            n += 1
    return n
