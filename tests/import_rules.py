"""Static import analysis for the dependency test: every import statement of every module (top level,
inside functions, under ``TYPE_CHECKING``), read with ``ast``; the layer rule on full module names; and
the import circles of the module graph, each reported with its path.

A layer is a dotted prefix (``bridge.nodes``); a module belongs to the longest layer naming it. A rule
lists what a layer may import besides itself: a layer, a package or one module (``estimator.belief``).
"""

from __future__ import annotations

import ast
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class Import:
    """``module`` imports ``target`` (a first-party module or package, or a third-party top name)."""

    module: str
    target: str
    line: int

    def __str__(self) -> str:
        return f"{self.module} imports {self.target} (line {self.line})"


def module_files(root: Path, packages: Iterable[str]) -> dict[str, Path]:
    """``{dotted module name: file}`` of every ``.py`` file of ``packages`` under ``root``."""
    out: dict[str, Path] = {}
    for package in packages:
        for path in sorted((root / package).rglob("*.py")):
            parts = path.relative_to(root).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            out[name] = path
    return out


def _resolve(module: str, is_package: bool, node: ast.ImportFrom) -> str:
    if not node.level:
        return node.module or ""
    base = module.split(".") if is_package else module.split(".")[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join([*base, *([node.module] if node.module else [])])


def imports_of(module: str, path: Path, modules: Mapping[str, Path]) -> list[Import]:
    """Every import in ``path``: ``from a.b import c`` names ``a.b.c`` when that is a module, else ``a.b``."""
    tree = ast.parse(path.read_text(), filename=str(path))
    is_package = path.name == "__init__.py"
    out: list[Import] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [Import(module, alias.name, node.lineno) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            source = _resolve(module, is_package, node)
            if source == "__future__":
                continue
            for alias in node.names:
                sub = f"{source}.{alias.name}"
                out.append(Import(module, sub if sub in modules else source, node.lineno))
    return [i for i in out if i.target != module]


def import_graph(root: Path, packages: Iterable[str]) -> list[Import]:
    """Every import of every module of ``packages`` (first-party and third-party targets)."""
    modules = module_files(root, packages)
    return [imp for name, path in modules.items() for imp in imports_of(name, path, modules)]


def _within(name: str, prefix: str) -> bool:
    return name == prefix or name.startswith(prefix + ".")


def layer_of(module: str, layers: Iterable[str]) -> str | None:
    """The longest layer that ``module`` is inside, or None."""
    owners = [layer for layer in layers if _within(module, layer)]
    return max(owners, key=len) if owners else None


def layer_violations(
    imports: Iterable[Import],
    rules: Mapping[str, Iterable[str]],
    first_party: Iterable[str],
    third_party: Mapping[str, Iterable[str]] | None = None,
) -> list[str]:
    """Imports that break ``rules`` ({layer: what it may import}), one line each.

    A first-party target (inside ``first_party``) must be in the importer's own layer or match one
    of its rule's entries; a third-party top name listed in ``third_party`` ({name: the layers that
    may import it}) only from those layers. A module outside every layer is a violation too.
    """
    own = tuple(first_party)
    extern = {k: tuple(v) for k, v in (third_party or {}).items()}
    out: list[str] = []
    for imp in imports:
        layer = layer_of(imp.module, rules)
        if layer is None:
            out.append(f"{imp.module} is in no layer of the rule")
            continue
        if any(_within(imp.target, p) for p in own):
            if not (_within(imp.target, layer) or any(_within(imp.target, a) for a in rules[layer])):
                out.append(f"{imp} breaks the layer rule of {layer}")
            continue
        top = imp.target.split(".")[0]
        if top in extern and not any(_within(imp.module, a) for a in extern[top]):
            out.append(f"{imp}: only {', '.join(extern[top])} may import {top}")
    return sorted(set(out))


def cycles(imports: Iterable[Import]) -> list[list[str]]:
    """The import circles of the graph: one path ``[a, b, ..., a]`` per strongly connected component
    of more than one module (Tarjan), sorted; ``[]`` when the graph has none."""
    graph: dict[str, set[str]] = {}
    for imp in imports:
        graph.setdefault(imp.module, set()).add(imp.target)
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    components: list[set[str]] = []

    def visit(v: str) -> None:  # recursion depth = longest import chain (a few dozen here)
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = set()
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.add(w)
                if w == v:
                    break
            if len(comp) > 1:
                components.append(comp)

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sorted(_path_in(comp, graph) for comp in components)


def _path_in(comp: set[str], graph: Mapping[str, set[str]]) -> list[str]:
    """A closed path through ``comp`` from its smallest name (breadth first: the shortest one)."""
    start = min(comp)
    parent: dict[str, str] = {}
    frontier = [start]
    while frontier:
        nxt = []
        for v in frontier:
            for w in sorted(graph.get(v, set()) & comp):
                if w == start:
                    path = [v]
                    while path[-1] != start:
                        path.append(parent[path[-1]])
                    return [start, *reversed(path[:-1]), start] if v != start else [start, start]
                if w not in parent:
                    parent[w] = v
                    nxt.append(w)
        frontier = nxt
    raise AssertionError(f"no cycle through {start} in its component")  # Tarjan guarantees one
