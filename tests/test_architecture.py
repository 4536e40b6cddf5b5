"""The house rules of the package's own imports: no circles, layers that only look down, no private names
across modules, and a reason beside every import made inside a function."""

from __future__ import annotations

import ast
from pathlib import Path

import networkx as nx
import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "gnncoord"

#: Modules below the solvers: the instance model, dynamics, graph shapes and generators, and infrastructure
#: without domain knowledge (files, the executor, the argument layer).
CORE = {"gnncoord", "gnncoord.instance", "gnncoord.dynamics", "gnncoord.graphs",
        "gnncoord.generator", "gnncoord.families", "gnncoord.seed_distribution", "gnncoord.reward", "gnncoord.files",
        "gnncoord.arrays", "gnncoord.disjoint_sets", "gnncoord.threads", "gnncoord.allocator", "gnncoord.render",
        "gnncoord.executor", "gnncoord.arguments"}


def layer(module: str) -> int:
    """core 0 -> solvers 1 -> environments, policy and labelled data 2 -> training and the seed's learners 3
    -> registry, evaluation and commands 4."""
    if module in CORE:
        return 0
    if module.startswith("gnncoord.solvers"):
        return 1
    if module.startswith(("gnncoord.envs", "gnncoord.policy", "gnncoord.datasets", "gnncoord.hard_datasets",
                              "gnncoord.bench_suite")):
        return 2
    if module.startswith(("gnncoord.training", "gnncoord.seed_learners")):
        return 3
    return 4


def module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports():
    """``(importer, imported module, imported name or None, line, inside a function)`` for every import of a
    gnncoord module by a gnncoord module."""
    modules = {module_name(p): p for p in PACKAGE.rglob("*.py")}
    found = []
    for name, path in modules.items():
        package = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
        tree = ast.parse(path.read_text())
        nested = {id(n) for f in ast.walk(tree) if isinstance(f, (ast.FunctionDef, ast.AsyncFunctionDef))
                  for n in ast.walk(f)}
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                targets = [(a.name, None) for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = ".".join(package[: len(package) - node.level + 1] + [node.module or ""]) if node.level \
                    else node.module or ""
                base = base.rstrip(".")
                targets = [(f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base, a.name) for a in node.names]
            else:
                continue
            for target, imported in targets:
                if target.split(".")[0] != "gnncoord":
                    continue
                while target not in modules and "." in target:
                    target = target.rsplit(".", 1)[0]
                if target != name:
                    found.append((name, target, imported, node.lineno, id(node) in nested))
    return modules, found


def test_no_import_circles():
    _, found = imports()
    graph = nx.DiGraph((a, b) for a, b, *_ in found)
    circles = [sorted(c) for c in nx.strongly_connected_components(graph) if len(c) > 1]
    assert circles == []


def test_layers_only_look_down():
    _, found = imports()
    upward = sorted({(a, b) for a, b, *_ in found if layer(b) > layer(a)})
    assert upward == []


def test_no_private_names_across_modules():
    _, found = imports()
    private = [(a, b, name) for a, b, name, *_ in found
               if name and name.startswith("_") and not name.startswith("__")]
    assert private == []


@pytest.mark.parametrize("path", sorted(PACKAGE.rglob("*.py")), ids=lambda p: str(p.relative_to(PACKAGE)))
def test_every_import_inside_a_function_says_why(path):
    """A lazy import keeps start-up fast (torch, matplotlib, Ray, OR-Tools, a command's own modules); the
    reason stands on the line or on a comment line above its block."""
    lines = path.read_text().splitlines()
    tree = ast.parse("\n".join(lines))
    silent = []
    for function in ast.walk(tree):
        if not isinstance(function, (ast.FunctionDef, ast.AsyncFunctionDef)):
            continue
        for node in ast.walk(function):
            if not isinstance(node, (ast.Import, ast.ImportFrom)):
                continue
            k = node.lineno - 1
            explained = "#" in lines[k]
            while not explained and k > 0:
                k -= 1
                text = lines[k].strip()
                if text.startswith("#"):
                    explained = True
                elif not (text.startswith(("import ", "from ")) or text == ""):
                    break
            if not explained:
                silent.append(f"line {node.lineno}: {lines[node.lineno - 1].strip()}")
    assert silent == []


def test_every_module_opens_with_a_docstring():
    missing = [str(p.relative_to(PACKAGE)) for p in PACKAGE.rglob("*.py") if not ast.get_docstring(ast.parse(p.read_text()))]
    assert missing == []
