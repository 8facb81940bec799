"""The one way this project compiles a per-step kernel: numba, cached on disk where it can be.

``compiled(fn)`` is ``numba.njit(nogil=True)(fn)`` with numba's on-disk cache, made so that it
cannot go stale.  Numba keys a cached function on its own source file only: a kernel that calls
a kernel of another file would keep its old machine code, with the old callee inlined, after
that other file changed.  Here each cached function's key also holds a digest of every compiled
function and intrinsic it calls, directly or through others (:func:`call_tree`): their code
(bytecode, constants, names, nested functions) and the module-level values they read, which
numba freezes into the machine code.  An edit anywhere in the call tree recompiles what
depends on it.

Each edit leaves entries that no key can hit again (an older digest, an older source file, a
function that moved to another line): saving a new entry deletes them (:meth:`_CallTreeCache.prune`).

Where numba finds no writable cache location (a read-only install with no writable home, a
sandbox that denies file access) ``compiled`` compiles in memory once per process, instead of
failing at import.  Nothing compiles at import either way: numba compiles on a kernel's first
call, and :func:`watch_compiles`, :func:`compile_seconds` and :class:`Stopwatch` say when and for
how long, so that a run can state the compile step and time its loop without it.
"""

from __future__ import annotations

import hashlib
import os
import re
import threading
import time
import types
from contextlib import contextmanager

import numpy as np
from numba import njit
from numba.core import event
from numba.core.caching import FunctionCache
from numba.core.dispatcher import Dispatcher
from numba.extending import overload
from numba.np import arrayobj

__all__ = ["Stopwatch", "call_tree", "compile_seconds", "compiled", "watch_compiles"]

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
    """Numba's function cache, its index key extended with the digest of the call tree; stale entries pruned."""

    def _index_key(self, sig, codegen):
        return (*super()._index_key(sig, codegen), _digest(call_tree(self._py_func)))

    def _save_overload(self, sig, data):
        super()._save_overload(sig, data)
        if self._enabled:
            self.prune(self._index_key(sig, data.codegen))

    def prune(self, key) -> None:
        """Delete the entries that ``key``, just saved, makes unreachable.

        * index entries of the same signature and machine under another key (older code or an
          older call tree), and their data files;
        * data files the index does not name, older than the source file (numba restarts the
          index when its source file changes and leaves the old files);
        * the index and data files of this function at another line of its file (it moved).

        Nothing that another process could be writing for the same code is touched.
        """
        cache_file = self._cache_file
        folder = self._cache_path
        entries = cache_file._load_index()
        stale = [k for k in entries if k[:2] == key[:2] and k != key]
        for k in stale:
            _remove(os.path.join(folder, entries.pop(k)))
        if stale:
            cache_file._save_index(entries)
        base = self._impl.filename_base
        function, _, tail = base.rpartition("-")  # "<module>.<qualname>", "<line>.pyXY<abiflags>"
        line, _, python = tail.partition(".")
        try:
            names = os.listdir(folder)
            source_time = os.stat(self._py_func.__code__.co_filename).st_mtime
        except OSError:
            return
        ours = re.compile(re.escape(function) + r"-(\d+)\." + re.escape(python) + r"\.(?:\d+\.nbc|nbi)")
        named = set(entries.values())
        for name in names:
            match = ours.fullmatch(name)
            if match is None:
                continue
            path = os.path.join(folder, name)
            if match.group(1) != line:
                _remove(path)
            elif name.endswith(".nbc") and name not in named and _mtime(path) < source_time:
                _remove(path)


def _remove(path: str) -> None:
    try:
        os.remove(path)
    except OSError:
        pass


def _mtime(path: str) -> float:
    try:
        return os.stat(path).st_mtime
    except OSError:
        return float("inf")


def compiled(fn):
    """``fn`` compiled with numba (nopython, GIL released), its machine code cached on disk if possible."""
    dispatcher = njit(nogil=True)(fn)
    try:
        dispatcher._cache = _CallTreeCache(fn)  # what njit(cache=True) does, with the call tree in the key
    except RuntimeError:  # "cannot cache function ...: no locator available"
        pass
    return dispatcher


# --- how long compiling takes -------------------------------------------------------------


class _CompileClock(event.Listener):
    """Seconds each thread spends in numba's compiler (compiling, or loading from the disk cache).

    Counted on numba's compiler lock, outermost hold only; ``numba:compile`` (a cache miss)
    additionally calls the watchers of :func:`watch_compiles` for each outermost compilation.
    """

    def __init__(self):
        self.local = threading.local()
        self.watchers: list = []

    def _state(self):
        local = self.local
        if not hasattr(local, "seconds"):
            local.seconds, local.held, local.since, local.compiling = 0.0, 0, 0.0, 0
        return local

    def on_start(self, ev):
        local = self._state()
        if ev.kind == "numba:compiler_lock":
            if local.held == 0:
                local.since = time.perf_counter()
            local.held += 1
        else:
            if local.compiling == 0:
                for start, _ in self.watchers:
                    start(_compiled_name(ev))
            local.compiling += 1

    def on_end(self, ev):
        local = self._state()
        if ev.kind == "numba:compiler_lock":
            local.held -= 1
            if local.held == 0:
                local.seconds += time.perf_counter() - local.since
        else:
            local.compiling -= 1
            if local.compiling == 0:
                for _, end in self.watchers:
                    end(_compiled_name(ev))


def _compiled_name(ev) -> str:
    """The qualified name of the function a ``numba:compile`` event compiles."""
    fn = getattr((ev.data or {}).get("dispatcher"), "py_func", None)
    return getattr(fn, "__qualname__", "?")


_CLOCK = _CompileClock()
event.register("numba:compiler_lock", _CLOCK)
event.register("numba:compile", _CLOCK)


def compile_seconds() -> float:
    """Seconds this thread has spent in numba's compiler so far (compiling or loading cached code)."""
    return _CLOCK._state().seconds


class Stopwatch:
    """Wall-clock seconds since it was made, less the time this thread spent compiling kernels.

    ``clock = Stopwatch(); ...; clock()`` times a loop alone, whichever kernels it compiled on
    its first calls.
    """

    def __init__(self):
        self.start, self.compiling = time.perf_counter(), compile_seconds()

    def __call__(self) -> float:
        return time.perf_counter() - self.start - (compile_seconds() - self.compiling)


@contextmanager
def watch_compiles(on_start, on_end):
    """Call ``on_start(name)`` and ``on_end(name)`` around each outermost compilation (a cache miss).

    ``name`` is the compiled function's qualified name; the kernels it calls compile inside it.
    """
    watcher = (on_start, on_end)
    _CLOCK.watchers.append(watcher)
    try:
        yield
    finally:
        _CLOCK.watchers.remove(watcher)


# --- a failed slice assignment's message ----------------------------------------------------
# Numba's CPU target formats both shapes into the ValueError of a slice assignment whose sizes
# differ; that formatting compiles ~50 string functions into every kernel that assigns an array
# to a slice, and into each caller it is inlined into again (about a fifth of the compile time of
# the compiled loop).  The error is the same ValueError with numba's generic message.


def _slice_sizes_differ(src_shapes, index_shape):  # pragma: no cover - numba calls its overload
    raise NotImplementedError


@overload(_slice_sizes_differ)
def _slice_sizes_differ_impl(src_shapes, index_shape):
    def impl(src_shapes, index_shape):
        raise ValueError("cannot assign slice from input of different size")

    return impl


arrayobj.raise_with_shape_context = _slice_sizes_differ
