"""Run hfrecon modules as a git revision had them, inside this process (issue 18's A B A B
timings of a code change: the old and the new code see the same load).

    with swapped("df4bfca", ["hfrecon/fusion.py", "hfrecon/counts.py"]):
        ...  # hfrecon.fusion and hfrecon.counts are df4bfca's here

Each file's source at REV is executed into a fresh namespace (written to a temporary file, so
numba's cache and tracebacks have a path), and the live module's names are replaced by those
for the duration; names other modules imported from it (`from hfrecon.meshing import Mesher`)
are re-pointed too, and on the way out every hfrecon module's names that hold an old function
or class (a module imported inside bound them) are pointed back at the live ones. Objects built
inside are the old classes: build them inside."""

from __future__ import annotations

import contextlib
import subprocess
import sys
import tempfile
import types
from collections.abc import Iterator
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
_TMP = Path(tempfile.mkdtemp(prefix="hfrecon-swap-"))


def changed_files(rev: str, under: str = "hfrecon") -> list[str]:
    """The .py files under `under` that `rev` has and the working tree changed (a file new
    since `rev` is left alone: the old modules do not import it)."""
    out = subprocess.run(
        ["git", "diff", "--name-only", "--diff-filter=M", rev, "--", under],
        cwd=ROOT, capture_output=True, text=True, check=True,
    ).stdout  # fmt: skip
    return [p for p in out.split() if p.endswith(".py") and (ROOT / p).exists()]


def _module_name(path: str) -> str:
    return path.removesuffix(".py").removesuffix("/__init__").replace("/", ".")


def _old_namespace(rev: str, path: str) -> dict:
    import importlib

    name = _module_name(path)
    live = importlib.import_module(name)
    src = subprocess.run(
        ["git", "show", f"{rev}:{path}"], cwd=ROOT, capture_output=True, text=True, check=True
    ).stdout
    file = _TMP / rev / path
    file.parent.mkdir(parents=True, exist_ok=True)
    file.write_text(src)
    mod = types.ModuleType(name)
    mod.__dict__.update(__name__=name, __file__=str(file), __package__=live.__package__)
    try:
        exec(compile(src, str(file), "exec"), mod.__dict__)  # noqa: S102 - our own repository
    except ImportError as e:  # the modules moved since rev: its code cannot run over this tree
        why = f"--baseline-code {rev}: {path} does not import over this tree ({e})"
        raise SystemExit(why) from None
    return mod.__dict__


@contextlib.contextmanager
def swapped(rev: str | None, paths: list[str]) -> Iterator[None]:
    """Inside: the modules of `paths` as they were at `rev` (None: nothing swapped)."""
    if rev is None or not paths:
        yield
        return
    import importlib

    saved: list[tuple[dict, dict]] = []
    back: dict[int, object] = {}  # id of an old function or class -> the live one
    keep: list[object] = []  # the old objects, alive until the end (their ids stay unique)
    spaces: list[dict] = []  # the old modules' namespaces so far (their functions' globals)
    try:
        for path in paths:
            live = importlib.import_module(_module_name(path))
            space = _old_namespace(rev, path)
            old = {k: v for k, v in space.items() if not k.startswith("__")}
            new = dict(live.__dict__)
            by_id = {  # functions and classes only (small ints and strings are shared objects)
                id(v): old[k]
                for k, v in new.items()
                if k in old and callable(v) and getattr(v, "__module__", None) == live.__name__
            }
            for m in list(sys.modules.values()):  # `from live import X` elsewhere
                d = getattr(m, "__dict__", None)
                if m is live or d is None or not getattr(m, "__name__", "").startswith("hfrecon"):
                    continue
                hits = {k: by_id[id(v)] for k, v in d.items() if id(v) in by_id}
                if hits:
                    saved.append((d, {k: d[k] for k in hits}))
                    d.update(hits)
            for d in spaces:  # an old module swapped earlier bound this one's live names
                d.update({k: by_id[id(v)] for k, v in d.items() if id(v) in by_id})
            spaces.append(space)
            saved.append((live.__dict__, new))
            live.__dict__.update(old)
            for k, v in by_id.items():
                back[id(v)] = next(n for n in new.values() if id(n) == k)
                keep.append(v)
        yield
    finally:
        for d, values in reversed(saved):
            d.update(values)
        # a module first imported inside (`from hfrecon.meshing import Mesher` at its top)
        # bound the old objects: point it at the live ones
        for m in list(sys.modules.values()):
            d = getattr(m, "__dict__", None)
            if d is None or not getattr(m, "__name__", "").startswith("hfrecon"):
                continue
            d.update({k: back[id(v)] for k, v in list(d.items()) if id(v) in back})
