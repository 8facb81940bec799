"""Attitude references from the position input, eq. (17) and its exact form (docs/decisions.md E13).

The position loop asks for ``u_p = R(Θ) e3 u_z`` (eq. (5)).  Given a yaw ψ, the exact
inversion is ``u_z = ‖u_p‖``, ``φ_r = asin((u_px sψ − u_py cψ)/u_z)``,
``θ_r = atan2(u_px cψ + u_py sψ, u_pz)``.  The paper's (17) divides by the *current*
angles instead; it is kept as an option.
"""

from __future__ import annotations

import numpy as np

_MIN_THRUST = 1e-6


def exact_attitude_reference(u_p: np.ndarray, yaw: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(u_z, φ_r, θ_r)`` with ``R(φ_r, θ_r, ψ) e3 u_z = u_p`` exactly (E13), each ``(N,)``."""
    sy, cy = np.sin(yaw), np.cos(yaw)
    u_z = np.maximum(np.linalg.norm(u_p, axis=1), _MIN_THRUST)
    phi = np.arcsin(np.clip((u_p[:, 0] * sy - u_p[:, 1] * cy) / u_z, -1.0, 1.0))
    theta = np.arctan2(u_p[:, 0] * cy + u_p[:, 1] * sy, u_p[:, 2])
    return u_z, phi, theta


def paper_attitude_reference(u_p: np.ndarray, euler: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(u_z, φ_r, θ_r)`` exactly as eq. (17) writes them, with the current ``Θ``, each ``(N,)``."""
    phi, theta, psi = euler[:, 0], euler[:, 1], euler[:, 2]
    u_z = u_p[:, 2] / np.cos(theta) / np.cos(phi)
    u_z = np.where(np.abs(u_z) < _MIN_THRUST, _MIN_THRUST, u_z)
    phi_r = np.arcsin(np.clip((np.cos(phi) * np.sin(theta) * np.sin(psi) - u_p[:, 1] / u_z) / np.cos(psi), -1.0, 1.0))
    theta_r = np.arcsin(np.clip((u_p[:, 0] / u_z - np.sin(phi) * np.sin(psi)) / np.cos(psi) / np.cos(phi), -1.0, 1.0))
    return u_z, phi_r, theta_r


def limit_thrust_vector(u_p: np.ndarray, max_tilt: float, u_min: float, u_max: float) -> tuple[np.ndarray, np.ndarray]:
    """The position input a flight stack would pass on: tilt within ``max_tilt``, thrust within range.

    Vertical priority, as flight stacks do it: the vertical component is kept in
    ``[u_min cos(max_tilt), u_max]`` (so the thrust vector never points down and the vehicle
    never flips), then the horizontal component is scaled down, direction kept, until the
    tilt is at most ``max_tilt`` and the total at most ``u_max``.  Inside the limits ``u_p``
    is returned unchanged.

    Parameters
    ----------
    u_p : (N, 3) requested ``R(Θ) e3 u_z`` (eq. (5)), input units
    max_tilt : largest angle of the thrust axis from the vertical [rad], in (0, π/2)
    u_min, u_max : collective range (input units), ``0 ≤ u_min < u_max``

    Returns
    -------
    (N, 3) the limited input, and (N,) bool: where a limit was active.
    """
    z = np.clip(u_p[:, 2], u_min * np.cos(max_tilt), u_max)
    h = u_p[:, :2]
    h_norm = np.sqrt(np.einsum("ni,ni->n", h, h))
    h_max = np.minimum(z * np.tan(max_tilt), np.sqrt(np.maximum(u_max * u_max - z * z, 0.0)))
    scale = np.where(h_norm > h_max, h_max / np.maximum(h_norm, 1e-300), 1.0)
    limited = (scale < 1.0) | (z != u_p[:, 2])
    if not limited.any():
        return u_p, limited
    return np.concatenate([h * scale[:, None], z[:, None]], axis=1), limited
