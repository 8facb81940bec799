"""A compiled kernel's machine code for fixed argument types, called without numba's typing of each call.

Numba's dispatcher types every argument of every call to pick the compiled overload.  For an
array or a plain tuple that is a fast lookup in C; a NamedTuple goes through numba's Python-level
``typeof``, field by field, which costs more than the kernel itself for a small team.  A caller
whose argument types never change between calls (a controller's plan of NamedTuples, its
measurement buffers) takes the overload at its first call, :func:`call_and_bind`, and calls it directly: each
call then only unboxes its arguments.
"""

from __future__ import annotations

from typing import Any, Callable

import numpy as np
from numba import typeof

__all__ = ["call_and_bind", "c_float64"]


def call_and_bind(dispatcher, *args) -> tuple[Any, Callable]:
    """Call ``dispatcher`` on ``args`` (numba types them and compiles, or loads from its cache, the
    overload), and return the result with that overload.  Every later call of the overload must pass
    arguments of exactly these types: it unboxes them as it was compiled for, without checking."""
    result = dispatcher(*args)
    try:
        return result, dispatcher.get_overload(tuple(typeof(a) for a in args))
    except KeyError:  # numba took an overload of other, convertible types: let it choose each time
        return result, dispatcher


def c_float64(a) -> np.ndarray:
    """``a`` as a C-contiguous float64 array, without a copy when it is one (the layout a bound
    overload of such an argument was compiled for)."""
    if type(a) is np.ndarray and a.dtype == np.float64 and a.flags.c_contiguous:
        return a
    return np.ascontiguousarray(a, dtype=np.float64)
