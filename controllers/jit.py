"""The one way this project compiles a per-step kernel: numba, cached on disk where it can be.

``compiled(fn)`` is ``numba.njit(nogil=True)(fn)`` with numba's on-disk cache, made so that it
cannot go stale.  Numba keys a cached function on its own source file only: a kernel that calls
a kernel of another file would keep its old machine code, with the old callee inlined, after
that other file changed.  Here each cached function's key also holds a digest of every compiled
function and intrinsic it calls, directly or through others (:func:`call_tree`): their code
(bytecode, constants, names, nested functions) and the module-level values they read, which
numba freezes into the machine code.  An edit anywhere in the call tree recompiles what
depends on it.

Where numba finds no writable cache location (a read-only install with no writable home, a
sandbox that denies file access) ``compiled`` compiles in memory once per process, instead of
failing at import.  Nothing compiles at import either way: numba compiles on a kernel's first
call.
"""

from __future__ import annotations

import hashlib
import types

import numpy as np
from numba import njit
from numba.core.caching import FunctionCache
from numba.core.dispatcher import Dispatcher

__all__ = ["call_tree", "compiled"]

#: Module-level values numba freezes into a kernel's machine code (the ones a key must see).
_FROZEN = (bool, int, float, complex, str, bytes, tuple, np.ndarray, np.generic)


def _code_objects(code: types.CodeType):
    """``code`` and the code of the functions defined inside it."""
    yield code
    for const in code.co_consts:
        if isinstance(const, types.CodeType):
            yield from _code_objects(const)


def _named_objects(py_func) -> list:
    """What ``py_func``'s code names: its globals, and the attributes it reads off modules it names."""
    names = {name for code in _code_objects(py_func.__code__) for name in code.co_names}
    scope = py_func.__globals__
    found = []
    for name in sorted(names):
        obj = scope.get(name)
        if isinstance(obj, types.ModuleType):
            found.extend((other, getattr(obj, other)) for other in sorted(names) if hasattr(obj, other))
        elif obj is not None:
            found.append((name, obj))
    return found


def _python_function(obj):
    """The Python function behind a compiled function or a numba intrinsic (None for anything else)."""
    fn = obj.py_func if isinstance(obj, Dispatcher) else getattr(obj, "_defn", None)
    return fn if isinstance(fn, types.FunctionType) else None


def call_tree(py_func) -> list:
    """The Python functions of the compiled functions and intrinsics ``py_func`` calls, transitively.

    Read off the code's names as numba resolves them: globals, and ``module.name`` attributes.
    A kernel passed in as an argument is not seen (none is, in this project).
    """
    seen, todo, tree = {py_func}, [py_func], []
    while todo:
        for _, obj in _named_objects(todo.pop()):
            fn = _python_function(obj)
            if fn is not None and fn not in seen:
                seen.add(fn)
                tree.append(fn)
                todo.append(fn)
    return sorted(tree, key=lambda f: (f.__module__, f.__qualname__))


def _digest(functions: list) -> str:
    """sha256 over each function's code and the frozen module-level values it reads."""
    digest = hashlib.sha256()
    for fn in functions:
        digest.update(f"{fn.__module__}.{fn.__qualname__}".encode())
        for code in _code_objects(fn.__code__):
            digest.update(code.co_code)
            digest.update(repr(code.co_names).encode())
            digest.update(repr([c for c in code.co_consts if not isinstance(c, types.CodeType)]).encode())
        for name, obj in _named_objects(fn):
            if isinstance(obj, np.ndarray):
                digest.update(name.encode() + obj.dtype.str.encode() + repr(obj.shape).encode() + obj.tobytes())
            elif isinstance(obj, _FROZEN):
                digest.update(f"{name}={obj!r}".encode())
    return digest.hexdigest()


class _CallTreeCache(FunctionCache):
    """Numba's function cache, its index key extended with the digest of the call tree."""

    def _index_key(self, sig, codegen):
        return (*super()._index_key(sig, codegen), _digest(call_tree(self._py_func)))


def compiled(fn):
    """``fn`` compiled with numba (nopython, GIL released), its machine code cached on disk if possible."""
    dispatcher = njit(nogil=True)(fn)
    try:
        dispatcher._cache = _CallTreeCache(fn)  # what njit(cache=True) does, with the call tree in the key
    except RuntimeError:  # "cannot cache function ...: no locator available"
        pass
    return dispatcher
