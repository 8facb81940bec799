"""Imports only go down: every module of the package in its layer, read from the source.

The layers, bottom to top (README.md, "Architecture"):

0. ``quadsim.controllers`` (the model-free side) and the bare ``quadsim`` package
1. base utilities: ``quadsim.errors``, ``quadsim.resources``, ``quadsim.progress``, ``quadsim.atomic``
2. ``quadsim.sim``: physics, plants, effects, the closed loop, the log's arrays
3. ``quadsim.scenario``: schema, loading, overrides, checks
4. ``quadsim.assembly``: a Scenario → the frozen run specification and the run's objects
5. ``quadsim.output``: metrics, fault detection, figures, render, video
6. ``quadsim.learning``
7. ``quadsim.run``: one run end to end
8. ``quadsim.experiments``, ``quadsim.envs`` (the reinforcement-learning environments)
9. ``quadsim.api``, ``quadsim.cli``

A module may import its own layer and the layers below.  Every import counts, at module
level, inside a function or under ``TYPE_CHECKING``: none may go up, and no two modules (nor
two packages) may import each other, directly or round a longer cycle.  Inside a function a
module imports only heavy optional dependencies (:data:`LAZY_THIRD_PARTY`) or the standard
library; the entry points (:data:`LAZY_ENTRY_POINTS`) import anything inside their functions,
so that a command loads what it runs and nothing else.
"""

from __future__ import annotations

import ast
import sys
from collections import defaultdict
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

#: (module prefix, layer); the longest matching prefix decides.
LAYERS = {
    "quadsim": 0,
    "quadsim.controllers": 0,
    "quadsim.errors": 1,
    "quadsim.resources": 1,
    "quadsim.progress": 1,
    "quadsim.atomic": 1,
    "quadsim.sim": 2,
    "quadsim.scenario": 3,
    "quadsim.assembly": 4,
    "quadsim.output": 5,
    "quadsim.learning": 6,
    "quadsim.run": 7,
    "quadsim.experiments": 8,
    "quadsim.envs": 8,
    "quadsim.api": 9,
    "quadsim.cli": 9,
    "quadsim.commands": 9,
}
#: third-party packages a function may import where it needs them (heavy, and optional for most runs)
LAZY_THIRD_PARTY = {"matplotlib", "dask", "distributed", "OpenGL", "mediapy", "pyarrow", "zenoh"}
#: modules that import quadsim modules inside their functions: the commands and the API load what they run
LAZY_ENTRY_POINTS = {"quadsim", "quadsim.cli", "quadsim.commands", "quadsim.api"}


def module_files() -> dict[str, Path]:
    """Every module of the package by import name (``controllers/`` installs as ``quadsim.controllers``)."""
    mods = {}
    for root, name in ((REPO / "quadsim", "quadsim"), (REPO / "controllers", "quadsim.controllers")):
        for path in root.rglob("*.py"):
            parts = [name, *path.relative_to(root).with_suffix("").parts]
            if parts[-1] == "__init__":
                parts = parts[:-1]
            mods[".".join(parts)] = path
    return mods


def layer(module: str) -> int:
    parts = module.split(".")
    for k in range(len(parts), 0, -1):
        prefix = ".".join(parts[:k])
        if prefix in LAYERS:
            return LAYERS[prefix]
    raise KeyError(f"{module} is in no layer: add it to LAYERS (and to README.md's architecture)")


def _function_nodes(tree: ast.AST) -> set[int]:
    """ids of the import nodes inside a function body."""
    inside = set()
    for fn in ast.walk(tree):
        if isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
            inside.update(id(n) for n in ast.walk(fn) if isinstance(n, (ast.Import, ast.ImportFrom)))
    return inside


def imports(module: str, path: Path, mods: dict[str, Path]) -> list[tuple[str, bool, int]]:
    """``(imported name, inside a function, line)`` for every import statement of one module.

    ``from a import b`` names ``a.b`` where that is a module, else ``a``; relative imports are resolved.
    """
    tree = ast.parse(path.read_text(), str(path))
    lazy = _function_nodes(tree)
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            names = [f"{target}.{a.name}" if f"{target}.{a.name}" in mods else target for a in node.names]
        else:
            continue
        found += [(name, id(node) in lazy, node.lineno) for name in dict.fromkeys(names)]
    return found


def _owner(name: str, mods: dict[str, Path]) -> str | None:
    """The package module an imported name belongs to (``quadsim.sim.team.Team`` → ``quadsim.sim.team``)."""
    while name and name not in mods:
        name = name.rpartition(".")[0]
    return name or None


def graph() -> tuple[dict[str, set[str]], list[str]]:
    """Module → the package modules it imports, and every misplaced function-level import."""
    mods = module_files()
    edges: dict[str, set[str]] = defaultdict(set)
    lazy_errors = []
    stdlib = set(sys.stdlib_module_names)
    for module, path in mods.items():
        for name, inside, line in imports(module, path, mods):
            target = _owner(name, mods) if name.split(".")[0] == "quadsim" else None
            if target is not None and target != module:
                edges[module].add(target)
            if not inside:
                continue
            root = name.split(".")[0]
            if module in LAZY_ENTRY_POINTS or (target is None and (root in stdlib or root in LAZY_THIRD_PARTY)):
                continue
            lazy_errors.append(f"{path.relative_to(REPO)}:{line}: import {name} inside a function")
    return edges, lazy_errors


def _package(module: str) -> str:
    """The package a module counts in for the package cycles: ``quadsim.sim.plants.base`` → ``quadsim.sim``."""
    return ".".join(module.split(".")[:2])


def cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one node (Tarjan), each sorted."""
    index, low, stack, on, out = {}, {}, [], set(), []
    counter = [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(edges.get(v, ())):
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

    sys.setrecursionlimit(max(10_000, sys.getrecursionlimit()))
    for v in sorted(set(edges) | {w for ws in edges.values() for w in ws}):
        if v not in index:
            visit(v)
    return out


def test_every_module_has_a_layer():
    missing = []
    for module in module_files():
        try:
            layer(module)
        except KeyError as exc:
            missing.append(str(exc))
    assert missing == [], "\n".join(missing)


def test_imports_only_go_down():
    edges, _ = graph()
    up = [
        f"{a} (layer {layer(a)}) imports {b} (layer {layer(b)})"
        for a, bs in sorted(edges.items())
        for b in sorted(bs)
        if layer(b) > layer(a)
    ]
    assert up == [], "\n".join(up)


def test_no_cycle_between_modules():
    found = cycles(graph()[0])
    assert found == [], "\n".join(" <-> ".join(c) for c in found)


def test_no_cycle_between_packages():
    packages: dict[str, set[str]] = defaultdict(set)
    for a, bs in graph()[0].items():
        for b in bs:
            if _package(a) != _package(b):
                packages[_package(a)].add(_package(b))
    found = cycles(packages)
    assert found == [], "\n".join(" <-> ".join(c) for c in found)


def test_function_level_imports_are_only_for_heavy_optional_dependencies():
    _, lazy = graph()
    assert lazy == [], "\n".join(lazy)


def test_the_scanner_sees_what_it_should(tmp_path):
    """A function-level import, a TYPE_CHECKING import and a relative import all count."""
    source = (
        "from typing import TYPE_CHECKING\n"
        "from . import base\n"
        "if TYPE_CHECKING:\n"
        "    from quadsim.scenario import Scenario\n"
        "def f():\n"
        "    from quadsim.output import metrics\n"
        "    import json\n"
    )
    path = tmp_path / "fake.py"
    path.write_text(source)
    mods = {"quadsim.sim.fake": path, "quadsim.sim.base": path, "quadsim.scenario": path, "quadsim.output.metrics": path}
    found = imports("quadsim.sim.fake", path, mods)
    assert [(name, inside) for name, inside, _ in found] == [
        ("typing", False),
        ("quadsim.sim.base", False),
        ("quadsim.scenario", False),
        ("quadsim.output.metrics", True),
        ("json", True),
    ]
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert layer("quadsim.sim.plants.base") == 2 and layer("quadsim.controllers.irl") == 0


def test_no_two_modules_share_a_name():
    """One name per module across the package (``controllers/`` included): a name says which one."""
    seen: dict[str, list[str]] = defaultdict(list)
    for module, path in module_files().items():
        if path.name != "__init__.py":
            seen[path.stem].append(module)
    shared = {name: mods for name, mods in seen.items() if len(mods) > 1}
    assert shared == {}, shared


def test_readme_writes_the_same_layer_order():
    """README.md's architecture section names the layers in the order of :data:`LAYERS`."""
    text = (REPO / "README.md").read_text()
    section = text[text.index("## Architecture") :]
    line = section[section.index("`controllers` (model-free") :]
    line = line[: line.index("`cli`") + len("`cli`")]
    written = line.replace("\n", " ").split("`")[1::2]
    layer_of = {name.removeprefix("quadsim."): value for name, value in LAYERS.items() if name != "quadsim"}
    ranks = [layer_of[name] for name in written]
    assert ranks == sorted(ranks), list(zip(written, ranks))
    assert set(written) == set(layer_of), set(layer_of) ^ set(written)
