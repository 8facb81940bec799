"""The source files of a plug-in controller: its module and what it imports from its own package.

A sweep point's key covers them (:func:`quadsim.experiments.points.point_key`), so a point
flown by a plug-in whose code has changed since is flown again.  The imports are read from
the sources (:mod:`ast`), not executed; a module counts when it belongs to the plug-in's
top-level package (``mypkg`` of ``mypkg.cascade:Cascade``), with every package
``__init__.py`` on its way.  Modules of other packages (numpy, quadsim) are not followed:
quadsim's own code is in the code fingerprint already.
"""

from __future__ import annotations

import ast
import importlib.util
from importlib.metadata import entry_points
from pathlib import Path

from quadsim.scenario.schema import is_plugin
from quadsim.sim.plugins import ENTRY_POINT_GROUP, PLUGIN_PATTERN


def plugin_module(name: str) -> str | None:
    """The module a plug-in name points at (``module:Class`` or an entry point); None for a built-in."""
    if not is_plugin(name):
        return None
    if PLUGIN_PATTERN.match(name):
        return name.split(":")[0]
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        if ep.name == name:
            return ep.value.split(":")[0].strip()
    return None


def _origin(module: str) -> Path | None:
    """The source file of ``module`` (a package's ``__init__.py``), None if not found or not Python source."""
    try:
        spec = importlib.util.find_spec(module)
    except (ImportError, ValueError):  # a parent that is not a package, a bad name
        return None
    if spec is None or not spec.origin or not spec.origin.endswith(".py"):
        return None
    return Path(spec.origin)


def _imported(tree: ast.AST, module: str, is_package: bool) -> set[str]:
    """Every module name an ``import`` or ``from … import`` of ``tree`` may load (relative ones resolved)."""
    package = module if is_package else module.rpartition(".")[0]
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                parts = package.split(".") if package else []
                base = ".".join(parts[: len(parts) - node.level + 1])
                source = f"{base}.{node.module}" if node.module else base
            else:
                source = node.module or ""
            if source:
                names.add(source)
                names.update(f"{source}.{alias.name}" for alias in node.names)  # `from pkg import submodule`
    return names


def _with_parents(module: str) -> list[str]:
    parts = module.split(".")
    return [".".join(parts[: k + 1]) for k in range(len(parts))]


def plugin_sources(name: str) -> list[Path]:
    """The source files of the plug-in ``name`` and of the modules of its top-level package it
    imports, transitively, sorted; empty for a built-in controller or a module not found."""
    module = plugin_module(name)
    if module is None:
        return []
    top = module.split(".")[0]
    seen: set[str] = set()
    files: set[Path] = set()
    todo = _with_parents(module)
    while todo:
        current = todo.pop()
        if current in seen:
            continue
        seen.add(current)
        path = _origin(current)
        if path is None:
            continue
        files.add(path)
        try:
            tree = ast.parse(path.read_bytes(), filename=str(path))
        except (OSError, SyntaxError, ValueError):
            continue
        for imported in _imported(tree, current, path.name == "__init__.py"):
            if imported.split(".")[0] == top:
                todo.extend(m for m in _with_parents(imported) if m not in seen)
    return sorted(files)
