"""The cached kernels that runs called are loaded in a run's set-up (hfrecon.warmup), never
compiled there."""

import json
import re
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numba
import numpy as np
import pytest

from hfrecon import warmup
from hfrecon.config import load_config
from hfrecon.run import reconstruct

ROOT = Path(__file__).parents[1]
TINY = ROOT / "sample_logs" / "tiny.mcap"
FAST = ['fusion.experts=["hilbert", "mirror"]', "output.rerun=false", "output.mcap=false"]

KERNEL = """
import numba

@numba.njit(cache=True)
def twice(x):
    return x * {factor}
"""

PROBE = """
import json, sys
sys.path.insert(0, sys.argv[1])
from hfrecon import warmup
import kern
warm = warmup.load_cached(("kern",))
n = warm.loaded
if sys.argv[2:] == ["call"]:  # a run's calls, remembered at its end
    kern.twice(1.5), kern.twice(3)
    warm.remember()
d = kern.twice
hits, misses = sum(d.stats.cache_hits.values()), sum(d.stats.cache_misses.values())
print(json.dumps({"n": n, "sigs": [str(s) for s in d.signatures], "hits": hits, "misses": misses}))
"""


def _probe(folder: Path, *call: str) -> dict:
    import json

    done = subprocess.run(
        [sys.executable, "-c", PROBE, str(folder), *call],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_the_signatures_runs_called_are_loaded_and_nothing_is_compiled(tmp_path):
    (tmp_path / "kern.py").write_text(KERNEL.format(factor=2))
    none = {"n": 0, "sigs": [], "hits": 0, "misses": 0}
    assert _probe(tmp_path) == none  # no cache yet
    called = _probe(tmp_path, "call")  # compiles both, caches them, records them
    assert called["n"] == 0 and called["misses"] == 2
    record = tmp_path / "__pycache__" / warmup.RECORD
    assert sorted(json.loads(record.read_text())["kern.twice"]) == ["(float64,)", "(int64,)"]
    got = _probe(tmp_path)  # a fresh process: both from the cache in the set-up, none compiled
    assert got["n"] == 2 and sorted(got["sigs"]) == ["(float64,)", "(int64,)"]
    assert got["hits"] == 2 and got["misses"] == 0
    record.write_text(json.dumps({"kern.twice": ["(int64,)"]}))  # cached, but one recorded
    assert _probe(tmp_path)["sigs"] == ["(int64,)"]
    (tmp_path / "kern.py").write_text(KERNEL.format(factor=3))  # the source changed: stale
    record.write_text(json.dumps({"kern.twice": ["(float64,)", "(int64,)"]}))
    assert _probe(tmp_path) == none


def test_a_loaded_signature_never_serves_a_call_of_other_types():
    # why loading every cached signature keeps the run's code: while numba may compile, a call
    # gets an exact match (compiled or loaded), not a converted one of another signature
    @numba.njit
    def f(x):
        return x + 1

    f.compile((numba.int64,))
    f(np.int32(3))
    f.compile((numba.types.Array(numba.float64, 1, "C"),))
    f(np.zeros(2, np.float32))
    assert {str(s) for s in f.signatures} == {
        "(int64,)",
        "(int32,)",
        "(Array(float64, 1, 'C', False, aligned=True),)",
        "(Array(float32, 1, 'C', False, aligned=True),)",
    }


def test_the_module_list_holds_every_module_with_cached_kernels():
    pkg = ROOT / "hfrecon"
    found = set()
    for path in pkg.rglob("*.py"):
        text = path.read_text()
        # a module-level decorated kernel (counts' pass kernel is made inside a function)
        if re.search(r"^@(numba\.)?njit\([^)]*cache=True", text, re.M):
            found.add(".".join(path.relative_to(ROOT).with_suffix("").parts))
    assert found == set(warmup.KERNEL_MODULES)


def test_another_numbas_internals_load_nothing_and_the_run_goes_on(monkeypatch):
    from hfrecon.mapping import _perm

    class Bare:  # a cache object without the index this numba has
        _enabled = True

    monkeypatch.setattr(_perm._shuffled, "_cache", Bare())
    warm = warmup.load_cached(("hfrecon.mapping._perm",))
    assert warm.loaded == 0
    warm.remember()  # nothing to record, nothing raised


def test_an_interrupt_that_numba_wrapped_is_not_swallowed(monkeypatch):
    def load(dispatcher, wanted):
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as e:
            raise RuntimeError("numba cleaning up") from e

    monkeypatch.setattr(warmup, "_record", lambda records, folder: {"x": ["y"]})
    monkeypatch.setattr(warmup, "_name", lambda d: "x")
    monkeypatch.setattr(warmup, "_load", load)
    with pytest.raises(RuntimeError, match="cleaning up"):
        warmup.load_cached(("hfrecon.mapping._perm",))
    monkeypatch.setattr(warmup, "_load", lambda d, w: 1 / 0)  # any other error: none loaded
    assert warmup.load_cached(("hfrecon.mapping._perm",)).loaded == 0


def test_the_frame_loop_loads_no_kernel_after_the_set_up(tmp_path):
    # two fresh processes: the first fills numba's cache where it is cold and records what it
    # called; in the second every kernel load happens before on_start (counts' pass kernel,
    # made on first use, aside)
    code = textwrap.dedent(
        """
        import sys, time
        import numba.core.caching as C
        from pathlib import Path
        from hfrecon.config import load_config
        from hfrecon.run import reconstruct
        loads, started = [], []
        plain = C.Cache.load_overload
        def load(self, sig, ctx):
            loads.append((self._name, bool(started)))
            return plain(self, sig, ctx)
        C.Cache.load_overload = load
        log = Path(sys.argv[1])
        cfg = load_config([log.with_suffix(".target.toml")], sys.argv[3:])
        reconstruct(log, cfg, Path(sys.argv[2]), force=True, on_start=started.append)
        late = [name for name, after in loads if after and "<locals>" not in name]
        print("LATE", late, "EARLY", sum(not after for _, after in loads))
        """
    )
    sets = ["max_frames=12", "output.every=5", *FAST]
    argv = [sys.executable, "-c", code, str(TINY), str(tmp_path / "o"), *sets]
    subprocess.run(argv, check=True, capture_output=True, cwd=ROOT)
    done = subprocess.run(argv, capture_output=True, text=True, cwd=ROOT)
    assert done.returncode == 0, done.stderr
    line = done.stdout.strip().splitlines()[-1]
    assert line.startswith("LATE [] EARLY ") and int(line.split()[-1]) > 0, line


def test_ctrl_c_in_the_warm_up_waits_for_the_load_and_leaves_no_folder(tmp_path, monkeypatch):
    from numba.core.compiler_lock import global_compiler_lock

    import hfrecon.jit_signals  # noqa: F401 - the listener, as every run installs it

    seen = []

    def load_cached():
        with global_compiler_lock:  # a kernel loading: the interrupt waits for its end
            signal.raise_signal(signal.SIGINT)
            for _ in range(1000):
                pass
            seen.append("loaded")
        return warmup.Warm(1, 0.0)

    monkeypatch.setattr(warmup, "load_cached", load_cached)
    out = tmp_path / "o"
    with pytest.raises(KeyboardInterrupt):
        reconstruct(TINY, load_config([TINY.with_suffix(".target.toml")], FAST), out)
    assert seen == ["loaded"] and not out.exists()


def test_bad_weights_still_fail_in_one_line_before_any_file(tmp_path, capsys, monkeypatch):
    from hfrecon.cli import run

    calls = []
    monkeypatch.setattr(warmup, "load_cached", lambda: calls.append(1) or warmup.Warm(0, 0.0))
    (tmp_path / "bad.pt").write_bytes(b"not a weights file")
    out = tmp_path / "o"
    argv = ["process", str(TINY), "--set", f'prior.weights="{tmp_path / "bad.pt"}"']
    assert run([*argv, "--out", str(out)]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("error:") and "\n" not in err, err
    assert not out.exists() and calls == []  # the prior is checked before the warm-up
