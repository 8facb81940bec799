"""The paper plant, eqs (1)-(8), against statics, rigid-body mechanics and numerical analysis.

Accelerations are read off the plant by one-step finite differences from rest, level:
``dΘ(h) = Θ̈₀ h + Θ⁗₀ h³/6`` there (the jerk vanishes: Θ̈ depends on the state only
through Θ and quadratically through dΘ, both still at rest to first order).  ``Θ⁗₀`` comes
from the Coriolis term (``C/J`` has entries up to ``I_zz/I_xx = 2``, quadratic in dΘ) and,
in the exact model, from ``W(Θ)⁻¹`` turning with the attitude; both give
``|Θ⁗₀| ≲ 4 |Θ̈₀|²``.  Likewise ``ṗ(h)/h`` errs by the tilt, ``≲ b_p u_z |Θ̈₀| h²/6``.
So ``dΘ(h)/h`` and ``ṗ(h)/h`` are within ``h² |Θ̈₀| max(|Θ̈₀|, b_p u_z)`` of the
accelerations at rest; :func:`one_step_tolerance` is ten times that.
"""

import dataclasses

import numpy as np
import pytest
from oracles.paper_plant import BACKENDS, paper_plant
from scipy.integrate import solve_ivp

from quadsim.sim.airframe import G_M, Airframe
from quadsim.sim.faults import Fault, FaultSchedule
from quadsim.sim.plants.base import TeamState
from quadsim.sim.plants.paper_plant import PaperPlant
from quadsim.sim.rotations import body_rate_matrix, euler_to_matrix, thrust_direction

AIRFRAME = Airframe.from_mjcf("models/paper_quad/paper_quad.xml")
MODELS = ("constant", "exact")
E3 = np.array([0.0, 0.0, 1.0])


def commands_for(u_tau, u_z):
    """Rotor commands ω̄² = G_m⁻¹ [u_τ; u_z] of eq. (4), ``(N, 4)``."""
    u_tau = np.atleast_2d(u_tau)
    u = np.column_stack([u_tau, np.broadcast_to(u_z, u_tau.shape[:1])])
    return np.linalg.solve(G_M, u.T).T


def at_rest(n, euler=None):
    """A team at the origin, at rest, with angles ``euler`` (zero by default)."""
    zero = np.zeros((n, 3))
    return TeamState(zero.copy(), zero.copy(), zero.copy() if euler is None else np.array(euler, float), zero.copy())


def flown(model, timestep, state, commands, duration, faults=None, backend="numba"):
    """The state after holding ``commands`` for ``duration`` seconds from ``state``."""
    plant = paper_plant(state.n_quads, AIRFRAME, timestep, faults=faults, attitude_model=model, backend=backend)
    plant.reset(state)
    plant.step(commands, int(round(duration / timestep)))
    return plant.measure()


def one_step_tolerance(angular_acc, u_z, h):
    """Ten times the one-step finite-difference error bound of the module docstring."""
    peak = np.abs(angular_acc).max()
    return 10.0 * h**2 * peak * max(peak, AIRFRAME.b_p * np.max(u_z))


def stacked(state):
    return np.concatenate([state.p, state.v, state.euler, state.euler_rate], axis=1)


def manoeuvre_state(n=1):
    return TeamState(
        np.zeros((n, 3)),
        np.tile([0.5, -0.3, 0.2], (n, 1)),
        np.tile([0.2, -0.1, 0.3], (n, 1)),
        np.tile([1.0, -0.5, 0.8], (n, 1)),
    )


def test_unknown_attitude_model_is_refused():
    with pytest.raises(ValueError, match="constant.*exact"):
        PaperPlant(1, AIRFRAME, 1e-3, attitude_model="quaternion")


def test_unknown_backend_is_refused():
    with pytest.raises(ValueError, match="numba.*numpy"):
        paper_plant(1, AIRFRAME, 1e-3, backend="jax")


@pytest.mark.parametrize("model", MODELS)
def test_hover_holds(model):
    """Σω² = m g / k_w shared by G_m⁻¹, zero angles and rates: at rest for 1 s (docs/paper-notes.md §5).

    Round-off: the commands carry ~1e-16 relative error, i.e. accelerations ≲ 1e-14;
    over 1 s that moves nothing by more than 1e-13, so 1e-12 is the bound.
    """
    hover = commands_for(np.zeros(3), AIRFRAME.hover_command)
    np.testing.assert_allclose(hover, AIRFRAME.hover_command / 4, rtol=1e-15)
    end = flown(model, 1e-3, at_rest(2), np.tile(hover, (2, 1)), 1.0)
    np.testing.assert_allclose(stacked(end), 0.0, atol=1e-12)


@pytest.mark.parametrize("model", MODELS)
def test_torque_inputs_give_b_tau_accelerations(model):
    """At rest and level, u_τ via G_m⁻¹ gives Θ̈ = b_τ ⊙ u_τ (eq. (6)) and no translation."""
    h = 1e-3
    u_tau = np.array([[0.02, -0.03, 0.01], [-0.01, 0.0, -0.02]])
    state = flown(model, h, at_rest(2), commands_for(u_tau, AIRFRAME.hover_command), h)
    expected = AIRFRAME.b_tau * u_tau
    tol = one_step_tolerance(expected, AIRFRAME.hover_command, h)
    np.testing.assert_allclose(state.euler_rate / h, expected, rtol=0, atol=tol)
    np.testing.assert_allclose(state.v / h, 0.0, rtol=0, atol=tol)


@pytest.mark.parametrize("model", MODELS)
def test_tilted_thrust_gives_b_p_acceleration(model):
    """Tilted and at rest with u_τ = 0: Θ̈ = 0 exactly, so p̈ = b_p R(Θ) e3 u_z − g e3 is constant.

    Then v(T) = p̈ T and p(T) = p̈ T²/2 hold to round-off (RK4 is exact on polynomials).
    """
    euler = np.array([[0.3, -0.2, 0.5], [-0.4, 0.25, -2.0]])
    u_z = np.array([12.0, 8.0])
    T = 0.5
    state = flown(model, 1e-3, at_rest(2, euler), commands_for(np.zeros((2, 3)), u_z), T)
    accel = AIRFRAME.b_p * thrust_direction(euler) * u_z[:, None] - AIRFRAME.gravity * E3
    np.testing.assert_allclose(state.euler, euler, rtol=0, atol=1e-14)
    np.testing.assert_allclose(state.v, accel * T, rtol=0, atol=1e-12)
    np.testing.assert_allclose(state.p, 0.5 * accel * T**2, rtol=0, atol=1e-12)


@pytest.mark.parametrize("model", MODELS)
def test_fault_removes_what_eq_8_says(model):
    """Rotor 1 of quad 0 at ρ = 0.5 from t = 0.1 s: hover until then, then the u_Δ of (8).

    With G_m's first column [0, 1, 1, 1], the lost (1−ρ)ω₁² comes off u_θ, u_ψ and u_z;
    quad 1 is healthy and keeps hovering.
    """
    h, rho = 1e-4, 0.5
    faults = FaultSchedule(2, [Fault(quad=0, rotor=0, effectiveness=rho, time=0.1)])
    plant = PaperPlant(2, AIRFRAME, h, faults=faults, attitude_model=model)
    plant.reset(at_rest(2))
    omega2 = np.tile(commands_for(np.zeros(3), AIRFRAME.hover_command), (2, 1))
    plant.step(omega2, int(round(0.1 / h)))
    np.testing.assert_allclose(stacked(plant.measure()), 0.0, atol=1e-12)
    plant.step(omega2, 1)
    after = plant.measure()
    # eq. (8) for quad 0: u_Δz = (1 − ρ_k) · ω̄², u_ΔΘ = [I3 0] G_m (I4 − K_ρ) ω̄²
    K_rho = np.diag([rho, 1.0, 1.0, 1.0])
    u_delta_z = (1.0 - np.diag(K_rho)) @ omega2[0]
    u_delta_theta = (G_M @ (np.eye(4) - K_rho) @ omega2[0])[:3]
    np.testing.assert_allclose(u_delta_theta, np.array([0.0, 1 - rho, 1 - rho]) * omega2[0, 0], rtol=1e-15)
    # eq. (7), level and at rest, nominal inputs at hover: only the uncertainties remain
    expected_p = -AIRFRAME.b_p * u_delta_z * E3
    expected_euler = -AIRFRAME.b_tau * u_delta_theta
    tol = one_step_tolerance(expected_euler, AIRFRAME.hover_command, h)
    np.testing.assert_allclose(after.v[0] / h, expected_p, rtol=0, atol=tol)
    np.testing.assert_allclose(after.euler_rate[0] / h, expected_euler, rtol=0, atol=tol)
    np.testing.assert_allclose(stacked(after)[1], 0.0, atol=1e-12)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("model", MODELS)
def test_rk4_is_fourth_order(model, backend):
    """Halving the step divides the error (against a run at 1/8 of the step) by ~2⁴ = 16.

    Asymptotically the ratio is 16·(1 − 16⁻²·…) ≈ 16; 10–22 leaves room for the
    next term of the error expansion.  The errors (~1e-9, 1e-10) are far above round-off.
    """
    commands = commands_for([0.02, -0.015, 0.01], 11.0)
    state = manoeuvre_state()
    h = 0.01
    reference = stacked(flown(model, h / 8, state, commands, 0.5, backend=backend))
    errors = [np.abs(stacked(flown(model, step, state, commands, 0.5, backend=backend)) - reference).max() for step in (h, h / 2)]
    assert errors[1] > 1e-12
    assert 10.0 < errors[0] / errors[1] < 22.0


def angle_gap(eps, duration=0.2):
    """Constant vs exact attitude models from a state and inputs scaled by ``eps``.

    Returns the largest difference of Θ(T) and the largest change of Θ over the run.
    """
    state = TeamState(np.zeros((1, 3)), np.zeros((1, 3)), eps * np.array([[0.3, -0.2, 0.4]]), eps * np.array([[1.0, -0.5, 0.8]]))
    commands = commands_for(eps * np.array([0.05, -0.03, 0.02]), AIRFRAME.hover_command)
    constant, exact = (flown(m, 1e-3, state, commands, duration).euler for m in MODELS)
    return np.abs(constant - exact).max(), np.abs(exact - state.euler).max()


def test_attitude_models_agree_to_second_order():
    """Both models linearise to Θ̈ = J_Θ⁻¹ τ at Θ = dΘ = 0, so their gap is O(ε²):
    halving the scale of angles, rates and torques divides it by 4 (the O(ε³) rest moves
    the ratio by ~ε, 1 % here).  At ε = 1 (angles ~0.4 rad, rates ~1 rad/s) the gap is a
    measurable fraction of the motion, far above the RK4 error (~1e-12)."""
    gaps = [angle_gap(eps)[0] for eps in (0.02, 0.01, 0.005)]
    assert 3.8 < gaps[0] / gaps[1] < 4.2
    assert 3.8 < gaps[1] / gaps[2] < 4.2
    gap, motion = angle_gap(1.0)
    assert gap > 1e-2 * motion


def rigid_body_flight(state, commands, duration):
    """Independent reference: Newton for p, Euler's equations I ω̇ + ω × I ω = τ and
    Ṙ = R [ω]ₓ for one quadrotor, integrated to 1e-12 by DOP853.  Returns p, v, R, ω."""
    inertia = np.asarray(AIRFRAME.inertia)
    u = G_M @ commands[0]
    kt_kw = AIRFRAME.arm * AIRFRAME.thrust_coeff
    torque = np.array([kt_kw, kt_kw, AIRFRAME.yaw_coeff]) * u[:3]

    def rhs(_, y):
        R, omega = y[6:15].reshape(3, 3), y[15:18]
        accel = AIRFRAME.b_p * u[3] * R[:, 2] - AIRFRAME.gravity * E3
        omega_dot = (torque - np.cross(omega, inertia * omega)) / inertia
        R_dot = R @ np.array([[0, -omega[2], omega[1]], [omega[2], 0, -omega[0]], [-omega[1], omega[0], 0]])
        return np.concatenate([y[3:6], accel, R_dot.ravel(), omega_dot])

    omega0 = body_rate_matrix(state.euler[0]) @ state.euler_rate[0]
    y0 = np.concatenate([state.p[0], state.v[0], euler_to_matrix(state.euler[0]).ravel(), omega0])
    y = solve_ivp(rhs, (0.0, duration), y0, method="DOP853", rtol=1e-12, atol=1e-12).y[:, -1]
    return y[0:3], y[3:6], y[6:15].reshape(3, 3), y[15:18]


@pytest.mark.parametrize("backend", BACKENDS)
def test_exact_model_is_the_rigid_body(backend):
    """The exact-J(Θ) plant flies the rigid body of Euler's equations; the constant one does not.

    RK4 at 1 ms errs by ~1e-13 on this manoeuvre (test above: 1e-10 at 5 ms, ×1/625),
    the reference by ~1e-12; 1e-9 bounds both.  Both backends: the numba kernel solves
    ``J(Θ) Θ̈ = …`` in closed form, the numpy reference by LU.
    """
    state = manoeuvre_state()
    commands = commands_for([0.02, -0.015, 0.01], 11.0)
    T = 0.5
    p, v, R, omega = rigid_body_flight(state, commands, T)
    for model, close in (("exact", True), ("constant", False)):
        end = flown(model, 1e-3, state, commands, T, backend=backend)
        got = np.concatenate([end.p[0], end.v[0], euler_to_matrix(end.euler[0]).ravel()])
        got = np.concatenate([got, body_rate_matrix(end.euler[0]) @ end.euler_rate[0]])
        gap = np.abs(got - np.concatenate([p, v, R.ravel(), omega])).max()
        assert (gap < 1e-9) if close else (gap > 1e-3)


@pytest.mark.parametrize("model", MODELS)
def test_team_equals_single_quadrotors(model):
    """A team of 5 with different states, commands and faults flies as 5 separate plants."""
    rng = np.random.default_rng(5)
    n, h = 5, 1e-3
    state = TeamState(*(rng.uniform(-0.3, 0.3, size=(n, 3)) for _ in range(4)))
    faults = [Fault(quad=1, rotor=2, effectiveness=0.4, time=0.05), Fault(quad=3, rotor=0, effectiveness=0.7, time=0.12)]
    team = PaperPlant(n, AIRFRAME, h, faults=FaultSchedule(n, faults), attitude_model=model)
    singles = []
    for i in range(n):
        own = [dataclasses.replace(f, quad=0) for f in faults if f.quad == i]
        singles.append(PaperPlant(1, AIRFRAME, h, faults=FaultSchedule(1, own), attitude_model=model))
    team.reset(state)
    for i, plant in enumerate(singles):
        plant.reset(TeamState(*(a[i : i + 1] for a in (state.p, state.v, state.euler, state.euler_rate))))
    for _ in range(4):
        commands = AIRFRAME.hover_command / 4 + rng.uniform(-0.1, 0.1, size=(n, 4))
        team.step(commands, 50)
        for i, plant in enumerate(singles):
            plant.step(commands[i : i + 1], 50)
    alone = np.concatenate([stacked(plant.measure()) for plant in singles])
    np.testing.assert_allclose(stacked(team.measure()), alone, rtol=1e-13, atol=1e-13)


def test_rotor_limit_clips_commands():
    """With a rotor limit, commands act as if clipped to [0, limit] (MuJoCo ctrllimited)."""
    limit = 4.0
    limited = dataclasses.replace(AIRFRAME, rotor_limit=limit)
    commands = np.array([[5.0, -1.0, 2.0, 3.0]])
    plants = [PaperPlant(1, limited, 1e-3), PaperPlant(1, AIRFRAME, 1e-3)]
    for plant, cmd in zip(plants, (commands, np.clip(commands, 0.0, limit))):
        plant.reset(at_rest(1))
        plant.step(cmd, 100)
    np.testing.assert_array_equal(stacked(plants[0].measure()), stacked(plants[1].measure()))
    assert not np.allclose(stacked(flown("constant", 1e-3, at_rest(1), commands, 0.1)), stacked(plants[0].measure()))


def test_commands_of_the_wrong_shape_are_refused():
    plant = PaperPlant(2, AIRFRAME, 1e-3)
    plant.reset(at_rest(2))
    with pytest.raises(ValueError, match=r"\(2, 4\)"):
        plant.step(np.ones((1, 4)), 1)


def test_measure_returns_copies():
    """Writing to a measurement changes neither the plant nor the other arrays; each is C-contiguous."""
    state = manoeuvre_state(3)
    plant = PaperPlant(3, AIRFRAME, 1e-3)
    plant.reset(state)
    m = plant.measure()
    m.p[:] = 1.0
    again = plant.measure()
    for got, want in zip((again.p, again.v, again.euler, again.euler_rate), (state.p, state.v, state.euler, state.euler_rate)):
        np.testing.assert_array_equal(got, want)
        assert got.shape == (3, 3) and got.flags["C_CONTIGUOUS"]
    np.testing.assert_array_equal(m.v, state.v)


@pytest.mark.parametrize("backend", BACKENDS)
def test_check_flags_the_bad_quadrotor(backend):
    """A non-finite position propagates silently; check() names the quad and the time."""
    state = at_rest(4)
    plant = paper_plant(4, AIRFRAME, 1e-3, backend=backend)
    plant.reset(state)
    assert plant.check() is None
    state.p[2, 0] = np.nan
    plant.reset(state)
    plant.step(np.full((4, 4), AIRFRAME.hover_command / 4), 7)
    bad = plant.check()
    assert bad is not None and bad.quad == 2 and "non-finite" in bad.message
    assert bad.time == pytest.approx(7e-3)
    state.p[2, 0] = 0.0
    state.v[3, 1] = 2e3  # beyond the 1e3 m/s sanity bound
    plant.reset(state)
    bad = plant.check()
    assert bad is not None and bad.quad == 3 and "speed" in bad.message
