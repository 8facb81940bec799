"""Nothing reads a private attribute across modules (issue 23, item 1).

Every module of ``quadsim/`` and ``controllers/`` is parsed; an attribute access ``x._name``
(one leading underscore, not a dunder) on anything but ``self`` or ``cls``, read or written,
must name an attribute that the same module defines (assigns on ``self``/``cls``, or declares
as a function, class or class attribute), and no module imports another's private name.  A
module hands another what it needs through a public method or property.
"""

from __future__ import annotations

import ast
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
ROOTS = ("quadsim", "controllers")

# Third-party private names that cannot be avoided, each with its reason.
ALLOWED = {
    "_address",  # MuJoCo's MjModel/MjData hold their C struct's address only here; the compiled loop steps it
    "_cache",  # numba's Dispatcher takes its disk cache only here; controllers/jit.py puts the call tree in its key
    "_load_index",  # numba's cache index has no public reader or writer: jit.py prunes stale entries through these
    "_save_index",
}


def _private(name: str) -> bool:
    return name.startswith("_") and not name.startswith("__")


def _own(node: ast.AST) -> bool:
    return isinstance(node, ast.Name) and node.id in ("self", "cls")


def _defined(tree: ast.AST) -> set[str]:
    """Private names the module defines: ``self._x`` / ``cls._x`` assigned, functions, classes,
    names assigned at module or class level (a write to ``other._x`` defines nothing)."""
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and isinstance(node.ctx, (ast.Store, ast.Del)) and _own(node.value):
            names.add(node.attr)
        elif isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            names.add(node.name)
        elif isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store):
            names.add(node.id)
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
        if _own(node.value):
            continue
        if node.attr not in own and node.attr not in ALLOWED:
            found.append(f"{label}:{node.lineno}: .{node.attr}")
    return found


def test_no_private_attribute_is_read_across_modules():
    paths = [path for root in ROOTS for path in sorted((REPO / root).rglob("*.py"))]
    found = [hit for path in paths for hit in _private_reads(path, str(path.relative_to(REPO)))]
    assert not found, "private attributes read across modules:\n" + "\n".join(found)


def test_the_scan_sees_a_private_read(tmp_path):
    """The scan flags ``o._b``, a write ``o._d = …`` and ``from m import _f``; it passes ``self._c`` and
    ``o._a`` where the module defines ``_a``."""
    module = tmp_path / "m.py"
    module.write_text("from m2 import _f\nclass A:\n    def f(self, o):\n        self._a = o._d = 1\n        return o._a, o._b, self._c\n")
    hits = sorted(hit.split(": ", 1)[1] for hit in _private_reads(module, "m.py"))
    assert hits == ["._b", "._d", "import _f"]
