"""Compiled per-step kernels of the simulator (numba): measurement conversion and the sanity test.

Each is one compiled call where numpy would make a dozen tiny calls on ``(N, 3)``/``(N, 4)``
arrays, whose per-call overhead (≈ 1 µs) is the whole cost on small teams.  They are the one
implementation of these conversions: :func:`quadsim.sim.rotations.quat_to_euler`,
:func:`quadsim.sim.rotations.body_rates_to_euler_rates` and
:func:`quadsim.sim.plants.base.surely_sane` wrap them; the tests check them against numpy
oracles (``tests/oracles``) and scipy.  Compiled on first use and cached on
disk (:func:`quadsim.controllers.jit.compiled`): importing this module compiles nothing.
"""

from __future__ import annotations

import math

from quadsim.controllers.jit import compiled

__all__ = [
    "quat_to_euler_into", "body_rates_to_euler_rates_into", "all_within", "free_joints_to_state", "screened_free_joints",
]  # fmt: skip


@compiled
def _euler_of(w, x, y, z):
    """ZYX Euler angles ``(φ, θ, ψ)`` of the unit quaternion ``[w, x, y, z]`` (pitch argument clipped to [−1, 1])."""
    yy = y * y
    phi = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + yy))
    s = 2.0 * (w * y - z * x)
    theta = math.asin(min(max(s, -1.0), 1.0))
    psi = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (yy + z * z))
    return phi, theta, psi


@compiled
def _euler_rates_of(phi, theta, p, q, r):
    """``dΘ = W(Θ)⁻¹ ω_body`` of one body in closed form (singular at ``cos θ = 0``)."""
    sf, cf = math.sin(phi), math.cos(phi)
    ct = math.cos(theta)
    psi_rate = (sf * q + cf * r) / ct
    return p + math.sin(theta) * psi_rate, cf * q - sf * r, psi_rate


@compiled
def _euler_rates_of_quat(w, x, y, z, p, q, r):
    """:func:`_euler_rates_of` at the angles of the unit quaternion ``[w, x, y, z]`` (:func:`_euler_of`),
    with no sine or cosine: ``a = 2(wx + yz) = sin φ cos θ`` and ``b = 1 − 2(x² + y²) = cos φ cos θ``
    (the arguments of ``φ = atan2(a, b)``), so ``cos θ = √(a² + b²)``, ``sin φ = a / cos θ`` and
    ``cos φ = b / cos θ``; ``sin θ = s``, the (clipped) argument of ``θ = asin s``.

    The same rates as :func:`_euler_rates_of` to rounding (up to ~eps / cos² θ of their size,
    what ``asin``'s rounding becomes there; ``tests/test_kernels.py``), and a measurement costs
    55–63 % of what it did with the sine-cosine pairs.  Singular, as the chart is, at
    ``cos θ = 0``: where ``a = b = 0`` exactly the rates are NaN (the angle form gave ~1e15 there),
    which the plant's screen rejects; near it they are huge, as before.
    """
    a = 2.0 * (w * x + y * z)
    b = 1.0 - 2.0 * (x * x + y * y)
    ct = math.sqrt(a * a + b * b)
    if ct == 0.0:  # gimbal lock: the rates are undefined (numba would raise on the division)
        return math.nan, math.nan, math.nan
    sf, cf = a / ct, b / ct
    s = min(max(2.0 * (w * y - z * x), -1.0), 1.0)
    psi_rate = (sf * q + cf * r) / ct
    return p + s * psi_rate, cf * q - sf * r, psi_rate


@compiled
def quat_to_euler_into(out, quat):
    """ZYX Euler angles of unit quaternions ``[w, x, y, z]``, ``(N, 3)`` from ``(N, 4)``, in place.

    The same formulas as :func:`quadsim.sim.rotations.quat_to_euler` (pitch argument clipped to [−1, 1]).
    """
    for i in range(quat.shape[0]):
        out[i, 0], out[i, 1], out[i, 2] = _euler_of(quat[i, 0], quat[i, 1], quat[i, 2], quat[i, 3])


@compiled
def body_rates_to_euler_rates_into(out, euler, omega):
    """``dΘ = W(Θ)⁻¹ ω_body`` in closed form, ``(N, 3)``, in place (singular at ``cos θ = 0``)."""
    for i in range(euler.shape[0]):
        out[i, 0], out[i, 1], out[i, 2] = _euler_rates_of(euler[i, 0], euler[i, 1], omega[i, 0], omega[i, 1], omega[i, 2])


@compiled
def all_within(p, v, euler, euler_rate, p_lim, v_lim, rate_lim, pitch_lim):
    """True iff every ``|p|, |v|, |dΘ|`` component is below its limit and every ``|θ|`` below ``pitch_lim``.

    A NaN fails every comparison, so a non-finite state is never "within".
    """
    for i in range(p.shape[0]):
        for k in range(3):
            if not (abs(p[i, k]) < p_lim and abs(v[i, k]) < v_lim and abs(euler_rate[i, k]) < rate_lim):
                return False
        if not abs(euler[i, 1]) < pitch_lim:
            return False
    return True


@compiled
def free_joints_to_state(p, v, euler, euler_rate, qpos, qvel, qpos_adr, qvel_adr):
    """The paper's ``p, ṗ, Θ (ZYX), dΘ`` of N free joints, each ``(N, 3)``, in place.

    ``qpos[a:a+7]`` is position and quaternion ``[w, x, y, z]``, ``qvel[b:b+6]`` world linear
    and body angular velocity (MuJoCo's free joint); the angles are those of
    :func:`quat_to_euler_into` (the same operations, the same bits), the rates those of
    :func:`body_rates_to_euler_rates_into` with the sines and cosines of ``φ`` and ``θ`` read off
    the quaternion (:func:`_euler_rates_of_quat`), one quadrotor at a time.
    """
    for i in range(qpos_adr.shape[0]):
        a, b = qpos_adr[i], qvel_adr[i]
        for k in range(3):
            p[i, k] = qpos[a + k]
            v[i, k] = qvel[b + k]
        w, x, y, z = qpos[a + 3], qpos[a + 4], qpos[a + 5], qpos[a + 6]
        phi, theta, psi = _euler_of(w, x, y, z)
        euler[i, 0], euler[i, 1], euler[i, 2] = phi, theta, psi
        euler_rate[i, 0], euler_rate[i, 1], euler_rate[i, 2] = _euler_rates_of_quat(w, x, y, z, qvel[b + 3], qvel[b + 4], qvel[b + 5])


@compiled
def screened_free_joints(p, v, euler, euler_rate, qpos, qvel, qpos_adr, qvel_adr, warnings, p_lim, v_lim, rate_lim, pitch_lim):
    """:func:`free_joints_to_state` in place, and True iff no MuJoCo warning was counted
    (``warnings``, ``mjData.warning.number``) and :func:`all_within` holds: the plant's
    per-step screen in the call that measures (False sends it to the exact, slow test).
    """
    free_joints_to_state(p, v, euler, euler_rate, qpos, qvel, qpos_adr, qvel_adr)
    for i in range(warnings.shape[0]):
        if warnings[i] != 0:
            return False
    return all_within(p, v, euler, euler_rate, p_lim, v_lim, rate_lim, pitch_lim)
