"""The controllers' laws in numpy: compensation (14)/(15), (22)/(23), attitude references (17)/E13,
the thrust-vector limit, angle wrapping, ``R(Θ) e3`` and ``W(Θ)``."""

from __future__ import annotations

import numpy as np

MIN_THRUST = 1e-6


def wrap(angle):
    """Angles wrapped to ``[−π, π)``."""
    return np.mod(np.asarray(angle, dtype=float) + np.pi, 2.0 * np.pi) - np.pi


def angles_near(angles, reference):
    """``reference + wrap(angles − reference)``, as numpy's floor-mod rounds it."""
    return reference + (angles - reference + np.pi) % (2.0 * np.pi) - np.pi


def magnitude(Ru, per_channel):
    """``‖R u*‖`` per quadrotor ``(N, 1)``, or ``|R u*|`` per input channel ``(N, m)``."""
    return np.abs(Ru) if per_channel else np.sqrt((Ru * Ru).sum(axis=1, keepdims=True))


def compensated_input(u_star, r_diag, u_hat, sigma, per_channel=False):
    """Eq. (14)/(22): ``½ u* + û² R u* / (‖R u*‖ û + σ)``, ``(N, m)``."""
    Ru = u_star * r_diag
    mag = magnitude(Ru, per_channel)
    u_hat = u_hat if per_channel else u_hat[:, None]
    return 0.5 * u_star + u_hat**2 / (mag * u_hat + sigma) * Ru


def estimator_rate(u_star, r_diag, u_hat, sigma, k_sigma, per_channel=False):
    """Eq. (15)/(23): ``dû/dt = −k_σ σ û + 2 k_σ ‖R u*‖``, shaped like ``u_hat``."""
    mag = magnitude(u_star * r_diag, per_channel)
    return -k_sigma * sigma * u_hat + 2.0 * k_sigma * (mag if per_channel else mag[:, 0])


def exact_attitude_reference(u_p, yaw):
    """``(u_z, φ_r, θ_r)`` with ``R(φ_r, θ_r, ψ) e3 u_z = u_p`` (E13)."""
    sy, cy = np.sin(yaw), np.cos(yaw)
    u_z = np.maximum(np.linalg.norm(u_p, axis=1), MIN_THRUST)
    phi = np.arcsin(np.clip((u_p[:, 0] * sy - u_p[:, 1] * cy) / u_z, -1.0, 1.0))
    theta = np.arctan2(u_p[:, 0] * cy + u_p[:, 1] * sy, u_p[:, 2])
    return u_z, phi, theta


def paper_attitude_reference(u_p, euler):
    """``(u_z, φ_r, θ_r)`` of eq. (17), with the current ``Θ``."""
    phi, theta, psi = euler[:, 0], euler[:, 1], euler[:, 2]
    u_z = u_p[:, 2] / np.cos(theta) / np.cos(phi)
    u_z = np.where(np.abs(u_z) < MIN_THRUST, MIN_THRUST, u_z)
    phi_r = np.arcsin(np.clip((np.cos(phi) * np.sin(theta) * np.sin(psi) - u_p[:, 1] / u_z) / np.cos(psi), -1.0, 1.0))
    theta_r = np.arcsin(np.clip((u_p[:, 0] / u_z - np.sin(phi) * np.sin(psi)) / np.cos(psi) / np.cos(phi), -1.0, 1.0))
    return u_z, phi_r, theta_r


def limit_thrust_vector(u_p, max_tilt, u_min, u_max):
    """Vertical priority: ``z`` in ``[u_min cos(max_tilt), u_max]``, then the horizontal part scaled down."""
    z = np.clip(u_p[:, 2], u_min * np.cos(max_tilt), u_max)
    h = u_p[:, :2]
    h_norm = np.sqrt(np.einsum("ni,ni->n", h, h))
    h_max = np.minimum(z * np.tan(max_tilt), np.sqrt(np.maximum(u_max * u_max - z * z, 0.0)))
    scale = np.where(h_norm > h_max, h_max / np.maximum(h_norm, 1e-300), 1.0)
    limited = (scale < 1.0) | (z != u_p[:, 2])
    if not limited.any():
        return u_p, limited
    return np.concatenate([h * scale[:, None], z[:, None]], axis=1), limited


def thrust_axis(euler):
    """``R(Θ) e3`` for ZYX Euler angles, ``(..., 3)``."""
    euler = np.asarray(euler, dtype=float)
    sphi, cphi = np.sin(euler[..., 0]), np.cos(euler[..., 0])
    sth, cth = np.sin(euler[..., 1]), np.cos(euler[..., 1])
    spsi, cpsi = np.sin(euler[..., 2]), np.cos(euler[..., 2])
    return np.stack([cphi * sth * cpsi + sphi * spsi, cphi * sth * spsi - sphi * cpsi, cphi * cth], axis=-1)


def euler_rate_matrix(euler):
    """``W(Θ)`` with ``ω_body = W dΘ``, ``(..., 3, 3)``."""
    euler = np.asarray(euler, dtype=float)
    sphi, cphi = np.sin(euler[..., 0]), np.cos(euler[..., 0])
    sth, cth = np.sin(euler[..., 1]), np.cos(euler[..., 1])
    W = np.zeros(euler.shape[:-1] + (3, 3))
    W[..., 0, 0] = 1.0
    W[..., 0, 2] = -sth
    W[..., 1, 1] = cphi
    W[..., 1, 2] = sphi * cth
    W[..., 2, 1] = -sphi
    W[..., 2, 2] = cphi * cth
    return W


def quat_to_euler(quat):
    """ZYX Euler angles of unit quaternions ``[w, x, y, z]``, ``(..., 3)`` (pitch argument clipped)."""
    q = np.asarray(quat, dtype=float)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    out = np.empty(q.shape[:-1] + (3,))
    out[..., 0] = np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    out[..., 1] = np.arcsin(np.clip(2.0 * (w * y - z * x), -1.0, 1.0))
    out[..., 2] = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return out


def body_rates_to_euler_rates(euler, omega_body):
    """``dΘ = W(Θ)⁻¹ ω_body`` by a linear solve."""
    return np.linalg.solve(euler_rate_matrix(euler), np.asarray(omega_body, dtype=float)[..., None])[..., 0]
