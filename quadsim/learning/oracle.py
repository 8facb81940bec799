"""The learning oracle: optimal gains from the *known* linearised model (docs/paper-notes.md §5).

Used only to grade what the learner produced; the learner never imports this module.
Around hover both subsystems are double integrators, ``ẍ = b ⊙ u``, tracking a
reference with ``ẍ_r = 0`` (the leader model A_p0 for position): the augmented
model of (10)/(18).  The optimal gain is ``R⁻¹BᵀP`` with ``P`` from
``scipy.linalg.solve_continuous_are`` on ``A − α/2·I``.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import solve_continuous_are

from quadsim.sim.airframe import Airframe


def augmented_double_integrator(b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``A`` (12, 12), ``B`` (12, 3) of ``X = [x; dx; x_r; dx_r]`` with ``ddx = b ⊙ u``, ``ddx_r = 0``."""
    A = np.zeros((12, 12))
    A[0:3, 3:6] = np.eye(3)
    A[6:9, 9:12] = np.eye(3)
    B = np.zeros((12, 3))
    B[3:6] = np.diag(np.asarray(b, dtype=float))
    return A, B


def with_lag(A: np.ndarray, B: np.ndarray, lag: float) -> tuple[np.ndarray, np.ndarray]:
    """``[X; τ_d]`` with ``dτ_d/dt = (u − τ_d)/lag``: the input reaches ``X`` through the first-order lag."""
    n, m = B.shape
    A2 = np.zeros((n + m, n + m))
    A2[:n, :n] = A
    A2[:n, n:] = B
    A2[n:, n:] = -np.eye(m) / lag
    B2 = np.zeros((n + m, m))
    B2[n:] = np.eye(m) / lag
    return A2, B2


def oracle_gain(b: np.ndarray, Q: np.ndarray, R: np.ndarray, alpha: float, lag: float = 0.0, Q_integral=None) -> np.ndarray:
    """Optimal gain (``u* = −K X``) of the discounted tracking problem (11)/(20): ``3×12``, with the
    rotors' lag ``3×15`` on ``[X; τ_d]`` (:func:`with_lag`), with integral action (``Q_integral``, the
    weight on ``∫e``) on ``[X; ∫e]``."""
    A, B = augmented_double_integrator(b)
    C = np.hstack([np.eye(3), np.zeros((3, 3)), -np.eye(3), np.zeros((3, 3))])
    if lag > 0:
        A, B = with_lag(A, B, lag)
        C = np.hstack([C, np.zeros((3, 3))])
    weight = C.T @ Q @ C
    if Q_integral is not None:
        n = A.shape[0]
        A = np.block([[A, np.zeros((n, 3))], [C, np.zeros((3, 3))]])
        B = np.vstack([B, np.zeros((3, 3))])
        weight = np.block([[weight, np.zeros((n, 3))], [np.zeros((3, n)), np.diag(Q_integral)]])
    P = solve_continuous_are(A - 0.5 * alpha * np.eye(A.shape[0]), B, weight, R)
    return np.linalg.solve(R, B.T @ P)


def subsystem_gains(airframe: Airframe) -> dict[str, np.ndarray]:
    """Input gains ``b`` of each subsystem: ``b_p`` (position), ``b_τ`` (attitude), eq. (6)."""
    return {"position": np.full(3, airframe.b_p), "attitude": np.asarray(airframe.b_tau)}


def relative_error(gain: np.ndarray, oracle: np.ndarray) -> float:
    """``‖gain − oracle‖_F / ‖oracle‖_F``."""
    return float(np.linalg.norm(gain - oracle) / np.linalg.norm(oracle))
