"""Every third-party package that hfrecon/, tests/ or scripts/ imports is declared in
pyproject.toml (hfrecon/ in the dependencies; tests and scripts may also use the extras), and
every declared dependency is used: a fresh `pip install -e '.[dev]'` runs all of them."""

from __future__ import annotations

import ast
import functools
import importlib.metadata as md
import re
import sys
from collections.abc import Mapping
from pathlib import Path

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib  # pyright: ignore[reportMissingImports]

ROOT = Path(__file__).parents[1]
# import names whose distribution does not say so in its metadata (no top_level / RECORD entry)
KNOWN = {"octomap": "octomap-python", "tomli": "tomli"}
# declared for what they bring, never imported by name
NOT_IMPORTED = {
    "pytest-benchmark": "a pytest plugin (the benchmark fixture)",
    "pyright": "the type checker .ci/run runs",
    "ruff": "the linter .ci/run runs",
}
# library folders that may import an extra (and only that one): `hfrecon batch` needs Ray,
# `process` and the rest of the library must not (pip install hfrecon works without it)
EXTRA_ONLY = {"hfrecon/batch/": "batch"}


def _name(requirement: str) -> str:
    return re.split(r"[\s<>=!~;\[]", requirement, maxsplit=1)[0].lower().replace("_", "-")


def _extra(name: str) -> set[str]:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    return {_name(r) for r in project["optional-dependencies"][name]}


def _declared() -> tuple[set[str], set[str]]:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    core = {_name(r) for r in project["dependencies"]}
    extras = {_name(r) for reqs in project["optional-dependencies"].values() for r in reqs}
    return core, extras - {"hfrecon"}


def _imports(folder: str) -> dict[str, set[str]]:
    """Top-level import name -> files, for absolute imports outside the standard library."""
    # scripts/ import the tests' helpers (mcap_factory) by path
    local = {p.stem for f in (folder, "tests") for p in (ROOT / f).glob("*.py")} | {"hfrecon"}
    found: dict[str, set[str]] = {}
    for path in sorted((ROOT / folder).rglob("*.py")):
        # a script run by path imports the modules beside it (scripts/hilbert_study/seabed.py)
        beside = local | {p.stem for p in path.parent.glob("*.py")}
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            else:
                continue
            for name in names:
                top = name.split(".")[0]
                if top not in sys.stdlib_module_names and top not in beside:
                    found.setdefault(top, set()).add(str(path.relative_to(ROOT)))
    return found


@functools.cache
def _distributions() -> Mapping[str, list[str]]:
    return md.packages_distributions()


def _distribution(import_name: str) -> str:
    dists = _distributions().get(import_name) or [KNOWN.get(import_name, "")]
    return dists[0].lower().replace("_", "-")


def _allowed(files: set[str], core: set[str]) -> set[str]:
    """What the files importing one name may rely on: the core, plus an extra if every one of
    them lies in that extra's folder."""
    for folder, extra in EXTRA_ONLY.items():
        if all(f.startswith(folder) for f in files):
            return core | _extra(extra)
    return core


def test_library_imports_are_dependencies():
    core, _ = _declared()
    missing = {
        name: sorted(files)
        for name, files in _imports("hfrecon").items()
        if _distribution(name) not in _allowed(files, core)
    }
    assert not missing, f"imported by hfrecon/ but not in [project] dependencies: {missing}"


def test_extras_stay_in_their_folder():
    core, _ = _declared()
    imports = _imports("hfrecon")
    for folder, extra in EXTRA_ONLY.items():
        for name in _extra(extra) - core:
            users = {f for n, files in imports.items() if _distribution(n) == name for f in files}
            assert users, f"the {extra} extra's {name} is imported nowhere in hfrecon/"
            outside = sorted(f for f in users if not f.startswith(folder))
            assert not outside, f"{name} (extra {extra}) imported outside {folder}: {outside}"


def test_test_and_script_imports_are_declared():
    core, extras = _declared()
    for folder in ("tests", "scripts"):
        missing = {
            name: sorted(files)
            for name, files in _imports(folder).items()
            if _distribution(name) not in core | extras
        }
        assert not missing, f"imported by {folder}/ but not declared: {missing}"


def test_every_dependency_is_used():
    core, extras = _declared()
    used = {_distribution(n) for f in ("hfrecon", "tests", "scripts") for n in _imports(f)}
    unused = (core | extras) - used - set(NOT_IMPORTED)
    assert not unused, f"declared but never imported: {sorted(unused)}"


def test_the_checker_sees_a_missing_declaration():
    # the mapping that the tests above rely on: import name -> distribution name
    assert _distribution("skimage") == "scikit-image"
    assert _distribution("yaml_not_a_package") == ""
