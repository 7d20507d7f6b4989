"""The import graph of hfrecon/: no cycle between modules and no upward edge (issue 12).

Every import is read from the source with ast, function-local ones included, so a lazy import
cannot hide an edge. Layers, bottom to top: the foundation (errors, atomic, config, types, ...),
the algorithms (mapping/, prior/, sim/), io/ and evaluation/, then commands/ and cli.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "hfrecon"

# (importer prefix, forbidden import prefixes, allowed exceptions)
RULES: list[tuple[str, tuple[str, ...], tuple[str, ...]]] = [
    ("hfrecon.mapping", ("hfrecon.io", "hfrecon.commands", "hfrecon.cli"), ()),
    ("hfrecon.prior", ("hfrecon.io", "hfrecon.commands", "hfrecon.cli"), ()),
    ("hfrecon.sim", ("hfrecon.io", "hfrecon.commands", "hfrecon.cli"), ()),
    # evaluation reads run folders and, for the observed cells and the baselines, the run's log
    # through the same frame source as `process`; it writes nothing through the sinks
    (
        "hfrecon.evaluation",
        ("hfrecon.io", "hfrecon.commands", "hfrecon.cli"),
        ("hfrecon.io.run_folder", "hfrecon.io.mcap_source"),
    ),
]
# Outside commands/ and the CLI itself, nothing in the library imports the CLI layer.
CLI_LAYER = ("hfrecon.commands", "hfrecon.cli")
CLI_MODULES = ("hfrecon.commands", "hfrecon.cli", "hfrecon.__main__")


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _is_under(name: str, prefix: str) -> bool:
    return name == prefix or name.startswith(prefix + ".")


def _imports(path: Path, module: str, modules: set[str]) -> set[str]:
    """Every hfrecon module that `path` imports, anywhere in the file (function-local too)."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base_parts = package.split(".")
                base_parts = base_parts[: len(base_parts) - (node.level - 1)]
                base = ".".join(base_parts + ([node.module] if node.module else []))
            else:
                base = node.module or ""
            for alias in node.names:
                # `from hfrecon import atomic` is an edge to the module hfrecon.atomic; a name
                # that is not a module (a function, a class) comes from the package's __init__
                sub = f"{base}.{alias.name}"
                found.add(sub if sub in modules else base)
    return {name for name in found if name in modules}


def _graph() -> dict[str, set[str]]:
    paths = {_module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}
    return {name: _imports(path, name, set(paths)) - {name} for name, path in paths.items()}


GRAPH = _graph()


def _package_chain(module: str) -> set[str]:
    """The packages above a module: importing a.b.c runs a/__init__ and a/b/__init__."""
    parts = module.split(".")
    return {".".join(parts[:i]) for i in range(1, len(parts))}


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []
    counter = 0

    def visit(v: str) -> None:
        nonlocal counter
        index[v] = low[v] = counter
        counter += 1
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_the_graph_is_read() -> None:
    # the parser must see the edges it is meant to police, or every check below passes vacuously
    assert "hfrecon.atomic" in GRAPH["hfrecon.mapping.hilbert"]  # a function-local import
    assert "hfrecon.run" in GRAPH["hfrecon.commands.process"]
    assert len(GRAPH) > 50


def test_no_import_cycle() -> None:
    # package __init__ edges count as well: a module imported from its own package's __init__
    # that imports a sibling through the package is the classic partial-import cycle
    assert _cycles(GRAPH) == []


def test_cycle_detector_finds_a_cycle() -> None:
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert _cycles(graph) == [["a", "b", "c"]]


@pytest.mark.parametrize(("layer", "forbidden", "allowed"), RULES)
def test_no_upward_edge(layer: str, forbidden: tuple[str, ...], allowed: tuple[str, ...]) -> None:
    bad = sorted(
        f"{module} -> {target}"
        for module, targets in GRAPH.items()
        if _is_under(module, layer)
        for target in targets
        if any(_is_under(target, f) for f in forbidden)
        and not any(_is_under(target, a) for a in allowed)
        and target not in _package_chain_allowed(allowed)
    )
    assert bad == []


def _package_chain_allowed(allowed: tuple[str, ...]) -> set[str]:
    # importing hfrecon.io.run_folder runs hfrecon/io/__init__.py, which is fine as long as that
    # __init__ stays light; the edge to the package itself is therefore allowed with its module
    chain: set[str] = set()
    for name in allowed:
        chain |= _package_chain(name)
    return chain - {"hfrecon"}


def test_library_does_not_import_the_cli() -> None:
    bad = sorted(
        f"{module} -> {target}"
        for module, targets in GRAPH.items()
        if not any(_is_under(module, c) for c in CLI_MODULES)
        for target in targets
        if any(_is_under(target, c) for c in CLI_LAYER)
    )
    assert bad == []
