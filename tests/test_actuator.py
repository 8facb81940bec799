"""The rotors' lag in what is learned, against answers no one here wrote.

* :mod:`quadsim.controllers.actuator`: the held command's delivered value and its period mean
  against ``scipy.signal`` (the exact zero-order-hold discretisation of ``1/(T s + 1)``) and
  ``scipy.integrate.quad``; the identified lag of data made by that discretisation.
* :func:`quadsim.learning.actuated.solve_per_axis`: off-policy IRL on a double integrator
  behind a first-order lag, simulated exactly (``scipy.linalg.expm``), against
  ``scipy.linalg.solve_continuous_are`` of the model with the lag.
* The controller's delivered input ``τ_d``: the compiled chain against the numpy path.
"""

from __future__ import annotations

import numpy as np
import pytest
from quadsim.controllers.actuator import decay, delivered_inputs, identify_time_constant, mean_fraction
from quadsim.controllers.irl import solve_off_policy_irl
from scipy.integrate import quad
from scipy.linalg import expm, solve_continuous_are
from scipy.signal import cont2discrete

from quadsim.learning.actuated import axis_indices, delivered_samples, solve_per_axis

PERIOD = 0.004  # s, a 250 Hz attitude loop
LAG = 0.05  # s, the F450's motor lag


def test_delivered_input_is_the_exact_discretisation_of_the_lag():
    rng = np.random.default_rng(0)
    u = rng.normal(size=(2, 200, 3))
    start, mean = delivered_inputs(u, PERIOD, LAG, initial=np.zeros((2, 3)))
    Ad, Bd, *_ = cont2discrete((np.array([[-1 / LAG]]), np.array([[1 / LAG]]), np.eye(1), np.zeros((1, 1))), PERIOD, "zoh")
    y = np.zeros((2, 3))
    for k in range(200):
        np.testing.assert_allclose(start[:, k], y, rtol=0, atol=1e-12)
        y = Ad[0, 0] * y + Bd[0, 0] * u[:, k]
    # the period's mean: (1/dt) ∫ u + (y_k − u) e^{−s/T} ds
    integral, _ = quad(lambda s: np.exp(-s / LAG), 0.0, PERIOD)
    assert mean_fraction(PERIOD, LAG) == pytest.approx(integral / PERIOD, rel=1e-12)
    assert decay(PERIOD, LAG) == pytest.approx(Ad[0, 0], rel=1e-14)
    np.testing.assert_array_equal(delivered_inputs(u, PERIOD, 0.0)[1], u)  # no lag: the command itself


@pytest.mark.parametrize("true_lag", [0.02, 0.05, 0.1])
def test_identified_lag_of_a_lagged_response(true_lag):
    """A response ``a = b · (delivered input) + noise``: the fit finds the lag within the
    search's tolerance (``xatol`` 1e-3 on log T: 0.1 %) plus what the noise (0.1 % of the signal) moves it."""
    rng = np.random.default_rng(1)
    u = rng.normal(size=(3, 3000, 3))
    _, mean = delivered_inputs(u, PERIOD, true_lag)
    response = mean @ np.diag([10.5, 10.5, 0.44]) + 1e-3 * rng.normal(size=mean.shape) * np.array([10.5, 10.5, 0.44])
    fit = identify_time_constant(u, response, PERIOD)
    assert fit.time_constant == pytest.approx(true_lag, rel=0.01)
    assert fit.residual < 1e-3 < fit.residual_without_lag
    none = identify_time_constant(u, u @ np.diag([10.5, 10.5, 0.44]), PERIOD)
    assert none.time_constant == 0.0  # an ideal actuator has no state


def _lagged_double_integrator(b: float) -> tuple[np.ndarray, np.ndarray]:
    """``[e; ė; τ_d]`` with ``ë = b τ_d``, ``dτ_d/dt = (u − τ_d)/T``."""
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, b], [0.0, 0.0, -1.0 / LAG]])
    B = np.array([[0.0], [0.0], [1.0 / LAG]])
    return A, B


def test_per_axis_irl_with_the_lag_matches_the_riccati_solution():
    """Three decoupled axes (the F450's roll, pitch and weak yaw), each behind the lag, flown with a PD
    behaviour policy plus exploration, sampled at 1 kHz: the learned gain of each axis is the ARE's
    within 2 % (the tolerance of the interval quadrature at this sample rate, as in test_irl_oracle)."""
    h, S, K, alpha = 1e-3, 40, 300, 0.1
    b = np.array([10.5, 10.5, 0.44])
    kp, kd = 2.0, 0.3
    rng = np.random.default_rng(2)
    omega = rng.uniform(0.1, 5.0, (3, 40)) * 2 * np.pi
    phase = rng.uniform(0, 2 * np.pi, (3, 40))
    amplitude = np.array([0.004, 0.004, 0.04]) * np.sqrt(2 / 40)
    steps = [expm(np.block([[A, Bm], [np.zeros((1, 4))]]) * h) for A, Bm in map(_lagged_double_integrator, b)]
    x = np.zeros((3, 3))  # per axis [e, ė, τ_d]
    X = np.empty((K * S + 1, 9))
    U = np.empty((K * S, 3))
    for j in range(K * S):
        X[j] = x.T.ravel()  # learning coordinates [e (3); ė (3); τ_d (3)]
        t = j * h
        u = -kp * x[:, 0] - kd * x[:, 1] + amplitude * np.sin(omega * t + phase).sum(axis=1)
        U[j] = u
        for a in range(3):
            x[a] = (steps[a] @ np.append(x[a], u[a]))[:3]
    X[-1] = x.T.ravel()
    idx = np.arange(K)[:, None] * S + np.arange(S + 1)[None, :]
    Q = np.zeros((9, 9))
    Q[:3, :3] = 100.0 * np.eye(3)
    K0 = np.zeros((3, 9))
    K0[:, :6] = np.hstack([kp * np.eye(3), kd * np.eye(3)])

    def solve(intervals, R_, W0_):
        return solve_off_policy_irl(intervals, R_, W0_, 1e-8, 30, 1e10)

    def checks(*_):
        return {
            "converged": True,
            "holdout_residual": 0.0,
            "max_holdout_residual": 1.0,
            "value_min_eigenvalue": 1.0,
            "value_max_eigenvalue": 1.0,
        }

    W, _, report = solve_per_axis(X[idx], U.reshape(K, S, 3), h, alpha, Q, np.eye(3), K0, solve, checks)
    assert report["converged"]
    for a in range(3):
        A, Bm = _lagged_double_integrator(b[a])
        P = solve_continuous_are(A - 0.5 * alpha * np.eye(3), Bm, np.diag([100.0, 0.0, 0.0]), np.eye(1))
        oracle = (Bm.T @ P)[0]
        learned = -W[1 + axis_indices(9, a), a]  # the constant feature, then the linear ones in state order
        np.testing.assert_allclose(learned, oracle, rtol=0.02, atol=0.02 * np.abs(oracle).max())


def test_delivered_samples_run_through_interval_blocks():
    rng = np.random.default_rng(3)
    U = rng.normal(size=(2, 5, 4, 3))
    blocks = delivered_samples(U, 1e-3, LAG)
    flat, _ = delivered_inputs(U.reshape(2, 20, 3), 1e-3, LAG)
    np.testing.assert_array_equal(blocks[:, 1, 0], blocks[:, 0, -1])  # shared ends
    np.testing.assert_array_equal(blocks[:, 4, -1], flat[:, -1])


def test_per_axis_picks_the_reference_rate_where_drag_damps_the_absolute_rate():
    """Yaw with the rotors' drag damping its *absolute* rate, ``ψ̈ = b u − d ψ̇`` with ``ψ̇ = ė + ψ̇_r``,
    tracking a reference of constant rate: in ``[e; ė]`` the data obey no fixed law, in
    ``[e; ė; ψ̇_r]`` they do.  The learner must pick the reference rate for that axis only, and its gain
    must be the ARE's on the model ``[e; ė; ψ̇_r]`` (``dψ̇_r/dt = 0``) within 2 %."""
    h, S, K, alpha = 1e-3, 40, 300, 0.1
    b = np.array([10.5, 10.5, 0.44])
    damping = np.array([0.0, 0.0, 0.58])
    kp, kd = 2.0, 0.3
    rng = np.random.default_rng(5)
    omega = rng.uniform(0.1, 5.0, (3, 40)) * 2 * np.pi
    phase = rng.uniform(0, 2 * np.pi, (3, 40))
    amplitude = np.array([0.004, 0.004, 0.04]) * np.sqrt(2 / 40)
    hold = 0.24  # s, the reference rate changes at interval boundaries
    rates = rng.uniform(-0.01, 0.01, (int(K * S * h / hold) + 1, 3))
    models = []
    for a in range(3):
        A = np.array([[0.0, 1.0, 0.0], [0.0, -damping[a], -damping[a]], [0.0, 0.0, 0.0]])  # [e, ė, ψ̇_r]
        Bm = np.array([[0.0], [b[a]], [0.0]])
        models.append((A, Bm, expm(np.block([[A, Bm], [np.zeros((1, 4))]]) * h)))
    x = np.zeros((3, 3))
    X = np.empty((K, S + 1, 12))  # [e (3); ė (3); ψ̇_r (3); unused velocity stand-in (3)]
    U = np.empty((K, S, 3))
    for k in range(K):
        t0 = k * S * h
        x[:, 2] = rates[int(round(t0 / hold - 0.5 + 1e-9)) if t0 > 0 else 0]  # piecewise-constant reference rate
        for s in range(S + 1):
            X[k, s, :9] = x.T.ravel()
            X[k, s, 9:] = rng.normal(0, 1e-3, 3)  # an optional state the dynamics do not depend on
            if s == S:
                break
            t = t0 + s * h
            u = -kp * x[:, 0] - kd * x[:, 1] + amplitude * np.sin(omega * t + phase).sum(axis=1)
            U[k, s] = u
            for a in range(3):
                x[a] = (models[a][2] @ np.append(x[a], u[a]))[:3]
    Q = np.zeros((12, 12))
    Q[:3, :3] = 100.0 * np.eye(3)
    K0 = np.zeros((3, 12))
    K0[:, :6] = np.hstack([kp * np.eye(3), kd * np.eye(3)])

    def solve(intervals, R_, W0_):
        return solve_off_policy_irl(intervals, R_, W0_, 1e-8, 30, 1e10)

    def checks(intervals, R_, W0_, res, critic, exogenous=()):
        from quadsim.controllers.irl import bellman_residual

        from quadsim.learning.verification import HOLDOUT_EVERY

        held = np.arange(intervals.n_intervals) % HOLDOUT_EVERY == HOLDOUT_EVERY - 1
        fit = solve(intervals.select(~held), R_, W0_)
        ho = bellman_residual(intervals.select(held), R_, fit.critic_weights[-1], fit.actor_weights[-1])
        return {
            "converged": res.converged,
            "holdout_residual": ho,
            "max_holdout_residual": 0.05,
            "value_min_eigenvalue": 1.0,
            "value_max_eigenvalue": 1.0,
        }

    W, _, report = solve_per_axis(X, U, h, alpha, Q, np.eye(3), K0, solve, checks, optional=2)
    picked = [a["optional_states"] for a in report["per_axis"]]
    assert picked[0] == [] and picked[1] == [] and picked[2] == [0]  # the reference rate, for yaw only
    A, Bm, _ = models[2]
    P = solve_continuous_are(A - 0.5 * alpha * np.eye(3), Bm, np.diag([100.0, 0.0, 0.0]), np.eye(1))
    oracle = (Bm.T @ P)[0]
    learned = -W[1 + axis_indices(12, 2)[:3], 2]  # the constant feature first, then the linear ones in order
    np.testing.assert_allclose(learned, oracle, rtol=0.02, atol=0.02 * np.abs(oracle).max())


def test_error_integral_samples_are_the_trapezoidal_integral_over_the_whole_flight():
    from scipy.integrate import cumulative_trapezoid

    from quadsim.learning.actuated import error_integral_samples

    rng = np.random.default_rng(6)
    n, K, S, h = 2, 7, 5, 1e-3
    flat = rng.normal(size=(n, K * S + 1, 12))
    idx = np.arange(K)[:, None] * S + np.arange(S + 1)[None, :]
    blocks = error_integral_samples(flat[:, idx], h)
    want = cumulative_trapezoid(flat[..., 0:3] - flat[..., 6:9], dx=h, axis=1, initial=0.0)
    np.testing.assert_allclose(blocks, want[:, idx], rtol=1e-12, atol=1e-15)


def test_integral_action_is_learned_as_the_riccati_solution_of_the_augmented_model():
    """The oracle with ``Q_integral`` is the ARE of ``[X; ∫e]`` with ``d∫e/dt = e``: checked here against a
    hand-built model for one axis, so that the learning report grades integral action against the right answer."""
    from quadsim.learning.oracle import oracle_gain

    b, q, qi, alpha = 1.0, 10.0, 2.0, 0.1
    K = oracle_gain(np.full(3, b), q * np.eye(3), np.eye(3), alpha, Q_integral=[qi] * 3)
    A = np.array([[0, 1, 0], [0, 0, 0], [1, 0, 0]], dtype=float)  # [e, ė, ∫e]
    B = np.array([[0], [b], [0]], dtype=float)
    P = solve_continuous_are(A - 0.5 * alpha * np.eye(3), B, np.diag([q, 0, qi]), np.eye(1))
    k = (B.T @ P)[0]
    np.testing.assert_allclose(K[0, [0, 3, 12]], k, rtol=1e-9)
    np.testing.assert_allclose(K[0, [6, 9]], -k[:2], rtol=1e-9)  # the reference enters with the opposite sign


def test_simplest_adequate_keeps_a_larger_structure_only_where_it_halves_the_residual():
    from quadsim.learning.actuated import SIMPLER_UNLESS, simplest_adequate

    def c(holdout, ok=True):
        return {"holdout_residual": holdout, "ok": ok}

    def passes(x):
        return x["ok"] and x["holdout_residual"] <= 0.05

    assert simplest_adequate([c(0.03), c(0.02)], passes) == 0  # not halved: the smaller one
    assert simplest_adequate([c(0.03), c(0.03 / SIMPLER_UNLESS - 1e-9)], passes) == 1
    assert simplest_adequate([c(0.2), c(0.01, ok=False), c(0.04)], passes) == 2  # a failing fit is never kept
    assert simplest_adequate([c(0.2), c(0.1)], passes) == 1  # none passes: the smallest residual


def test_the_value_check_leaves_out_the_reference_rate():
    """A value ``V = e² + 2 e v_r·(−2)`` is indefinite on ``[e, v_r]`` but has its minimum in ``e`` for every
    ``v_r``: with ``v_r`` exogenous the check passes, as the closed loop of ``e`` is what it certifies."""
    from types import SimpleNamespace

    from quadsim.controllers.bases import PolynomialBasis
    from quadsim.controllers.irl import ExcitationError, IRLResult

    from quadsim.learning.actuated import weights_of_form
    from quadsim.learning.verification import self_checks

    basis = PolynomialBasis(2, [2])
    W = weights_of_form(basis, np.array([[1.0, -2.0], [-2.0, 0.0]]))
    res = IRLResult(critic_weights=[W], actor_weights=[np.zeros((2, 1))], converged=True)
    lr = SimpleNamespace(tolerance=1e-8, max_iterations=3, max_condition=1e10, max_holdout_residual=0.05)

    class NoData:
        n_intervals = 0

        def select(self, _):
            raise ExcitationError(0, 1, np.inf, 0, 1.0)  # no held-back fit: only the value is checked here

    both = self_checks(NoData(), np.eye(1), np.zeros((2, 1)), res, basis, lr)
    controlled = self_checks(NoData(), np.eye(1), np.zeros((2, 1)), res, basis, lr, exogenous=[1])
    assert both["value_min_eigenvalue"] < 0 < controlled["value_min_eigenvalue"] == pytest.approx(1.0)
