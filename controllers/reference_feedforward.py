"""The leader's acceleration fed forward into the position input: tracking a manoeuvring leader.

The learned position policy is a tracking law ``u*_p = −K (x − x_r) + c`` on ``X_p = [p; ṗ; ς]``
(10): it brings the error to zero for a reference of constant velocity, the leader of the
paper's Section 4.  A leader ``dx_p0/dt = A_p0 x_p0`` that turns or climbs (a circle: the
velocity rows of ``A_p0`` hold ``−ω²``) asks for a reference acceleration ``a_r`` as well,
which the feedback alone gives only through a standing error ``|a_r| / |b K-loop(jω)|``.

Every quadrotor knows ``A_p0`` (the observer (9) runs it) and its own offset ``δ̄_i``, so its
estimate of the leader's state is ``ς_i − δ̄_i`` and its reference acceleration

    a_r,i = [A_p0 (ς_i − δ̄_i)]_{3:6}

(the formation translates rigidly: ``d²(p_0 + δ_i)/dt² = p̈_0``).  The position input is a
thrust vector in command units, ``p̈ = b u_p − g e3``; the input gain ``b`` is identified from
the hover thrust the policies feed forward, which holds ``b u_hover = g``, so

    u_ff,i = a_r,i / b̂_i,   b̂_i = g / u_hover,i

(no mass, no thrust coefficient: ``u_hover = u_h + v*(0)`` is measured in the learning flights).
:func:`add_reference_feedforward` adds ``u_ff`` to ``u*_p``; it is part of the policy's output,
so a compensator (14) sees it as it sees ``u*_p``.  Model-free: arrays in, arrays out.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .jit import compiled

__all__ = ["ReferenceFeedforward", "reference_feedforward", "no_reference_feedforward", "add_reference_feedforward"]


class ReferenceFeedforward(NamedTuple):
    """Constants of :func:`add_reference_feedforward`.

    Attributes
    ----------
    on : feed the reference acceleration forward (False: the input is left as it is)
    rows : (3, 6) the velocity rows of ``A_p0``: ``a_r = rows (ς_i − δ̄_i)``
    delta_bar : (N, 6) ``δ̄_i = [δ_i; 0]``
    gain : (N,) ``1 / b̂_i = u_hover,i / g`` [command units per m/s²]
    """

    on: bool
    rows: np.ndarray
    delta_bar: np.ndarray
    gain: np.ndarray


def reference_feedforward(leader_dynamics, delta_bar, hover_thrust, gravity: float) -> ReferenceFeedforward:
    """The feedforward of a team: ``A_p0`` (6, 6), ``δ̄`` (N, 6), the hover thrust ``u_hover`` (N,)
    the policies feed forward (command units) and ``g`` [m/s²] (see the module's text)."""
    A = np.asarray(leader_dynamics, dtype=float)
    if A.shape != (6, 6):
        raise ValueError(f"leader_dynamics must be (6, 6), got {A.shape}")
    hover = np.asarray(hover_thrust, dtype=float)
    if not np.all(hover > 0):
        raise ValueError(f"the hover thrust must be positive to identify the input gain g / u_hover, got {hover}")
    rows = np.ascontiguousarray(A[3:6])
    return ReferenceFeedforward(True, rows, np.ascontiguousarray(delta_bar, dtype=float), hover / float(gravity))


def no_reference_feedforward(n: int) -> ReferenceFeedforward:
    """A feedforward that is off (its arrays are never read)."""
    return ReferenceFeedforward(False, np.zeros((3, 6)), np.zeros((n, 6)), np.zeros(n))


@compiled
def add_reference_feedforward(u, zeta, ff):
    """``u_i += gain_i · rows (ς_i − δ̄_i)`` for the team, in place (nothing when ``ff.on`` is False).

    ``u`` (N, 3) the position input, ``zeta`` (N, 6) the observer state ς, ``ff`` a :class:`ReferenceFeedforward`.
    """
    if not ff.on:
        return
    rows, delta_bar, gain = ff.rows, ff.delta_bar, ff.gain
    for i in range(u.shape[0]):
        for j in range(3):
            acc = 0.0
            for k in range(6):
                acc += rows[j, k] * (zeta[i, k] - delta_bar[i, k])
            u[i, j] += gain[i] * acc
