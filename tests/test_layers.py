"""The package's layering (``docs/design.md``, "Layers"): no import cycle, no import upwards.

Every ``import`` in every module counts, also those inside functions and under
``TYPE_CHECKING``: a lazy import is still a dependency.
"""

from __future__ import annotations

import ast
from pathlib import Path

import jaxmtt

ROOT = Path(jaxmtt.__file__).resolve().parent

#: Layer of each top-level module or subpackage, lowest first (``docs/design.md``).
LAYER = {
    "types": 0,
    "utils": 0,
    "config": 1,
    "numbers": 1,
    "models": 1,
    "world": 2,
    "sensors": 2,
    "filters": 2,
    "tracks": 3,
    "consensus": 3,
    "search": 3,
    "metrics": 3,
    "fleet": 4,
    "planning": 5,
    "sim": 6,
    "experiments": 7,
    "plots": 7,
    "cli": 8,
    "__main__": 9,
}


def _modules() -> dict[str, Path]:
    out = {}
    for path in ROOT.rglob("*.py"):
        parts = ("jaxmtt", *path.relative_to(ROOT).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


def _imports(modules: dict[str, Path]) -> dict[str, set[str]]:
    graph: dict[str, set[str]] = {m: set() for m in modules}
    for name, path in modules.items():
        package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom):
                if node.level:
                    base = package.split(".")[: len(package.split(".")) - node.level + 1]
                    mod = ".".join(base + ([node.module] if node.module else []))
                else:
                    mod = node.module or ""
                targets = [mod, *(f"{mod}.{a.name}" for a in node.names)]
            elif isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            else:
                continue
            graph[name] |= {t for t in targets if t in modules and t != name}
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    found = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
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
                found.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def _layer(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else None


def test_every_module_has_a_layer():
    missing = {_layer(m) for m in _modules()} - set(LAYER) - {None}
    assert not missing, f"add to LAYER (and to docs/design.md): {sorted(missing)}"


def test_no_import_cycle():
    assert _cycles(_imports(_modules())) == []


def test_no_import_from_a_lower_layer_to_a_higher_one():
    upward = [
        (a, b)
        for a, targets in _imports(_modules()).items()
        for b in targets
        if _layer(a) and _layer(b) and LAYER[_layer(b)] > LAYER[_layer(a)]
    ]
    assert upward == []


def test_the_walk_finds_cycles_and_lazy_imports():
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert _cycles(graph) == [["a", "b", "c"]]
    lazy = _imports(_modules())["jaxmtt.experiments.executor"]  # imports inside functions
    assert "jaxmtt.experiments.program_cache" in lazy and "jaxmtt.sim.closed_loop" in lazy
