"""Euler-angle rotational dynamics of a rigid quadrotor: ``J(Θ)`` and ``C(Θ, dΘ)`` of eq. (1).

Raffo et al. (2010) write the rotational dynamics in ZYX Euler angles as
``J(Θ) Θ̈ + C(Θ, dΘ) dΘ = Wᵀ τ_body`` with ``J(Θ) = Wᵀ I W`` (docs/paper-notes.md §7).
The paper's eq. (1) keeps this ``C`` but replaces ``J(Θ)`` by the constant diagonal
``J_Θ``.  ``C`` below is the explicit matrix of Luukkonen (2011) as printed in
docs/paper-notes.md §7; :func:`coriolis_force` is the same product ``C dΘ`` written out
with shared sub-expressions.  An oracle (tests only): the paper plant's kernel
(:func:`quadsim.sim.plants.paper_kernels.coriolis_force_one`) evaluates the expressions of
:func:`coriolis_force_trig`, and the tests hold it to these.

Every function is vectorised over the leading axis (the team), shapes ``(N, 3)``.
"""

from __future__ import annotations

import numpy as np

from quadsim.sim.rotations import body_rate_matrix


def euler_inertia(euler: np.ndarray, inertia: np.ndarray) -> np.ndarray:
    """Inertia matrix in Euler coordinates, ``J(Θ) = W(Θ)ᵀ I W(Θ)`` (docs/paper-notes.md §7).

    Parameters
    ----------
    euler : (N, 3) ZYX Euler angles ``[φ, θ, ψ]`` [rad]
    inertia : (3,) principal moments ``(I_xx, I_yy, I_zz)`` [kg m²]

    Returns
    -------
    (N, 3, 3) symmetric positive-definite matrices (singular at ``cos θ = 0``).
    """
    W = body_rate_matrix(euler)
    return (np.swapaxes(W, -1, -2) * np.asarray(inertia, dtype=float)) @ W


def coriolis_matrix(euler: np.ndarray, euler_rate: np.ndarray, inertia: np.ndarray) -> np.ndarray:
    """Coriolis matrix ``C(Θ, dΘ)`` of eq. (1), exactly as written in docs/paper-notes.md §7.

    This is the reference implementation (Luukkonen 2011, reproducing Raffo et al.
    2010); it satisfies ``C dΘ = J̇ dΘ − ½ ∂(dΘᵀ J dΘ)/∂Θ`` and ``J̇ − 2C`` is
    skew-symmetric.

    Parameters
    ----------
    euler : (N, 3) ZYX Euler angles ``[φ, θ, ψ]`` [rad]
    euler_rate : (N, 3) Euler-angle rates ``[φ̇, θ̇, ψ̇]`` [rad/s]
    inertia : (3,) principal moments ``(I_xx, I_yy, I_zz)`` [kg m²]

    Returns
    -------
    (N, 3, 3) the matrices ``C``.
    """
    euler = np.asarray(euler, dtype=float)
    rate = np.asarray(euler_rate, dtype=float)
    Ixx, Iyy, Izz = (float(x) for x in inertia)
    sf, cf = np.sin(euler[:, 0]), np.cos(euler[:, 0])
    st, ct = np.sin(euler[:, 1]), np.cos(euler[:, 1])
    dphi, dth, dpsi = rate[:, 0], rate[:, 1], rate[:, 2]
    C = np.zeros(euler.shape[:1] + (3, 3))
    C[:, 0, 1] = (Iyy - Izz) * (dth * cf * sf + dpsi * sf**2 * ct) + (Izz - Iyy) * dpsi * cf**2 * ct - Ixx * dpsi * ct
    C[:, 0, 2] = (Izz - Iyy) * dpsi * cf * sf * ct**2
    C[:, 1, 0] = (Izz - Iyy) * (dth * cf * sf + dpsi * sf**2 * ct) + (Iyy - Izz) * dpsi * cf**2 * ct + Ixx * dpsi * ct
    C[:, 1, 1] = (Izz - Iyy) * dphi * cf * sf
    C[:, 1, 2] = -Ixx * dpsi * st * ct + Iyy * dpsi * sf**2 * st * ct + Izz * dpsi * cf**2 * st * ct
    C[:, 2, 0] = (Iyy - Izz) * dpsi * ct**2 * sf * cf - Ixx * dth * ct
    C[:, 2, 1] = (
        (Izz - Iyy) * (dth * cf * sf * st + dphi * sf**2 * ct)
        + (Iyy - Izz) * dphi * cf**2 * ct
        + Ixx * dpsi * st * ct
        - Iyy * dpsi * sf**2 * st * ct
        - Izz * dpsi * cf**2 * st * ct
    )
    C[:, 2, 2] = (Iyy - Izz) * dphi * cf * sf * ct**2 - Iyy * dth * sf**2 * ct * st - Izz * dth * cf**2 * ct * st + Ixx * dth * ct * st
    return C


def coriolis_force(euler: np.ndarray, euler_rate: np.ndarray, inertia: np.ndarray) -> np.ndarray:
    """The product ``C(Θ, dΘ) dΘ`` of eq. (1), ``(N, 3)``, without forming ``C``.

    Parameters
    ----------
    euler : (N, 3) ZYX Euler angles [rad]
    euler_rate : (N, 3) Euler-angle rates [rad/s]
    inertia : (3,) principal moments [kg m²]

    Returns
    -------
    (N, 3) ``C dΘ``, equal to ``coriolis_matrix(euler, euler_rate, inertia) @ dΘ``.
    """
    euler = np.asarray(euler, dtype=float)
    rate = np.asarray(euler_rate, dtype=float)
    phi, theta = euler[:, 0], euler[:, 1]
    moments = tuple(float(x) for x in inertia)
    return coriolis_force_trig(np.sin(phi), np.cos(phi), np.sin(theta), np.cos(theta), rate, moments)


def coriolis_force_trig(sf: np.ndarray, cf: np.ndarray, st: np.ndarray, ct: np.ndarray, euler_rate: np.ndarray, inertia) -> np.ndarray:
    """``C(Θ, dΘ) dΘ`` of eq. (1) from precomputed ``sin φ, cos φ, sin θ, cos θ``, ``(N, 3)``.

    The entries of docs/paper-notes.md §7 collected per component, with
    ``D = I_yy − I_zz``, ``E = I_xx − I_yy sφ² − I_zz cφ²``, ``A± = cθ (D cos 2φ ± I_xx)``::

        (C dΘ)₁ = D sφcφ (θ̇² − ψ̇² cθ²) − A₊ θ̇ψ̇
        (C dΘ)₂ = A₊ φ̇ψ̇ − 2D sφcφ φ̇θ̇ − E sθcθ ψ̇²
        (C dΘ)₃ = 2D sφcφ cθ² φ̇ψ̇ + A₋ φ̇θ̇ − D sφcφ sθ θ̇² + 2E sθcθ θ̇ψ̇

    Parameters
    ----------
    sf, cf, st, ct : (N,) ``sin φ, cos φ, sin θ, cos θ``
    euler_rate : (N, 3) Euler-angle rates [rad/s]
    inertia : three principal moments ``(I_xx, I_yy, I_zz)`` [kg m²] (a tuple of floats is fastest)

    Returns
    -------
    (N, 3) ``C dΘ``.
    """
    Ixx, Iyy, Izz = inertia
    D = Iyy - Izz
    dphi, dth, dpsi = euler_rate[:, 0], euler_rate[:, 1], euler_rate[:, 2]
    s2, c2 = sf * sf, cf * cf
    Dsc = D * sf * cf
    Dcos2 = D * (c2 - s2)
    ct2 = ct * ct
    Estct = (Ixx - Iyy * s2 - Izz * c2) * (st * ct)
    A_plus = ct * (Dcos2 + Ixx)
    A_minus = ct * (Dcos2 - Ixx)
    th_psi = dth * dpsi
    psi2 = dpsi * dpsi
    out = np.empty(euler_rate.shape)
    out[:, 0] = Dsc * (dth * dth - psi2 * ct2) - A_plus * th_psi
    out[:, 1] = dphi * (A_plus * dpsi - 2.0 * Dsc * dth) - Estct * psi2
    out[:, 2] = dphi * (2.0 * Dsc * ct2 * dpsi + A_minus * dth) + dth * (2.0 * Estct * dpsi - Dsc * st * dth)
    return out
