"""A compiled kernel's machine code for fixed argument types, called without numba's typing of each call.

Numba's dispatcher types every argument of every call to pick the compiled overload.  For an
array or a plain tuple that is a fast lookup in C; a NamedTuple goes through numba's Python-level
``typeof``, field by field, which costs more than the kernel itself for a small team.  A caller
whose argument types never change between calls (a controller's plan of NamedTuples, its
measurement buffers) takes the overload once, :func:`entry_point`, and calls it directly: each
call then only unboxes its arguments.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
from numba import typeof

__all__ = ["entry_point", "c_float64"]


def entry_point(dispatcher, *args) -> Callable:
    """The compiled overload of ``dispatcher`` for the numba types of ``args`` (compiled, or loaded
    from numba's cache, if need be).  Every later call must pass arguments of exactly these types:
    the overload unboxes them as it was compiled for, without checking."""
    return dispatcher.compile(tuple(typeof(a) for a in args))


def c_float64(a) -> np.ndarray:
    """``a`` as a C-contiguous float64 array, without a copy when it is one (the layout an
    :func:`entry_point` of such an argument was compiled for)."""
    if type(a) is np.ndarray and a.dtype == np.float64 and a.flags.c_contiguous:
        return a
    return np.ascontiguousarray(a, dtype=np.float64)
