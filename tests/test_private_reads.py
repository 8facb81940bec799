"""Nothing reads a private attribute across modules (issue 23, item 1).

Every module of ``quadsim/`` and ``controllers/`` is parsed; an attribute access ``x._name``
(one leading underscore, not a dunder) on anything but ``self`` or ``cls`` must name an
attribute that the same module defines (assigns, or declares as a function, class or class
attribute).  A module hands another what it needs through a public method or property.
"""

from __future__ import annotations

import ast
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
ROOTS = ("quadsim", "controllers")

# Third-party private names that cannot be avoided, each with its reason.
ALLOWED = {
    "_address",  # MuJoCo's MjModel/MjData hold their C struct's address only here; the compiled loop steps it
}


def _private(name: str) -> bool:
    return name.startswith("_") and not name.startswith("__")


def _defined(tree: ast.AST) -> set[str]:
    """Private names the module defines: assigned attributes, functions, classes, class attributes, globals."""
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and isinstance(node.ctx, (ast.Store, ast.Del)):
            names.add(node.attr)
        elif isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            names.add(node.name)
        elif isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store):
            names.add(node.id)
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            names.add(node.target.id)
        elif isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "setattr":
            if len(node.args) > 1 and isinstance(node.args[1], ast.Constant) and isinstance(node.args[1].value, str):
                names.add(node.args[1].value)
    return {n for n in names if _private(n)}


def _private_reads(path: Path, label: str) -> list[str]:
    """``label:line: .name`` for each private attribute the module reads but does not define,
    and for each private name it imports from another module."""
    tree = ast.parse(path.read_text(), filename=str(path))
    own = _defined(tree)
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module != "__future__":
            found += [f"{label}:{node.lineno}: import {a.name}" for a in node.names if _private(a.name)]
        if not (isinstance(node, ast.Attribute) and _private(node.attr)):
            continue
        if isinstance(node.value, ast.Name) and node.value.id in ("self", "cls"):
            continue
        if node.attr not in own and node.attr not in ALLOWED:
            found.append(f"{label}:{node.lineno}: .{node.attr}")
    return found


def test_no_private_attribute_is_read_across_modules():
    paths = [path for root in ROOTS for path in sorted((REPO / root).rglob("*.py"))]
    found = [hit for path in paths for hit in _private_reads(path, str(path.relative_to(REPO)))]
    assert not found, "private attributes read across modules:\n" + "\n".join(found)


def test_the_scan_sees_a_private_read(tmp_path):
    """The scan flags ``o._b`` and ``from m import _f``; it passes ``self._c`` and a name the module assigns."""
    module = tmp_path / "m.py"
    module.write_text("from m2 import _f\nclass A:\n    def f(self, o):\n        self._a = 1\n        return o._a, o._b, self._c\n")
    assert [hit.split(": ", 1)[1] for hit in _private_reads(module, "m.py")] == ["import _f", "._b"]
