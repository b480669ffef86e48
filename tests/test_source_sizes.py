"""Small functions and classes: no source function over 60 lines (outside ``mua_bench``, the benchmark
package), no class over 300 lines. ``python tests/test_source_sizes.py`` lists the largest ones."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SOURCE = ("mua_config", "estimator", "mapping", "planner", "bridge", "sim", "mua_bench")
MAX_FUNCTION_LINES = 60
MAX_CLASS_LINES = 300
#: Benchmarks are long scripts of measurements; the function rule leaves them out (the class rule not).
FUNCTION_EXEMPT = ("mua_bench/",)


def sizes() -> list[tuple[str, str, str, int]]:
    """``(kind, path, qualified name, lines)`` of every function and class in the tracked source,
    lines counted from the ``def``/``class`` line (decorators excluded) to the last line of the body."""
    files = subprocess.run(
        ["git", "ls-files", "--", *(f"{p}/*.py" for p in SOURCE)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    ).stdout.split()
    out: list[tuple[str, str, str, int]] = []
    for rel in files:
        tree = ast.parse((ROOT / rel).read_text(), rel)
        _walk(tree, rel, "", out)
    return out


def _walk(node: ast.AST, rel: str, prefix: str, out: list[tuple[str, str, str, int]]) -> None:
    for child in ast.iter_child_nodes(node):
        if isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
            kind = "class" if isinstance(child, ast.ClassDef) else "function"
            name = f"{prefix}{child.name}"
            out.append((kind, rel, name, (child.end_lineno or child.lineno) - child.lineno + 1))
            _walk(child, rel, f"{name}.", out)
        else:
            _walk(child, rel, prefix, out)


def too_long() -> list[str]:
    """One line per function over ``MAX_FUNCTION_LINES`` (outside the exempt folders) or class over
    ``MAX_CLASS_LINES``."""
    bad = []
    for kind, rel, name, n in sizes():
        if kind == "function" and n > MAX_FUNCTION_LINES and not rel.startswith(FUNCTION_EXEMPT):
            bad.append(f"{rel}:{name} is a {n}-line function (at most {MAX_FUNCTION_LINES})")
        if kind == "class" and n > MAX_CLASS_LINES:
            bad.append(f"{rel}:{name} is a {n}-line class (at most {MAX_CLASS_LINES})")
    return bad


def test_no_function_or_class_is_too_long() -> None:
    assert too_long() == []


def test_the_walk_sees_nested_functions_and_methods() -> None:
    found = {(kind, rel, name) for kind, rel, name, _ in sizes()}
    assert ("class", "sim/episode.py", "Episode") in found
    assert ("function", "sim/episode.py", "Episode.iteration") in found
    assert ("function", "sim/experiments.py", "run_experiment.tick") in found  # a closure


if __name__ == "__main__":
    rows = sorted(sizes(), key=lambda r: -r[3])
    for kind, rel, name, n in rows[: int(sys.argv[1]) if len(sys.argv) > 1 else 25]:
        print(f"{n:5d}  {kind:8s}  {rel}:{name}")
    print("\n".join(too_long()) or "none too long")
