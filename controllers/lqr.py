"""Discounted LQR on known linear models: the ``model_based`` baseline's policies.

The only place in ``controllers/`` that takes a model.  It is given numbers (input gains
``b``) by the simulator side; the learner never calls it.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import solve_continuous_are

from .tracking import tracking_state_weight


def discounted_lqr(A, B, Q, R, alpha: float) -> tuple[np.ndarray, np.ndarray]:
    """Gain ``K = R⁻¹BᵀP`` of ``min ∫e^{−αt}(xᵀQx + uᵀRu)``, ``P`` from the ARE on ``A − α/2·I``."""
    A = np.asarray(A, dtype=float)
    P = solve_continuous_are(A - 0.5 * alpha * np.eye(A.shape[0]), B, Q, R)
    K = np.linalg.solve(np.asarray(R, dtype=float), np.asarray(B).T @ P)
    return K, P


def tracking_model(b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Augmented double-integrator tracking model of (10)/(18) around hover.

    State ``X = [x; dx; x_r; dx_r]`` (each 3), ``ddx = b ⊙ u``, reference ``ddx_r = 0``.

    Returns
    -------
    A (12, 12), B (12, 3)
    """
    b = np.asarray(b, dtype=float)
    A = np.zeros((12, 12))
    A[0:3, 3:6] = np.eye(3)
    A[6:9, 9:12] = np.eye(3)
    B = np.zeros((12, 3))
    B[3:6] = np.diag(b)
    return A, B


def tracking_gain(b, Q, R, alpha: float) -> np.ndarray:
    """Optimal ``3×12`` gain on ``X = [x; dx; x_r; dx_r]`` (``u* = −K X``)."""
    A, B = tracking_model(b)
    return discounted_lqr(A, B, tracking_state_weight(Q), R, alpha)[0]
