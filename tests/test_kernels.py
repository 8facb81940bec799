"""The compiled per-step kernels against independent numpy formulas (``tests/oracles``) and scipy.

quadsim.sim.measure_kernels and the controllers' kernels are numba loops over the team, and the public
array functions are thin wrappers around them; each is checked against its oracle on random
inputs.  Tolerance: where both evaluate the same closed-form expressions in float64, in possibly
different operation order, they agree to a few ulps (1e-13 here); a linear solve instead of the
closed form agrees to its backward error times the condition number.
"""

from __future__ import annotations

import numpy as np
import pytest
from oracles import laws
from quadsim.controllers.effectiveness import euler_rate_matrix, measured_outputs
from quadsim.controllers.kernels import measured_outputs_into
from scipy.spatial.transform import Rotation

from quadsim.sim.measure_kernels import all_within
from quadsim.sim.plants.base import PITCH_LIMIT, SANE_BOUNDS, TeamState, first_bad_quad, surely_sane
from quadsim.sim.rotations import body_rates_to_euler_rates, quat_to_euler

RNG = np.random.default_rng(11)


def test_quat_to_euler_kernel_matches_scipy_and_the_numpy_path():
    quat_xyzw = Rotation.random(64, random_state=3).as_quat()
    quat = quat_xyzw[:, [3, 0, 1, 2]]
    fast = quat_to_euler(quat)
    np.testing.assert_allclose(fast, laws.quat_to_euler(quat), atol=1e-13)
    np.testing.assert_array_equal(quat_to_euler(quat[None])[0], fast)  # any leading shape, the same kernel
    ref = Rotation.from_quat(quat_xyzw).as_euler("ZYX")[:, ::-1]
    np.testing.assert_allclose(fast, ref, atol=1e-12)


def test_body_rates_kernel_matches_the_linear_solve_and_inverts_W():
    """The closed form against LU on ``W`` (backward stable: error ≲ 16 eps cond(W) |dΘ|, cond W ≲ 2/cos² θ)."""
    euler = RNG.uniform([-1.2, -1.2, -np.pi], [1.2, 1.2, np.pi], (40, 3))
    omega = RNG.normal(0, 2, (40, 3))
    fast = body_rates_to_euler_rates(euler, omega)
    tol = 16 * np.finfo(float).eps * 2 / np.cos(euler[:, 1:2]) ** 2 * np.abs(fast).max(axis=1, keepdims=True)
    assert np.all(np.abs(fast - laws.body_rates_to_euler_rates(euler, omega)) <= tol)
    np.testing.assert_array_equal(body_rates_to_euler_rates(euler[None], omega[None])[0], fast)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", euler_rate_matrix(euler), fast), omega, atol=1e-12)


@pytest.mark.parametrize("poison", [None, "nan", "position", "pitch"])
def test_sanity_kernel_agrees_with_the_norm_rule(poison):
    n = 5
    state = [RNG.normal(0, 1, (n, 3)) for _ in range(4)]
    state[2][:, 1] = np.clip(state[2][:, 1], -1.0, 1.0)
    if poison == "nan":
        state[1][3, 2] = np.nan
    elif poison == "position":
        state[0][2, 0] = 2 * SANE_BOUNDS["max_position"]
    elif poison == "pitch":
        state[2][4, 1] = PITCH_LIMIT + 1e-6
    ts = TeamState(*state)
    c = 1 / np.sqrt(3)
    expected = bool(
        np.abs(ts.p).max() < c * SANE_BOUNDS["max_position"]
        and np.abs(ts.v).max() < c * SANE_BOUNDS["max_speed"]
        and np.abs(ts.euler_rate).max() < c * SANE_BOUNDS["max_rate"]
        and np.abs(ts.euler[:, 1]).max() < PITCH_LIMIT
    )
    assert surely_sane(ts, **SANE_BOUNDS) is expected
    assert expected is (poison is None)
    if not expected:
        assert first_bad_quad(ts, **SANE_BOUNDS) is not None
    # non-contiguous views (columns of a state array) work as well
    x = np.concatenate(state, axis=1)
    assert all_within(x[:, 0:3], x[:, 3:6], x[:, 6:9], x[:, 9:12], c * 1e4, c * 1e3, c * 1e3, PITCH_LIMIT) is expected


def test_measured_outputs_kernel_matches_the_numpy_function_and_the_rate_weight():
    n, dt, g, scale = 6, 0.005, 9.81, 4.0
    v0, v1 = RNG.normal(0, 1, (n, 3)), RNG.normal(0, 1, (n, 3))
    e0 = RNG.uniform([-0.8, -0.8, -np.pi], [0.8, 0.8, np.pi], (n, 3))
    e1 = e0 + RNG.normal(0, 0.05, (n, 3))
    e1[0, 2] = e0[0, 2] + 2 * np.pi - 0.01  # a yaw crossing ±π: the wrap must match
    r0, r1 = RNG.normal(0, 1, (n, 3)), RNG.normal(0, 1, (n, 3))
    y, w = np.empty((n, 4)), np.empty(n)
    measured_outputs_into(y, w, v0, v1, e0, e1, r0, r1, dt, g, scale)
    np.testing.assert_allclose(y, measured_outputs(v0, v1, e0, e1, r0, r1, dt, g), rtol=1e-12, atol=1e-10)
    omega = np.einsum("nij,nj->ni", euler_rate_matrix(e1), r1)
    np.testing.assert_allclose(w, 1 / (1 + (omega**2).sum(axis=1) / scale**2), rtol=1e-13)


@pytest.mark.parametrize(
    "config",
    [
        dict(k_sigma=0.3, u_hat0=0.4),  # the paper's law, one û per quadrotor
        dict(k_sigma=0.3, u_hat0=0.4, mode="practical", sigma_floor=0.2, u_hat_max=0.45),  # projected
        dict(k_sigma=0.3, u_hat0=0.4, mode="practical", sigma_floor=0.2, per_channel=True),
        dict(k_sigma=0.3, u_hat0=0.0, mode="practical", per_channel=True, signed=True, leak=0.5, u_hat_max=0.05),
    ],
)
def test_compensator_step_is_laws_14_15_and_the_signed_variant(config):
    """Compensator.step (one compiled call) against eqs (14)/(15) in numpy (the oracles), and the public law functions too."""
    from quadsim.controllers.ftc import Compensator, CompensatorConfig, compensated_input, estimator_rate

    cfg = CompensatorConfig(**config)
    n, r = 4, np.array([1.0, 2.0, 0.5])
    comp = Compensator(n, r, cfg)
    for k in range(20):
        t, dt = 0.02 * k, 0.02
        u_star = RNG.normal(0, 1, (n, 3))
        before = comp.u_hat.copy()
        u = comp.step(t, u_star, dt)
        if cfg.signed:
            expected_u = u_star + before
            expected_hat = np.clip(before + dt * cfg.k_sigma * (u_star * r - cfg.leak * before), -cfg.u_hat_max, cfg.u_hat_max)
        else:
            sigma = comp.sigma(t)
            expected_u = laws.compensated_input(u_star, r, before, sigma, cfg.per_channel)
            rate = laws.estimator_rate(u_star, r, before, sigma, cfg.k_sigma, cfg.per_channel)
            expected_hat = before + dt * rate
            np.testing.assert_allclose(compensated_input(u_star, r, before, sigma, cfg.per_channel), expected_u, rtol=1e-13, atol=1e-15)
            np.testing.assert_allclose(estimator_rate(u_star, r, before, sigma, cfg.k_sigma, cfg.per_channel), rate, rtol=1e-13, atol=1e-15)
            if cfg.mode == "practical":
                expected_hat = np.clip(expected_hat, 0.0, cfg.u_hat_max)
        np.testing.assert_allclose(u, expected_u, rtol=1e-13, atol=1e-15)
        np.testing.assert_allclose(comp.u_hat, expected_hat, rtol=1e-13, atol=1e-15)
        assert np.array_equal(comp.applied, before)
    if cfg.mode == "practical" and np.isfinite(cfg.u_hat_max):
        assert np.abs(comp.u_hat).max() == cfg.u_hat_max  # the projection acted (the case is not vacuous)


def test_affine_policy_and_allocation_kernels_are_the_matrix_products():
    from quadsim.controllers.allocation import G_M, allocate
    from quadsim.controllers.policy import PolynomialPolicy

    n = 5
    gain, offset = RNG.normal(0, 1, (n, 3, 12)), RNG.normal(0, 1, (n, 3))
    X = RNG.normal(0, 1, (n, 12))
    np.testing.assert_allclose(PolynomialPolicy.linear(gain, offset)(X), offset - np.einsum("nmk,nk->nm", gain, X), rtol=1e-12, atol=1e-13)
    u_tau, u_z = RNG.normal(0, 1, (n, 3)), RNG.uniform(5, 10, n)
    w = allocate(u_tau, u_z)
    np.testing.assert_allclose(w @ G_M.T, np.column_stack([u_tau, u_z]), atol=1e-13)  # G_m ω̄² = [u_τ; u_z], eq. (4)


def test_free_joint_state_kernel_reads_each_joint_and_converts_it():
    """MujocoPlant.measure's kernel against indexing qpos/qvel by hand and the numpy conversions."""
    from quadsim.sim.measure_kernels import free_joints_to_state

    n = 4
    qpos_adr, qvel_adr = np.array([2, 9, 16, 30]), np.array([1, 7, 13, 25])
    qpos, qvel = RNG.normal(0, 1, 40), RNG.normal(0, 1, 40)
    quat = RNG.normal(0, 1, (n, 4))
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    for i, a in enumerate(qpos_adr):
        qpos[a + 3 : a + 7] = quat[i]
    out = [np.empty((n, 3)) for _ in range(4)]
    free_joints_to_state(*out, qpos, qvel, qpos_adr, qvel_adr)
    q = qpos[qpos_adr[:, None] + np.arange(7)]
    w = qvel[qvel_adr[:, None] + np.arange(6)]
    euler = laws.quat_to_euler(q[:, 3:])
    np.testing.assert_array_equal(out[0], q[:, :3])
    np.testing.assert_array_equal(out[1], w[:, :3])
    np.testing.assert_allclose(out[2], euler, atol=1e-13)
    np.testing.assert_allclose(out[3], laws.body_rates_to_euler_rates(euler, w[:, 3:]), atol=1e-12)


def test_measured_rates_from_the_quaternion_invert_W_and_keep_the_angles():
    """free_joints_to_state takes sin φ, cos φ, sin θ and cos θ off the quaternion, not from the angles.

    Oracles: the angles bit for bit those of quat_to_euler; W(Θ) dΘ = ω, the body rates back (W
    from the angles); and the rates of body_rates_to_euler_rates (sines and cosines of the angles).
    Tolerances, relative to the rates' size, over tilts up to cos θ = 0.03: θ = asin s carries
    the rounding of s magnified by 1/cos θ, which W's 1/cos θ turns into ``eps / cos θ`` against
    the body rates and, between the two forms of cos θ, into ``eps / cos² θ`` (each 8 eps here;
    up to 4 eps measured over five seeds).
    """
    from quadsim.sim.measure_kernels import free_joints_to_state

    n = 500
    euler = np.column_stack([RNG.uniform(-np.pi, np.pi, n), RNG.uniform(-1.54, 1.54, n), RNG.uniform(-np.pi, np.pi, n)])
    quat = Rotation.from_euler("ZYX", euler[:, ::-1]).as_quat()[:, [3, 0, 1, 2]]
    qpos, qvel = np.zeros(7 * n), RNG.normal(0, 1, 6 * n)
    qpos.reshape(n, 7)[:, 3:] = quat
    out = [np.empty((n, 3)) for _ in range(4)]
    free_joints_to_state(*out, qpos, qvel, np.arange(n) * 7, np.arange(n) * 6)
    omega = qvel.reshape(n, 6)[:, 3:]
    np.testing.assert_array_equal(out[2], quat_to_euler(quat))
    eps, cos_theta = np.finfo(float).eps, np.cos(out[2][:, 1:2])
    scale = np.abs(out[3]).max(axis=1, keepdims=True)
    back = np.einsum("nij,nj->ni", euler_rate_matrix(out[2]), out[3])
    assert np.all(np.abs(back - omega) <= 8 * eps / cos_theta * scale)
    from_angles = body_rates_to_euler_rates(out[2][None], omega[None])[0]
    assert np.all(np.abs(out[3] - from_angles) <= 8 * eps / cos_theta**2 * scale)
    assert not np.array_equal(out[3], from_angles)  # the two forms round apart: this test sees the quaternion form


def test_measured_rates_at_gimbal_lock_are_nan_and_fail_the_screen():
    """At exact gimbal lock (pitch 90°, ``a = b = 0`` in the quaternion) the rates are undefined:
    NaN, which the screen rejects, with no division error out of the kernel; the angles stay finite."""
    from quadsim.sim.measure_kernels import free_joints_to_state, screened_free_joints
    from quadsim.sim.plants.base import screen_limits

    qpos = np.array([0.0, 0.0, 1.0, 0.5, 0.5, 0.5, -0.5])  # 2(wx + yz) = 0 and 1 − 2(x² + y²) = 0
    qvel = np.array([0.0, 0.0, 0.0, 0.1, 0.2, 0.3])
    adr = np.zeros(1, dtype=np.int64)
    out = [np.empty((1, 3)) for _ in range(4)]
    free_joints_to_state(*out, qpos, qvel, adr, adr)
    assert np.isfinite(out[2]).all() and abs(out[2][0, 1]) == pytest.approx(np.pi / 2)
    assert np.isnan(out[3]).all()
    limits = screen_limits(**SANE_BOUNDS)
    assert screened_free_joints(*out, qpos, qvel, adr, adr, np.zeros(8, dtype=np.int32), *limits) is False


def test_screened_free_joints_measures_as_before_and_screens_warnings_and_bounds():
    """The plant's one call per step: the same state as free_joints_to_state, True only with no
    MuJoCo warning counted and every component within surely_sane's limits."""
    from quadsim.sim.measure_kernels import free_joints_to_state, screened_free_joints
    from quadsim.sim.plants.base import screen_limits

    n = 3
    qpos_adr, qvel_adr = np.array([0, 7, 14]), np.array([0, 6, 12])
    qpos, qvel = RNG.normal(0, 1, 21), RNG.normal(0, 1, 18)
    for a in qpos_adr:
        qpos[a + 3 : a + 7] = [1.0, 0.0, 0.0, 0.0]
    want = [np.empty((n, 3)) for _ in range(4)]
    free_joints_to_state(*want, qpos, qvel, qpos_adr, qvel_adr)
    limits = screen_limits(**SANE_BOUNDS)
    warnings = np.zeros(8, dtype=np.int32)

    def screen(qp, qv, w):
        out = [np.empty((n, 3)) for _ in range(4)]
        ok = screened_free_joints(*out, qp, qv, qpos_adr, qvel_adr, w, *limits)
        return ok, out

    ok, got = screen(qpos, qvel, warnings)
    assert ok is True
    for a, b in zip(got, want):
        np.testing.assert_array_equal(a, b)
    assert surely_sane(TeamState(*got), **SANE_BOUNDS)
    warnings[5] = 1
    assert screen(qpos, qvel, warnings)[0] is False
    warnings[5] = 0
    far = qpos.copy()
    far[7] = 1e4  # quadrotor 2 beyond the position bound
    assert screen(far, qvel, warnings)[0] is False
    fast = qvel.copy()
    fast[13] = np.nan
    assert screen(qpos, fast, warnings)[0] is False


def test_angle_wrap_kernels_are_nps_floor_mod_bit_for_bit():
    """``wrap`` and ``near`` skip the floor-mod inside [0, 2π): the results must still be np.mod's, to the last bit."""
    from quadsim.controllers.angles import angles_near, near, wrap, wrap_angles

    a = np.concatenate([RNG.uniform(-20, 20, 1995), [-np.pi, np.pi, 3 * np.pi, -3 * np.pi, 0.0, np.nextafter(np.pi, 0), 1e-300]])
    np.testing.assert_array_equal(np.array([wrap(x) for x in a]), laws.wrap(a))
    np.testing.assert_array_equal(wrap_angles(a.reshape(-1, 7)), laws.wrap(a).reshape(-1, 7))
    ref = RNG.uniform(-4, 4, a.shape)
    np.testing.assert_array_equal(np.array([near(x, r) for x, r in zip(a, ref)]), laws.angles_near(a, ref))
    np.testing.assert_array_equal(angles_near(a.reshape(-1, 7), ref.reshape(-1, 7)), laws.angles_near(a, ref).reshape(-1, 7))
    np.testing.assert_array_equal(angles_near(a[:3], 0.5), laws.angles_near(a[:3], 0.5))  # a reference that broadcasts


def test_thrust_axis_and_W_are_the_oracles():
    """The compiled ``R(Θ) e3`` and ``W(Θ)`` against numpy's: the same expressions, the same bits."""
    from quadsim.controllers.kinematics import euler_rate_matrix, thrust_axis

    euler = RNG.uniform(-np.pi, np.pi, (2, 30, 3))
    np.testing.assert_array_equal(thrust_axis(euler), laws.thrust_axis(euler))
    np.testing.assert_array_equal(euler_rate_matrix(euler), laws.euler_rate_matrix(euler))


def test_body_rates_kernel_is_W_times_the_rates():
    """``W(Θ) dΘ`` compiled against the oracle's matrix product: one term of each row is zero, so the same bits."""
    from quadsim.sim.rotations import euler_rates_to_body_rates

    euler, rate = RNG.uniform(-np.pi, np.pi, (3, 20, 3)), RNG.normal(0, 3, (3, 20, 3))
    want = np.einsum("...ij,...j->...i", laws.euler_rate_matrix(euler), rate)
    np.testing.assert_array_equal(euler_rates_to_body_rates(euler, rate), want)
