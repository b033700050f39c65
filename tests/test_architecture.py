"""The layering of docs/ARCHITECTURE.md holds: imports only run downwards, there is no import cycle
between qdot's modules, and no module builds a path outside the installed package.

Every module under ``qdot/`` is parsed with ``ast``; every ``import`` and ``from ... import`` in it,
at the top level or inside a function, is an edge. ``from qdot.x import y`` is an edge to
``qdot.x.y`` when that is a module, else to ``qdot.x``. A package's ``__init__`` is the node of the
package's own name. Importing a submodule also runs its parent's ``__init__``; that implicit step
is not an edge (it would put every package in a cycle with its own modules)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1] / "qdot"

pytestmark = pytest.mark.fast


def _modules() -> dict[str, Path]:
    out = {}
    for path in sorted(ROOT.rglob("*.py")):
        rel = path.relative_to(ROOT.parent).with_suffix("")
        parts = list(rel.parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


MODULES = _modules()


def _resolve(name: str) -> str | None:
    """The qdot module a dotted name refers to (the longest known prefix)."""
    parts = name.split(".")
    for n in range(len(parts), 0, -1):
        cand = ".".join(parts[:n])
        if cand in MODULES:
            return cand
    return None


def _edges(module: str, path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), str(path))
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name == "qdot" or alias.name.startswith("qdot."):
                    out.add(_resolve(alias.name))
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                src = ".".join(base + ([node.module] if node.module else []))
            else:
                src = node.module or ""
            if not (src == "qdot" or src.startswith("qdot.")):
                continue
            for alias in node.names:
                target = f"{src}.{alias.name}"
                out.add(target if target in MODULES else _resolve(src))
    out.discard(None)
    out.discard(module)
    return out


GRAPH = {m: _edges(m, p) for m, p in MODULES.items()}


def _in(module: str, layer: str) -> bool:
    return module == layer or module.startswith(layer + ".")


def _violations(layer: str, forbidden: tuple[str, ...]) -> list[str]:
    return sorted(f"{m} -> {t}" for m, targets in GRAPH.items() if _in(m, layer)
                  for t in targets if any(_in(t, f) for f in forbidden))


RULES = {
    "qdot.data": ("qdot.agents", "qdot.training", "qdot.behaviour", "qdot.experiments", "qdot.cli"),
    "qdot.networks": ("qdot.agents", "qdot.training", "qdot.behaviour", "qdot.experiments", "qdot.data",
                      "qdot.cli"),
    "qdot.agents": ("qdot.training", "qdot.behaviour", "qdot.experiments", "qdot.cli"),
    "qdot.training": ("qdot.experiments", "qdot.behaviour", "qdot.cli"),
}


def test_the_graph_was_read():
    assert "qdot.cli" in GRAPH and "qdot.errors" in GRAPH and len(GRAPH) > 30
    assert any(_in(t, "qdot.training") for t in GRAPH["qdot.cli"]) or any(
        "qdot.training" in t for t in GRAPH["qdot.cli"])


@pytest.mark.parametrize("layer", sorted(RULES))
def test_no_import_runs_back_up(layer):
    assert _violations(layer, RULES[layer]) == []


@pytest.mark.parametrize("leaf", ["qdot.envs", "qdot.errors", "qdot._version", "qdot.xla"])
def test_leaves_import_only_errors(leaf):
    assert leaf in MODULES, f"{leaf} is missing"
    bad = sorted(f"{m} -> {t}" for m, targets in GRAPH.items() if _in(m, leaf)
                 for t in targets if not (_in(t, leaf) or t == "qdot.errors"))
    assert bad == []


def _cycles() -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []
    counter = [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(GRAPH.get(v, ())):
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

    for v in sorted(GRAPH):
        if v not in index:
            visit(v)
    return out


def test_no_import_cycle():
    assert _cycles() == []


def test_no_path_outside_the_package():
    bad = []
    for module, path in MODULES.items():
        tree = ast.parse(path.read_text(), str(path))
        docstrings = {id(n.value) for n in ast.walk(tree) if isinstance(n, ast.Expr)
                      and isinstance(n.value, ast.Constant)}
        for node in ast.walk(tree):
            if isinstance(node, ast.Subscript) and isinstance(node.value, ast.Attribute) \
                    and node.value.attr == "parents" and isinstance(node.slice, ast.Constant) \
                    and isinstance(node.slice.value, int) \
                    and not path.resolve().parents[node.slice.value].is_relative_to(ROOT):
                bad.append(f"{module}:{node.lineno} parents[{node.slice.value}]")
            if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docstrings \
                    and "benchmarks/" in node.value:
                bad.append(f"{module}:{node.lineno} {node.value!r}")
    assert bad == []
