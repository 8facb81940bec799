"""Aerodynamic drag on a quadrotor: rotor drag and parasitic body drag.

Both return a **world-frame force** ``(N, 3)`` and a **world-frame torque about the centre
of mass** ``(N, 3)``, which is what MuJoCo's ``xfrc_applied`` of the body takes.

Rotor drag
----------
A rotor moving edgewise through the air (airspeed in its disc plane) produces a force
against that in-plane airspeed, from blade flapping and the asymmetric drag of advancing
and retreating blades (the "H-force").  RotorPy (Folk et al.) models it per rotor as a
force linear in the rotor's local airspeed and proportional to the rotor speed ω: a
coefficient ``k_d`` for the in-plane components and a smaller ``k_z`` for the axial one.
This module keeps the in-plane part only (the axial, induced-inflow term changes thrust,
which belongs to the rotor model)::

    F_i = −k_d · s_i · v_i,⊥         (body frame, per rotor i)
    v_i = Rᵀ v_air + ω × r_i          (local airspeed of rotor i)
    v_i,⊥ = v_i with its body-z component removed (rotor axes along body z)

``k_d`` [N s/m] is the coefficient of one rotor **at the reference operating point**
(hover) and ``s_i`` a per-rotor scale.  ``s_i = 1`` (the default) is the hover
linearisation; ``s_i = ω_i / ω_hover`` (:func:`rotor_speed_scale`) reproduces RotorPy's
proportionality to rotor speed, i.e. to the square root of the rotor's thrust fraction.
The forces act at the rotor hubs ``r_i``, so a hub above the centre of mass also gives a
pitching/rolling moment ``Σ r_i × F_i``.

Parasitic drag
--------------
The frame's pressure drag, quadratic in the airspeed and applied at the centre of mass
(no moment)::

    F = −c_d |v_air| v_air        (or −c_d v_air with ``quadratic=False``)

Isotropic: one ``c_d`` for every direction.
"""

from __future__ import annotations

import numpy as np


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a × b`` over the last axis (broadcasting); numpy's ``cross`` costs ten times more for small arrays."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def rotor_speed_scale(omega_sq, omega_sq_ref) -> np.ndarray:
    """Per-rotor scale ``s_i = ω_i / ω_ref = sqrt(ω_i² / ω_ref²)`` for :func:`rotor_drag`.

    Parameters
    ----------
    omega_sq : array_like
        Rotor commands (or delivered values) ω², shape ``(N, 4)``; negative values count as 0.
    omega_sq_ref : float or array_like
        The ω² at which ``k_d`` was stated (hover: ``m g / (4 k_w)``).
    """
    return np.sqrt(np.maximum(np.asarray(omega_sq, dtype=float), 0.0) / np.asarray(omega_sq_ref, dtype=float))


def rotor_drag(rotation, v_air, rotor_pos, k_d: float, scale=None, omega=None) -> tuple[np.ndarray, np.ndarray]:
    """Rotor drag of a team: world-frame force and torque about the centre of mass.

    Parameters
    ----------
    rotation : array_like, shape (N, 3, 3)
        Body-to-world rotation matrices R (columns: body axes in the world frame).
    v_air : array_like, shape (N, 3)
        Velocity of the centre of mass relative to the air, world frame [m/s]
        (ground velocity minus wind).
    rotor_pos : array_like, shape (4, 3)
        Rotor hub positions in the body frame, relative to the centre of mass [m].
    k_d : float
        Rotor drag coefficient of one rotor at the reference operating point [N s/m].
    scale : array_like, shape (N, 4), optional
        Per-rotor scale ``s_i`` (default 1); see :func:`rotor_speed_scale`.
    omega : array_like, shape (N, 3), optional
        Body angular velocity in the body frame [rad/s]; adds ``ω × r_i`` to each rotor's
        airspeed.  Omitted: the rotors move with the centre of mass.

    Returns
    -------
    force : ndarray, shape (N, 3)
        Total rotor drag force, world frame [N].
    torque : ndarray, shape (N, 3)
        Its moment about the centre of mass, world frame [N m].
    """
    R = np.asarray(rotation, dtype=float)
    r = np.asarray(rotor_pos, dtype=float)
    v_body = np.einsum("nji,nj->ni", R, np.asarray(v_air, dtype=float))  # Rᵀ v
    v_rotor = np.broadcast_to(v_body[:, None, :], (R.shape[0], r.shape[0], 3))
    if omega is not None:
        v_rotor = v_rotor + _cross(np.asarray(omega, dtype=float)[:, None, :], r[None, :, :])
    v_inplane = v_rotor * np.array([1.0, 1.0, 0.0])
    s = np.ones(v_inplane.shape[:2]) if scale is None else np.broadcast_to(np.asarray(scale, dtype=float), v_inplane.shape[:2])
    f_rotor = -k_d * s[:, :, None] * v_inplane  # (N, 4, 3) body frame
    f_body = f_rotor.sum(axis=1)
    t_body = _cross(r[None, :, :], f_rotor).sum(axis=1)
    return np.einsum("nij,nj->ni", R, f_body), np.einsum("nij,nj->ni", R, t_body)


def parasitic_drag(v_air, c_d: float, quadratic: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Parasitic (frame) drag at the centre of mass: world-frame force and (zero) torque.

    Parameters
    ----------
    v_air : array_like, shape (N, 3)
        Velocity relative to the air, world frame [m/s].
    c_d : float
        Drag coefficient: [N/(m/s)²] if ``quadratic``, else [N/(m/s)].
    quadratic : bool
        ``F = −c_d |v| v`` (default) or ``F = −c_d v``.

    Returns
    -------
    force : ndarray, shape (N, 3)
        World frame [N].
    torque : ndarray, shape (N, 3)
        Zeros: the force acts at the centre of mass.
    """
    v = np.asarray(v_air, dtype=float)
    gain = c_d * np.linalg.norm(v, axis=-1, keepdims=True) if quadratic else c_d
    return -gain * v, np.zeros_like(v)
