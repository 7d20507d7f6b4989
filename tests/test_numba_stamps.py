"""Numba's on-disk cache keys a kernel on its own file's stamp, not on the kernels it inlines
from other files: a kernel module that imports another one's kernels carries that file's digest
(`INLINED_SOURCES`), so a change there fails here until the importer is re-stamped (and numba
then recompiles it instead of running the stale code)."""

import hashlib
import importlib
import re
from pathlib import Path

import pytest

MAPPING = Path(__file__).parents[1] / "hfrecon" / "mapping"
KERNEL_FILES = sorted(p for p in MAPPING.glob("*.py") if "@njit" in p.read_text())


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()[:16]


@pytest.mark.parametrize("path", KERNEL_FILES, ids=lambda p: p.name)
def test_every_inlined_kernel_file_is_stamped_with_its_current_digest(path):
    imported = set(re.findall(r"^from hfrecon\.mapping\.(_\w+) import", path.read_text(), re.M))
    kernel_deps = {f"{m}.py" for m in imported if (MAPPING / f"{m}.py") in KERNEL_FILES}
    stamps = getattr(importlib.import_module(f"hfrecon.mapping.{path.stem}"), "INLINED_SOURCES", {})
    assert set(stamps) == kernel_deps, f"{path.name}: stamp every kernel file it imports"
    for dep, digest in stamps.items():
        now = _digest(MAPPING / dep)
        assert digest == now, f"{dep} changed: set {path.name}'s INLINED_SOURCES[{dep!r}] = {now!r}"


def test_the_kernel_files_are_found():
    assert {p.name for p in KERNEL_FILES} >= {"_lattice.py", "_kernels.py", "_learn.py"}
