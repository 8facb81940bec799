"""``inlined``: :func:`.jit.compiled` for the per-quadrotor law kernels, inlined where they are called.

A compiled function that calls another compiled function makes a machine-level call: its
arguments, its status word and the check of that status on each call (tens of nanoseconds per
call of a team's kernel, more than the law's arithmetic).  The laws of one quadrotor are a few
multiply-adds, so numba inlines each into its caller's code (``inline="always"``, at numba's IR
level): a chain costs what its expressions cost, and the law still has one definition.  Called
from Python, such a kernel compiles and runs as any other.
"""

from __future__ import annotations

from .jit import compiled

__all__ = ["inlined"]


def inlined(fn):
    """``compiled(fn)``, which numba inlines into every compiled caller."""
    dispatcher = compiled(fn)
    dispatcher.targetoptions["inline"] = "always"
    return dispatcher
