"""Angle wrapping, the one definition: compiled scalar kernels and their array wrappers.

Two forms share one floor-mod (:func:`wrap_shift`, ``np.mod(a + π, 2π)``):

* :func:`wrap` — ``a`` wrapped to ``[−π, π)``, ``wrap_shift(a) − π``;
* :func:`near` — ``r + wrap_shift(a − r) − π``: the angle ``a`` taken within ±π of a reference
  ``r`` (a measured ψ in (−π, π] against ψ_r = 3.1 rad would otherwise look 2π away).

The two round differently (``r + (s − π)`` is not ``(r + s) − π`` in floating point), so each
keeps its own order; both are what the numpy expressions ``np.mod(a + π, 2π) − π`` and
``r + (a − r + π) % 2π − π`` give, to the last bit (``tests/test_kernels.py``).  The compiled
chains call the scalar kernels; :func:`wrap_angles` and :func:`angles_near` are the array forms.
"""

from __future__ import annotations

import math

import numpy as np

from .inlined import inlined
from .jit import compiled

__all__ = ["wrap_shift", "wrap", "near", "wrap_into", "near_into", "wrap_angles", "angles_near"]


@inlined
def wrap_shift(a):
    """``np.mod(a + π, 2π)``, in ``[0, 2π)``.

    Within ``[0, 2π)`` the floor-mod returns its argument unchanged, so it is skipped there;
    Python's (and numba's) float ``%`` has the sign of the divisor, as ``np.mod``.
    """
    two_pi = 2.0 * math.pi
    r = a + math.pi
    if r < 0.0 or r >= two_pi:
        r = r % two_pi
    return r


@inlined
def wrap(a):
    """Angle ``a`` wrapped to ``[−π, π)``: ``np.mod(a + π, 2π) − π``."""
    return wrap_shift(a) - math.pi


@inlined
def near(a, reference):
    """``reference + wrap(a − reference)``, as ``reference + (a − reference + π) % 2π − π`` rounds it."""
    return reference + wrap_shift(a - reference) - math.pi


@compiled
def wrap_into(out, a):
    """:func:`wrap` of every entry of the 1-D ``a``, into ``out``."""
    for i in range(a.shape[0]):
        out[i] = wrap(a[i])


@compiled
def near_into(out, a, reference):
    """:func:`near` of every entry of the 1-D ``a`` against the same entry of ``reference``, into ``out``."""
    for i in range(a.shape[0]):
        out[i] = near(a[i], reference[i])


def wrap_angles(angles) -> np.ndarray:
    """Angles wrapped to ``[−π, π)``, any shape (a new array)."""
    a = np.ascontiguousarray(angles, dtype=float)
    out = np.empty(a.shape)
    wrap_into(out.reshape(-1), a.reshape(-1))
    return out


def angles_near(angles, reference) -> np.ndarray:
    """``reference + wrap(angles − reference)``: the same attitude, within ±π of its reference.

    Any shapes that broadcast; a new array of the broadcast shape.
    """
    a, r = np.asarray(angles, dtype=float), np.asarray(reference, dtype=float)
    if a.shape != r.shape:
        a, r = np.broadcast_arrays(a, r)
    a, r = np.ascontiguousarray(a), np.ascontiguousarray(r)
    out = np.empty(a.shape)
    near_into(out.reshape(-1), a.reshape(-1), r.reshape(-1))
    return out
