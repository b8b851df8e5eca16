"""The package's layers point one way: every import (at module level or inside a function, and
every ``import_module("vbes...")``) goes to the same layer or one below, and no modules import
each other in a circle. The layer order is the one docs/architecture.md draws."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"

#: Bottom to top. A module belongs to the longest prefix that names it.
LAYERS: list[tuple[str, ...]] = [
    ("vbes", "vbes.geometry", "vbes.config", "vbes.files", "vbes.stats", "vbes.distributed"),
    ("vbes.objects",),
    ("vbes.sim",),
    ("vbes.behaviors",),
    ("vbes.data",),
    ("vbes.perception",),
    ("vbes.selector",),
    ("vbes.workflows", "vbes.baselines", "vbes.evaluation"),
    ("vbes.pipeline",),
    ("vbes.commands", "vbes.bench", "vbes.cli", "vbes.__main__"),
]


def layer_of(module: str) -> int:
    best, length = None, -1
    for i, names in enumerate(LAYERS):
        for name in names:
            if (module == name or module.startswith(name + ".")) and len(name) > length:
                best, length = i, len(name)
    assert best is not None, f"{module}: in no layer; add its folder to LAYERS and docs/architecture.md"
    return best


def modules() -> dict[str, Path]:
    out = {}
    for path in sorted((SRC / "vbes").rglob("*.py")):
        parts = path.relative_to(SRC).with_suffix("").parts
        out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return out


def imports(path: Path, known: dict[str, Path]) -> list[tuple[str, int]]:
    """The vbes modules a file imports (``from a import b`` is ``a.b`` where that is a module),
    with line numbers, including imports inside functions and modules named in a function that
    calls ``import_module``."""
    found = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found += [(a.name, node.lineno) for a in node.names if a.name.split(".")[0] == "vbes"]
        elif isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] == "vbes":
            subs = [f"{node.module}.{a.name}" for a in node.names if f"{node.module}.{a.name}" in known]
            found += [(m, node.lineno) for m in subs] or [(node.module, node.lineno)]
        elif isinstance(node, ast.FunctionDef) and any(
            isinstance(c, ast.Call) and getattr(c.func, "attr", getattr(c.func, "id", None)) == "import_module"
            for c in ast.walk(node)
        ):  # a function that imports by name: every vbes module it names
            found += [
                (c.value, c.lineno)
                for c in ast.walk(node)
                if isinstance(c, ast.Constant) and isinstance(c.value, str) and c.value in known
            ]
    return found


def graph() -> dict[str, set[str]]:
    known = modules()
    return {m: {t for t, _ in imports(p, known) if t != m} for m, p in known.items()}


def test_every_import_points_down_the_layers():
    known = modules()
    upward = []
    for module, path in known.items():
        for target, line in imports(path, known):
            if layer_of(target) > layer_of(module):
                upward.append(f"{path.relative_to(SRC)}:{line}: {module} (layer {layer_of(module)}) imports {target}")
    assert not upward, "imports up the layers:\n" + "\n".join(upward)


def cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in edges.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return out


def test_no_import_circles():
    found = cycles(graph())
    assert not found, f"import circles: {found}"


def test_the_checks_can_fail():
    """The references themselves: an upward import and a circle are found."""
    assert layer_of("vbes.selector.train") > layer_of("vbes.data.store") > layer_of("vbes.config")
    assert layer_of("vbes.commands.data") == len(LAYERS) - 1
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []
    with pytest.raises(AssertionError, match="in no layer"):
        layer_of("elsewhere.module")
