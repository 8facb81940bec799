"""The tracking problem's cost on the augmented states of (10) and (18).

``X = [x; dx; x_r; dx_r]`` (each 3): ``X_p = [p; ṗ; p̂_r; dp̂_r]`` for position,
``X_Θ = [Θ; dΘ; Θ_r; dΘ_r]`` for attitude.  The cost (11)/(20) weighs the tracking
error ``e = x − x_r = C X``.  This is the problem statement, not a model: the learner
needs it to know what it is asked to minimise.
"""

from __future__ import annotations

import numpy as np

from .angles import angles_near  # noqa: F401  (the tracking error takes Θ within ±π of Θ_r)

#: Names of the 12 augmented-state components, in order (for reports).
POSITION_STATE = ("p_x", "p_y", "p_z", "v_x", "v_y", "v_z", "pr_x", "pr_y", "pr_z", "vr_x", "vr_y", "vr_z")
ATTITUDE_STATE = ("phi", "theta", "psi", "dphi", "dtheta", "dpsi", "phi_r", "theta_r", "psi_r", "dphi_r", "dtheta_r", "dpsi_r")


def error_matrix() -> np.ndarray:
    """``C`` (3, 12) with ``e = C X = x − x_r``."""
    C = np.zeros((3, 12))
    C[:, 0:3] = np.eye(3)
    C[:, 6:9] = -np.eye(3)
    return C


def error_coordinates() -> np.ndarray:
    """``T`` (6, 12) with ``T X = [x − x_r; dx − dx_r]``: the tracking-error coordinates."""
    T = np.zeros((6, 12))
    T[:, 0:6] = np.eye(6)
    T[:, 6:12] = -np.eye(6)
    return T


def tracking_state_weight(Q: np.ndarray) -> np.ndarray:
    """``Q_X = Cᵀ Q C`` (12, 12): the cost (11)/(20) on the augmented state."""
    C = error_matrix()
    return C.T @ np.asarray(Q, dtype=float) @ C


def error_state_weight(Q: np.ndarray) -> np.ndarray:
    """``blkdiag(Q, 0)`` (6, 6): the cost (11)/(20) on ``[e; ė]``."""
    W = np.zeros((6, 6))
    W[:3, :3] = np.asarray(Q, dtype=float)
    return W


def pd_gain(kp: float, kd: float) -> np.ndarray:
    """``3×12`` gain of the PD law ``u = −kp (x − x_r) − kd (dx − dx_r)`` on ``X``."""
    I = np.eye(3)
    return np.hstack([kp * I, kd * I, -kp * I, -kd * I])
