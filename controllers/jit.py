"""The one way this project compiles a per-step kernel: numba, cached on disk where it can be.

``compiled(fn)`` is ``numba.njit(cache=True, nogil=True)(fn)``; where numba finds no writable
cache location (a read-only install with no writable home, a sandbox that denies file access)
it falls back to compiling in memory once per process, instead of failing at import.  Nothing
compiles at import either way: numba compiles on a kernel's first call.
"""

from __future__ import annotations

from numba import njit

__all__ = ["compiled"]


def compiled(fn):
    """``fn`` compiled with numba (nopython, GIL released), its machine code cached on disk if possible."""
    try:
        return njit(cache=True, nogil=True)(fn)
    except RuntimeError:  # "cannot cache function ...: no locator available"
        return njit(nogil=True)(fn)
