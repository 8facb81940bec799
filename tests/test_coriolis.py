"""J(Θ) and C(Θ, dΘ) of eq. (1) / docs/paper-notes.md §7 against Lagrangian and rigid-body mechanics.

The oracles are not the formulas under test: ``J̇`` and ``∂(dΘᵀ J dΘ)/∂Θ`` come from
central finite differences of ``J(Θ) = Wᵀ I W``, and the Euler-angle dynamics are checked
against Euler's equations ``I ω̇ + ω × I ω = τ``.

Finite-difference error bound used throughout: a central difference with step ``h`` of a
smooth ``f`` errs by at most ``h² max|f'''| / 6 + ε_mach max|f| / h``.  Here ``f`` is a
product of sines and cosines of angles (derivatives bounded by small integers) times
``I_zz |dΘ|²`` (or ``I_zz |dΘ|``), so with ``h = 1e-5`` the bound is below
``1e-9 · I_zz (1 + |dΘ|)³``; the tolerances below are that bound.
"""

import numpy as np
import pytest
from oracles.coriolis import coriolis_force, coriolis_matrix, euler_inertia

from quadsim.sim.rotations import body_rate_matrix

INERTIA = np.array([3.1e-3, 4.7e-3, 8.3e-3])  # asymmetric: Ixx ≠ Iyy ≠ Izz
H = 1e-5
N = 64


@pytest.fixture
def states():
    """Random Θ with |θ| ≤ 1.2 rad (cos θ ≥ 0.36, away from the ZYX singularity) and rates."""
    rng = np.random.default_rng(20240611)
    euler = rng.uniform([-np.pi, -1.2, -np.pi], [np.pi, 1.2, np.pi], size=(N, 3))
    rate = rng.uniform(-4.0, 4.0, size=(N, 3))
    return euler, rate


def fd_tolerance(rate: np.ndarray) -> np.ndarray:
    """The central-difference bound of the module docstring, per sample ``(N, 1)``."""
    return 1e-9 * INERTIA[2] * (1.0 + np.linalg.norm(rate, axis=1, keepdims=True)) ** 3


def j_dot(euler: np.ndarray, rate: np.ndarray) -> np.ndarray:
    """``dJ/dt`` along the motion ``Θ(t)`` with ``dΘ/dt = rate``, by central differences."""
    return (euler_inertia(euler + H * rate, INERTIA) - euler_inertia(euler - H * rate, INERTIA)) / (2 * H)


def kinetic_gradient(euler: np.ndarray, rate: np.ndarray) -> np.ndarray:
    """``∂(dΘᵀ J(Θ) dΘ)/∂Θ`` at fixed ``dΘ``, by central differences, ``(N, 3)``."""

    def energy(e):
        return np.einsum("ni,nij,nj->n", rate, euler_inertia(e, INERTIA), rate)

    grad = np.empty_like(euler)
    for k in range(3):
        step = np.zeros(3)
        step[k] = H
        grad[:, k] = (energy(euler + step) - energy(euler - step)) / (2 * H)
    return grad


def test_euler_inertia_is_the_kinetic_energy_metric(states):
    """½ dΘᵀ J dΘ = ½ ωᵀ I ω with ω = W dΘ, and J(0) = I."""
    euler, rate = states
    omega = np.einsum("nij,nj->ni", body_rate_matrix(euler), rate)
    lhs = np.einsum("ni,nij,nj->n", rate, euler_inertia(euler, INERTIA), rate)
    np.testing.assert_allclose(lhs, omega**2 @ INERTIA, rtol=1e-13)
    np.testing.assert_allclose(euler_inertia(np.zeros((1, 3)), INERTIA)[0], np.diag(INERTIA), rtol=0, atol=1e-18)


def test_coriolis_is_the_lagrangian_velocity_term(states):
    """C dΘ = J̇ dΘ − ½ ∂(dΘᵀ J dΘ)/∂Θ (Euler-Lagrange with L = ½ dΘᵀ J dΘ)."""
    euler, rate = states
    lhs = np.einsum("nij,nj->ni", coriolis_matrix(euler, rate, INERTIA), rate)
    rhs = np.einsum("nij,nj->ni", j_dot(euler, rate), rate) - 0.5 * kinetic_gradient(euler, rate)
    assert np.all(np.abs(lhs - rhs) <= fd_tolerance(rate))
    assert np.abs(lhs).max() > 1e3 * fd_tolerance(rate).max()  # the check is not vacuous


def test_jdot_minus_two_c_is_skew(states):
    """J̇ − 2C is skew-symmetric (passivity of the Euler-angle model)."""
    euler, rate = states
    S = j_dot(euler, rate) - 2.0 * coriolis_matrix(euler, rate, INERTIA)
    sym = S + np.swapaxes(S, 1, 2)
    assert np.all(np.abs(sym) <= fd_tolerance(rate)[:, :, None])
    assert np.abs(S).max() > 1e3 * fd_tolerance(rate).max()


def test_coriolis_force_equals_matrix_product(states):
    """The plant's component form equals the reference matrix times dΘ, to round-off."""
    euler, rate = states
    reference = np.einsum("nij,nj->ni", coriolis_matrix(euler, rate, INERTIA), rate)
    scale = INERTIA[2] * np.sum(rate**2, axis=1, keepdims=True)
    assert np.all(np.abs(coriolis_force(euler, rate, INERTIA) - reference) <= 1e-14 * scale)


def test_exact_euler_dynamics_are_eulers_equations(states):
    """J(Θ) Θ̈ + C dΘ = Wᵀ τ gives I ω̇ + ω × I ω = τ with ω = W dΘ, ω̇ = Ẇ dΘ + W Θ̈."""
    euler, rate = states
    torque = np.random.default_rng(7).uniform(-0.05, 0.05, size=(N, 3))
    W = body_rate_matrix(euler)
    rhs = np.einsum("nki,nk->ni", W, torque) - coriolis_force(euler, rate, INERTIA)
    accel = np.linalg.solve(euler_inertia(euler, INERTIA), rhs[:, :, None])[:, :, 0]
    W_dot = (body_rate_matrix(euler + H * rate) - body_rate_matrix(euler - H * rate)) / (2 * H)
    omega = np.einsum("nij,nj->ni", W, rate)
    omega_dot = np.einsum("nij,nj->ni", W_dot, rate) + np.einsum("nij,nj->ni", W, accel)
    euler_eq = INERTIA * omega_dot + np.cross(omega, INERTIA * omega)
    assert np.all(np.abs(euler_eq - torque) <= fd_tolerance(rate))
