"""The fault-tolerant laws (14)/(15), (22)/(23), the attitude references and (4), by hand.

Every expected number here is either written out from the formulas as the paper prints
them (Zhao, Liu, Lewis, eqs (14), (15), (17), (22), (23), (4)), a closed-form steady
state derived in a docstring, or the Riccati solution of ``scipy.linalg``.  Nothing is a
number copied from a run of this code.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
from quadsim.controllers.allocation import G_M, allocate, virtual_inputs
from quadsim.controllers.attitude_reference import exact_attitude_reference, paper_attitude_reference
from quadsim.controllers.formation import FormationConfig, FormationController
from quadsim.controllers.ftc import Compensator, CompensatorConfig, compensated_input, estimator_rate
from quadsim.controllers.observer import DistributedObserver
from quadsim.controllers.policy import PolynomialPolicy
from scipy.linalg import solve_continuous_are
from scipy.optimize import brentq

from quadsim.sim.rotations import thrust_direction

# Double precision, a handful of operations: hand values agree to a few ulp of O(1) numbers.
HAND_TOL = 1e-12
SIGMA = math.exp(-1.0)  # σ(t) = e^{−t} at t = 1 s


# --- one step of (14)/(15) and (22)/(23), by hand -----------------------------------------


def test_norm_law_one_step_by_hand():
    """u* = [3, 0, 4], R = I, û = 0.5, σ = e^{−1}, k_σ = 0.1.

    ‖R u*‖ = 5;  u = ½u* + û² R u* / (‖R u*‖ û + σ) = ½[3, 0, 4] + 0.25 [3, 0, 4] / (2.5 + e^{−1});
    dû/dt = −k_σ σ û + 2 k_σ ‖R u*‖ = −0.1·e^{−1}·0.5 + 2·0.1·5.
    Second quadrotor: u* = [1, −2, 4], R = diag(2, 1, 0.5), û = 1.5:
    R u* = [2, −2, 2], ‖R u*‖ = √12;  u = ½[1, −2, 4] + 2.25 [2, −2, 2] / (√12·1.5 + e^{−1});
    dû/dt = −0.1·e^{−1}·1.5 + 0.2·√12.
    (R differs per quadrotor only in this hand case: the function takes one R, so the second
    quadrotor is evaluated in its own call.)
    """
    u = compensated_input(np.array([[3.0, 0.0, 4.0]]), np.ones(3), np.array([0.5]), SIGMA)
    c = 0.25 / (2.5 + math.exp(-1.0))
    np.testing.assert_allclose(u, [[1.5 + 3 * c, 0.0, 2.0 + 4 * c]], rtol=0, atol=HAND_TOL)
    rate = estimator_rate(np.array([[3.0, 0.0, 4.0]]), np.ones(3), np.array([0.5]), SIGMA, 0.1)
    np.testing.assert_allclose(rate, [-0.1 * math.exp(-1.0) * 0.5 + 2 * 0.1 * 5], rtol=0, atol=HAND_TOL)

    r = np.array([2.0, 1.0, 0.5])
    u2 = compensated_input(np.array([[1.0, -2.0, 4.0]]), r, np.array([1.5]), SIGMA)
    c2 = 2.25 / (math.sqrt(12.0) * 1.5 + math.exp(-1.0))
    np.testing.assert_allclose(u2, [[0.5 + 2 * c2, -1.0 - 2 * c2, 2.0 + 2 * c2]], rtol=0, atol=HAND_TOL)
    rate2 = estimator_rate(np.array([[1.0, -2.0, 4.0]]), r, np.array([1.5]), SIGMA, 0.1)
    np.testing.assert_allclose(rate2, [-0.1 * math.exp(-1.0) * 1.5 + 0.2 * math.sqrt(12.0)], rtol=0, atol=HAND_TOL)


def test_norm_law_rows_are_independent_quadrotors():
    """Two quadrotors in one call give what each gives alone (no mixing across the team)."""
    u_star = np.array([[3.0, 0.0, 4.0], [-1.0, 2.0, 0.5]])
    u_hat = np.array([0.5, 2.0])
    both = compensated_input(u_star, np.ones(3), u_hat, SIGMA)
    for i in range(2):
        alone = compensated_input(u_star[i : i + 1], np.ones(3), u_hat[i : i + 1], SIGMA)
        np.testing.assert_array_equal(both[i], alone[0])
    # second row by hand: ‖u*‖ = √5.25
    s = math.sqrt(1 + 4 + 0.25)
    np.testing.assert_allclose(both[1], 0.5 * u_star[1] + 4.0 * u_star[1] / (s * 2.0 + SIGMA), atol=HAND_TOL)


def test_per_channel_law_one_step_by_hand():
    """Each channel as a scalar subsystem: u* = [3, 0, −4], û = [0.5, 1, 2], R = I, σ = e^{−1}.

    u_1 = 1.5 + 0.25·3/(3·0.5 + σ);  u_2 = 0 (u*_2 = 0);  u_3 = −2 + 4·(−4)/(4·2 + σ);
    dû_j/dt = −0.1 σ û_j + 0.2 |u*_j|  →  [−0.05σ + 0.6, −0.1σ, −0.2σ + 0.8].
    """
    e = math.exp(-1.0)
    u_star = np.array([[3.0, 0.0, -4.0]])
    u_hat = np.array([[0.5, 1.0, 2.0]])
    u = compensated_input(u_star, np.ones(3), u_hat, SIGMA, per_channel=True)
    np.testing.assert_allclose(u, [[1.5 + 0.75 / (1.5 + e), 0.0, -2.0 - 16.0 / (8.0 + e)]], rtol=0, atol=HAND_TOL)
    rate = estimator_rate(u_star, np.ones(3), u_hat, SIGMA, 0.1, per_channel=True)
    np.testing.assert_allclose(rate, [[-0.05 * e + 0.6, -0.1 * e, -0.2 * e + 0.8]], rtol=0, atol=HAND_TOL)
    assert rate.shape == u_hat.shape

    # with R = diag(2, 1, 0.5): R u* = [6, 0, −2]; u_1 = 1.5 + 0.25·6/(6·0.5 + σ), u_3 = −2 + 4·(−2)/(2·2 + σ)
    r = np.array([2.0, 1.0, 0.5])
    u_r = compensated_input(u_star, r, u_hat, SIGMA, per_channel=True)
    np.testing.assert_allclose(u_r, [[1.5 + 1.5 / (3.0 + e), 0.0, -2.0 - 8.0 / (4.0 + e)]], rtol=0, atol=HAND_TOL)
    rate_r = estimator_rate(u_star, r, u_hat, SIGMA, 0.1, per_channel=True)
    np.testing.assert_allclose(rate_r, [[-0.05 * e + 1.2, -0.1 * e, -0.2 * e + 0.4]], rtol=0, atol=HAND_TOL)


def test_compensator_step_uses_the_current_estimate_then_advances_it():
    """Compensator.step(t) returns (14) with û(t) and σ(t), then û ← û + dt·(15) (forward Euler)."""
    cfg = CompensatorConfig(k_sigma=0.1, u_hat0=0.5, sigma_rate=1.0, mode="paper")
    comp = Compensator(1, np.ones(3), cfg)
    u = comp.step(1.0, np.array([[3.0, 0.0, 4.0]]), 0.01)
    c = 0.25 / (2.5 + math.exp(-1.0))
    np.testing.assert_allclose(u, [[1.5 + 3 * c, 0.0, 2.0 + 4 * c]], atol=HAND_TOL)
    np.testing.assert_allclose(comp.u_hat, [0.5 + 0.01 * (-0.05 * math.exp(-1.0) + 1.0)], atol=HAND_TOL)


# --- the practical mode: σ floor and projection -------------------------------------------


def test_sigma_schedule_paper_and_practical():
    """paper: σ = e^{−rate t} for all t; practical: max(e^{−rate t}, floor)."""
    paper = Compensator(1, np.ones(3), CompensatorConfig(0.1, 0.1, sigma_rate=2.0))
    prac = Compensator(1, np.ones(3), CompensatorConfig(0.1, 0.1, 2.0, "practical", sigma_floor=0.1))
    for t in (0.0, 0.5, 1.0, 5.0, 30.0):
        assert paper.sigma(t) == pytest.approx(math.exp(-2.0 * t), rel=1e-14, abs=0)
        assert prac.sigma(t) == pytest.approx(max(math.exp(-2.0 * t), 0.1), rel=1e-14)
    assert prac.sigma(5.0) == 0.1  # e^{−10} < 0.1: the floor holds
    assert paper.sigma(30.0) < 1e-25  # the paper's σ really vanishes (E12)


def test_sigma_of_many_times_at_once_is_sigma_of_each_bit_for_bit():
    """Compensator.sigmas (what the compiled loop takes for all its steps) against sigma per time,
    in both modes, over a 20 s run at 200 Hz and a few odd times: np.array_equal, no tolerance."""
    times = np.concatenate([np.arange(4001) / 200.0, [1e-300, 0.1 + 1e-12, 1e3]])
    for config in (CompensatorConfig(0.1, 0.1, sigma_rate=0.7), CompensatorConfig(0.1, 0.1, 2.0, "practical", sigma_floor=0.05)):
        comp = Compensator(3, np.ones(3), config)
        np.testing.assert_array_equal(comp.sigmas(times), np.array([comp.sigma(t) for t in times]))


def test_practical_projection_clips_estimate_to_bounds():
    """Forward Euler can overshoot; the practical mode projects û onto [0, û_max], the paper does not.

    Upper: û = 0.9, u* = [30, 0, 40] (‖u*‖ = 50), k = 2, dt = 0.01, σ(0) = 1:
    û + dt(−2·0.9 + 4·50) = 2.882 > û_max = 1 → 1.
    Lower: û = 0.5, u* = 0, k = 200, dt = 0.01: û + dt(−200·0.5) = −0.5 → 0 (paper keeps −0.5).
    """
    up = CompensatorConfig(2.0, 0.9, 1.0, "practical", sigma_floor=0.1, u_hat_max=1.0)
    comp = Compensator(1, np.ones(3), up)
    comp.step(0.0, np.array([[30.0, 0.0, 40.0]]), 0.01)
    assert comp.u_hat[0] == 1.0
    paper = Compensator(1, np.ones(3), CompensatorConfig(2.0, 0.9))
    paper.step(0.0, np.array([[30.0, 0.0, 40.0]]), 0.01)
    assert paper.u_hat[0] == pytest.approx(0.9 + 0.01 * (-1.8 + 200.0), abs=HAND_TOL)

    low = Compensator(1, np.ones(3), CompensatorConfig(200.0, 0.5, 1.0, "practical", sigma_floor=0.1, u_hat_max=5.0))
    low.step(0.0, np.zeros((1, 3)), 0.01)
    assert low.u_hat[0] == 0.0
    paper_low = Compensator(1, np.ones(3), CompensatorConfig(200.0, 0.5))
    paper_low.step(0.0, np.zeros((1, 3)), 0.01)
    assert paper_low.u_hat[0] == pytest.approx(-0.5, abs=HAND_TOL)

    per = Compensator(2, np.ones(3), CompensatorConfig(2.0, 0.9, 1.0, "practical", 0.1, 1.0, per_channel=True))
    per.step(0.0, np.array([[30.0, 0.0, -40.0], [0.0, 0.0, 0.0]]), 0.01)
    # channel with |u*| = 30 or 40 overshoots to 1; channel with u* = 0 decays: 0.9 + 0.01(−2·0.9)
    np.testing.assert_allclose(per.u_hat, [[1.0, 0.9 - 0.018, 1.0], [0.9 - 0.018] * 3], atol=HAND_TOL)


def test_unknown_mode_is_an_error():
    with pytest.raises(ValueError, match="mode"):
        Compensator(1, np.ones(3), CompensatorConfig(0.1, 0.1, mode="sliding"))


# --- σ → 0: the law tends to ½u* + û u*/‖u*‖ (E12) -----------------------------------------


@pytest.mark.parametrize("sigma", [1e-2, 1e-4, 1e-6, 1e-9])
def test_vanishing_sigma_limit(sigma):
    """With s = ‖R u*‖: û² R u*/(s û + σ) − û R u*/s = −(û R u*/s)·(σ/(s û))/(1 + σ/(s û)).

    So, with R = I, ‖u(σ) − (½u* + û u*/‖u*‖)‖ = û·ε/(1 + ε), ε = σ/(s û): at most σ/s and, for
    ε ≤ 1, at least σ/(2 s) — the law converges to the limit at exactly first order in σ.
    """
    u_star = np.array([[3.0, 0.0, 4.0], [0.0, -0.2, 0.1]])
    u_hat = np.array([0.5, 3.0])
    s = np.linalg.norm(u_star, axis=1)
    limit = 0.5 * u_star + u_hat[:, None] * u_star / s[:, None]
    gap = np.linalg.norm(compensated_input(u_star, np.ones(3), u_hat, sigma) - limit, axis=1)
    eps = sigma / (s * u_hat)
    np.testing.assert_allclose(gap, u_hat * eps / (1 + eps), rtol=1e-6, atol=1e-15)
    assert np.all(gap <= sigma / s * (1 + 1e-9) + 1e-15)


def test_vanishing_sigma_is_discontinuous_at_zero():
    """σ → 0: across u* = 0 the input jumps by 2û (E12), per channel by 2û_j."""
    sigma = 1e-12
    e = np.array([[1e-6, 0.0, 0.0]])
    u_hat = np.array([0.7])
    jump = compensated_input(e, np.ones(3), u_hat, sigma) - compensated_input(-e, np.ones(3), u_hat, sigma)
    # 2·(½·1e-6 + û·(1 − ε)) with ε = σ/(1e-6 û) ≈ 1.4e-6
    np.testing.assert_allclose(jump[0], [2 * 0.7, 0, 0], atol=1e-5)
    per = compensated_input(np.array([[1e-6, -1e-6, 2.0]]), np.ones(3), np.array([[0.7, 0.3, 0.1]]), sigma, True)
    np.testing.assert_allclose(per[0], [0.7, -0.3, 1.0 + 0.1], atol=1e-5)


# --- a known input loss the plain policy cannot remove --------------------------------------

B_GAIN = 1.0  # b of ẍ = b (u − d)
ALPHA = 0.1
Q_POS = 10.0
DIST = np.array([2.0, -1.0, 0.5])  # constant unknown input loss d
DT = 1e-3
T_END = 20.0
WINDOW = 2.0  # the last WINDOW seconds are the "steady state"


def _lqr_gain() -> np.ndarray:
    """K = [k1, k2] of one axis: ẍ = b u, cost ∫e^{−αt}(q x² + u²), ARE on A − α/2 I."""
    A = np.array([[0.0, 1.0], [0.0, 0.0]])
    B = np.array([[0.0], [B_GAIN]])
    P = solve_continuous_are(A - 0.5 * ALPHA * np.eye(2), B, np.diag([Q_POS, 0.0]), np.eye(1))
    return (B.T @ P)[0]


def _fly_axes(compensator: Compensator | None) -> tuple[np.ndarray, np.ndarray]:
    """Three decoupled axes ẍ = b(u − d) from rest at 0, u* = −K [x; ẋ], u held over DT (exact ZOH).

    Returns positions (steps, 3) and applied inputs (steps, 3).
    """
    k1, k2 = _lqr_gain()
    x, v = np.zeros(3), np.zeros(3)
    n = int(round(T_END / DT))
    xs, us = np.empty((n, 3)), np.empty((n, 3))
    for k in range(n):
        u_star = -(k1 * x + k2 * v)
        u = u_star if compensator is None else compensator.step(k * DT, u_star[None], DT)[0]
        acc = B_GAIN * (u - DIST)
        x, v = x + v * DT + 0.5 * acc * DT**2, v + acc * DT
        xs[k], us[k] = x, u
    return xs, us


def _practical_steady_magnitude(d: float, sigma: float) -> float:
    """s = |u*| at the equilibrium of the practical law with σ at its floor (R = I).

    Equilibrium: ẋ = 0 and u = d (so the plant is at rest), dû/dt = 0:
    −k σ û + 2k s = 0 → û = 2 s/σ;  u = s/2 + û² s/(s û + σ) = s/2 + 4 s³ / (σ (2 s² + σ²)) = |d|.
    The left side increases with s from 0, so the root is unique.  Forward Euler and the exact
    ZOH plant have the same fixed points as the continuous loop, so a simulation that has
    settled sits on it.  The position error is then x = −s/k1 along d.
    """
    return brentq(lambda s: s / 2 + 4 * s**3 / (sigma * (2 * s**2 + sigma**2)) - d, 1e-12, d)


@pytest.fixture(scope="module")
def plain_flight():
    return _fly_axes(None)


def test_plain_policy_keeps_steady_error_d_over_k1(plain_flight):
    """ẍ = b(−k1 x − k2 ẋ − d) rests at x = −d/k1 (closed loop poles −1.21 ± 1.25j: after 18 s
    the transient is e^{−1.21·18} ≈ 3e−10 of its start, so 1e−6 relative is loose)."""
    k1, _ = _lqr_gain()
    xs, _ = plain_flight
    np.testing.assert_allclose(xs[-1], -DIST / k1, rtol=1e-6)
    steady = xs[-int(WINDOW / DT) :]
    np.testing.assert_allclose(steady, np.broadcast_to(-DIST / k1, steady.shape), rtol=1e-6)


@pytest.mark.parametrize("k_sigma", [0.1, 1.0])
def test_paper_compensation_removes_input_loss(plain_flight, k_sigma):
    """Paper mode (σ = e^{−t}, û(0) = 0.1): û grows (15) until û > ‖d‖ and the law holds x near 0.

    Settling: û must first grow past ‖d‖ = 2.29; it grows at 2k‖u*‖ ≈ 2k·2.3 while the error is
    large, i.e. within ~5 s for k = 0.1 and < 1 s for k = 1; the plain loop itself settles in
    ~4/1.21 ≈ 3.3 s.  Over [18, 20] s the error must be below 0.2 of the plain error d/k1.
    """
    xs, us = _fly_axes(Compensator(1, np.ones(3), CompensatorConfig(k_sigma=k_sigma, u_hat0=0.1)))
    plain = np.linalg.norm(plain_flight[0][-1])
    steady = np.linalg.norm(xs[-int(WINDOW / DT) :], axis=1)
    assert np.all(np.isfinite(xs))
    assert steady.max() < 0.2 * plain, (steady.max(), plain)
    # the mean applied input over the window cancels the loss (the plant is at rest on average)
    np.testing.assert_allclose(us[-int(WINDOW / DT) :].mean(axis=0), DIST, atol=0.05 * np.linalg.norm(DIST))


@pytest.mark.parametrize("per_channel", [False, True])
def test_practical_compensation_settles_on_its_closed_form(plain_flight, per_channel):
    """Practical mode (σ ≥ 0.1, k = 2, û ∈ [0, 50]): the error settles at s/k1 of
    :func:`_practical_steady_magnitude` — along d for the norm law, per axis for per-channel.

    For ‖d‖ = 2.29 that is s ≈ 0.14, an error ≈ 6 % of the plain one.  Settling: σ reaches its
    floor at t = ln 10 = 2.3 s; the estimator's decay rate is k σ_floor = 0.2/s but its drive
    2 k s is large while the error is large, so by 18 s (≥ 3.6 decay times after the floor) the
    state is at the fixed point to better than 1e−3 relative.
    """
    cfg = CompensatorConfig(2.0, 0.1, 1.0, "practical", sigma_floor=0.1, u_hat_max=50.0, per_channel=per_channel)
    comp = Compensator(1, np.ones(3), cfg)
    xs, us = _fly_axes(comp)
    k1, _ = _lqr_gain()
    if per_channel:
        s = np.array([_practical_steady_magnitude(abs(d), 0.1) for d in DIST]) * np.sign(DIST)
        expected_x = -s / k1
        expected_u_hat = 2 * np.abs(s) / 0.1
    else:
        s = _practical_steady_magnitude(float(np.linalg.norm(DIST)), 0.1)
        expected_x = -s / k1 * DIST / np.linalg.norm(DIST)
        expected_u_hat = 2 * s / 0.1
    np.testing.assert_allclose(xs[-1], expected_x, rtol=1e-3)
    np.testing.assert_allclose(comp.u_hat[0], expected_u_hat, rtol=1e-3)
    np.testing.assert_allclose(us[-1], DIST, rtol=1e-3)
    plain = np.linalg.norm(plain_flight[0][-1])
    assert np.linalg.norm(xs[-int(WINDOW / DT) :], axis=1).max() < 0.2 * plain
    # a continuous law: no jumps in the steady window (paper mode jumps by ~2û there, E12)
    assert np.abs(np.diff(us[-int(WINDOW / DT) :], axis=0)).max() < 1e-3


def test_signed_estimate_removes_the_loss_exactly(plain_flight):
    """Signed practical estimator: u = u* + û, dû/dt = k(u* − λû) with λ = 0 is integral action.

    At its fixed point dû/dt = 0 needs u* = 0, i.e. x = ẋ = 0, and the plant at rest needs
    u = d, so û = d: the loss is cancelled with zero steady error (the bound law cannot do
    this without σ → 0).  Closed loop per axis: s³ + k2 s² + k1 s + k k1 (b = 1) — Hurwitz
    for k < k2 (Routh: k2·k1 > k·k1); with k = 1 < k2 ≈ 2.4 the slowest pole is ≈ −0.6, so by
    18 s the error is below e^{−0.6·18} ≈ 2e−5 of d/k1: assert 1e−3 of the plain error.
    """
    cfg = CompensatorConfig(1.0, 0.0, 1.0, "practical", sigma_floor=0.0, u_hat_max=50.0, per_channel=True, signed=True)
    comp = Compensator(1, np.ones(3), cfg)
    xs, us = _fly_axes(comp)
    plain = np.linalg.norm(plain_flight[0][-1])
    assert np.linalg.norm(xs[-1]) < 1e-3 * plain
    np.testing.assert_allclose(comp.u_hat[0], DIST, rtol=1e-3)
    np.testing.assert_allclose(us[-1], DIST, rtol=1e-3)


def test_signed_estimate_is_zero_in_healthy_flight():
    """With no loss and no error, u* = 0 and the signed estimate stays 0: u = u* exactly."""
    cfg = CompensatorConfig(5.0, 0.0, 1.0, "practical", u_hat_max=50.0, per_channel=True, signed=True, leak=1e-4)
    comp = Compensator(2, np.ones(3), cfg)
    u_star = np.array([[0.3, -0.2, 0.1], [0.0, 0.0, 0.0]])
    np.testing.assert_array_equal(comp.step(0.0, u_star, 0.01), u_star)  # û(0) = 0
    np.testing.assert_allclose(comp.u_hat, 0.01 * 5.0 * u_star)  # one Euler step of k(R u* − λ·0)


# --- attitude references (17) and the exact inversion (E13); allocation (4) ------------------


def test_exact_inversion_reproduces_position_input():
    """u_z R(Θ_r) e3 = u_p for random u_p and yaw (E13), to rounding of O(‖u_p‖) numbers."""
    rng = np.random.default_rng(7)
    n = 200
    u_p = rng.normal(size=(n, 3)) * 3.0
    u_p[:, 2] = np.abs(u_p[:, 2]) + 0.5  # thrust up, as in flight...
    u_p[:10, 2] *= -1.0  # ...and a few pointing down: the inversion holds for any u_p ≠ 0
    yaw = rng.uniform(-np.pi, np.pi, n)
    u_z, phi, theta = exact_attitude_reference(u_p, yaw)
    np.testing.assert_allclose(u_z, np.linalg.norm(u_p, axis=1), rtol=1e-14)
    back = thrust_direction(np.stack([phi, theta, yaw], axis=1)) * u_z[:, None]
    np.testing.assert_allclose(back, u_p, rtol=0, atol=1e-12 * np.abs(u_p).max())


def test_paper_reference_with_level_attitude_by_hand():
    """(17) at Θ = 0: u_z = u_pz, φ_r = asin(−u_py/u_pz), θ_r = asin(u_px/u_pz)."""
    u_p = np.array([[0.5, -0.3, 9.81], [-1.0, 2.0, 8.0]])
    u_z, phi, theta = paper_attitude_reference(u_p, np.zeros((2, 3)))
    np.testing.assert_allclose(u_z, u_p[:, 2], rtol=1e-15)
    np.testing.assert_allclose(phi, np.arcsin(-u_p[:, 1] / u_p[:, 2]), rtol=1e-14)
    np.testing.assert_allclose(theta, np.arcsin(u_p[:, 0] / u_p[:, 2]), rtol=1e-14)


def test_paper_reference_agrees_with_exact_at_its_fixed_point():
    """When the current angles are the reference ones, (17) returns them: it and E13 agree."""
    rng = np.random.default_rng(3)
    n = 100
    euler = np.column_stack([rng.uniform(-0.5, 0.5, n), rng.uniform(-0.5, 0.5, n), rng.uniform(-1.2, 1.2, n)])
    u_z = rng.uniform(5.0, 15.0, n)
    u_p = thrust_direction(euler) * u_z[:, None]
    z_paper, phi_paper, theta_paper = paper_attitude_reference(u_p, euler)
    z_exact, phi_exact, theta_exact = exact_attitude_reference(u_p, euler[:, 2])
    # asin near |x| < sin 0.5 has slope ≤ 1.14; inputs carry ~1e−16·u_z/cos ψ cos φ rounding
    for got in ((z_paper, phi_paper, theta_paper), (z_exact, phi_exact, theta_exact)):
        np.testing.assert_allclose(got[0], u_z, rtol=1e-12)
        np.testing.assert_allclose(got[1], euler[:, 0], atol=1e-12)
        np.testing.assert_allclose(got[2], euler[:, 1], atol=1e-12)


def test_allocation_round_trip_and_hover():
    """G_M written from (4) and E1: u_φ = ω2² − ω4², u_θ = ω1² − ω3², u_ψ = ω1² − ω2² + ω3² − ω4², u_z = Σ."""
    by_hand = np.array([[0, 1, 0, -1], [1, 0, -1, 0], [1, -1, 1, -1], [1, 1, 1, 1]], dtype=float)
    np.testing.assert_array_equal(G_M, by_hand)
    rng = np.random.default_rng(11)
    u_tau, u_z = rng.normal(size=(50, 3)), rng.uniform(5, 15, 50)
    cmd = allocate(u_tau, u_z)
    np.testing.assert_allclose(cmd @ by_hand.T, np.column_stack([u_tau, u_z]), atol=1e-13)
    np.testing.assert_allclose(virtual_inputs(cmd), np.column_stack([u_tau, u_z]), atol=1e-13)
    # hover, no torque: each rotor carries a quarter of m g / k_w
    np.testing.assert_allclose(allocate(np.zeros((1, 3)), np.array([9.81])), [[9.81 / 4] * 4], rtol=1e-15)


# --- the formation controller's two gravity modes (E11) -------------------------------------

HOVER = 9.81  # m g / k_w of the paper airframe (m = 1 kg, k_w = 1)


def _model_gain(b, q) -> np.ndarray:
    """3×12 discounted LQR gain of the augmented double integrator (scipy ARE)."""
    A = np.zeros((12, 12))
    A[0:3, 3:6] = np.eye(3)
    A[6:9, 9:12] = np.eye(3)
    B = np.zeros((12, 3))
    B[3:6] = np.diag(b)
    C = np.hstack([np.eye(3), np.zeros((3, 3)), -np.eye(3), np.zeros((3, 3))])
    P = solve_continuous_are(A - 0.5 * ALPHA * np.eye(12), B, C.T @ np.diag(q) @ C, np.eye(3))
    return B.T @ P


def _controller(gravity: str, n: int = 2) -> FormationController:
    Kp = _model_gain(np.ones(3), [10.0] * 3)
    Ka = _model_gain(np.array([41.0, 41.0, 113.0]), [100.0] * 3)
    paper = CompensatorConfig(k_sigma=0.1, u_hat0=0.1, sigma_rate=1.0)
    config = FormationConfig(
        attitude_period=0.005,
        position_every=4,
        position_policy=PolynomialPolicy.linear(np.broadcast_to(Kp, (n, 3, 12))),
        attitude_policy=PolynomialPolicy.linear(np.broadcast_to(Ka, (n, 3, 12))),
        hover_command=np.full(n, HOVER),
        position_compensation=paper,
        attitude_compensation=paper,
        gravity=gravity,
    )
    A0 = np.zeros((6, 6))
    A0[:3, 3:] = np.eye(3)
    observer = DistributedObserver(np.array([[0, 1], [1, 0]]), [1, 0], 80.0, A0, np.zeros((n, 3)))
    return FormationController(config, observer)


def _zero_error_measurement(zeta: np.ndarray) -> SimpleNamespace:
    n = zeta.shape[0]
    return SimpleNamespace(p=zeta[:, :3].copy(), v=zeta[:, 3:].copy(), euler=np.zeros((n, 3)), euler_rate=np.zeros((n, 3)))


@pytest.mark.parametrize("zeta_scale", [0.0, 1.0])
def test_feedforward_gravity_hovers_exactly_at_zero_error(zeta_scale):
    """feedforward: u_p = u_h e3 + comp(u* − u_h e3) and u* − u_h e3 = 0 at zero error, comp(0) = 0.

    At ς = 0 the state is exactly 0 and u_p = [0, 0, u_h] bit for bit.  At a nonzero ς with
    p = p̂_r, ṗ = dp̂_r the gain's two halves cancel to rounding: |K_e|·|p| ε ≈ 10·5·1e−16.
    """
    zeta = zeta_scale * np.array([[1.0, -2.0, 3.0, 0.5, 0.5, 1.0], [-4.0, 0.3, 2.0, 1.0, -1.0, 0.0]])
    ctrl = _controller("feedforward")
    ctrl.reset(zeta0=zeta)
    cmd = ctrl.step(0.0, _zero_error_measurement(zeta), np.zeros(6))
    expected = np.tile([0.0, 0.0, HOVER], (2, 1))
    if zeta_scale == 0.0:
        np.testing.assert_array_equal(ctrl.signals["u_p"], expected)
    else:
        np.testing.assert_allclose(ctrl.signals["u_p"], expected, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ctrl.signals["euler_ref"][:, :2], 0.0, atol=1e-13)
    np.testing.assert_allclose(cmd, np.full((2, 4), HOVER / 4), atol=1e-12)


def test_literal_gravity_puts_hover_through_the_law():
    """literal: u_p = ½u* + û² u*/(‖u*‖ û + σ) with u* = [0, 0, u_h], û(0) = 0.1, σ(0) = 1:
    u_pz = 9.81/2 + 0.01·9.81/(0.981 + 1) ≈ 4.95 — half the hover thrust (E11)."""
    ctrl = _controller("literal")
    zeta = np.zeros((2, 6))
    ctrl.reset(zeta0=zeta)
    ctrl.step(0.0, _zero_error_measurement(zeta), np.zeros(6))
    u_star = np.tile([0.0, 0.0, HOVER], (2, 1))
    np.testing.assert_allclose(ctrl.signals["u_p"], compensated_input(u_star, np.ones(3), np.full(2, 0.1), 1.0), rtol=1e-15)
    by_hand = HOVER / 2 + 0.01 * HOVER / (HOVER * 0.1 + 1.0)
    np.testing.assert_allclose(ctrl.signals["u_p"][:, 2], by_hand, rtol=1e-14)
    np.testing.assert_allclose(ctrl.signals["u_p"][:, :2], 0.0, atol=0)
    # and (15) integrates ‖u*‖ = u_h: after one position period û = 0.1 + T(−0.1·1·0.1 + 0.2·9.81)
    np.testing.assert_allclose(ctrl.pos_comp.u_hat, 0.1 + 0.02 * (-0.01 + 0.2 * HOVER), rtol=1e-14)


def test_unknown_gravity_mode_is_an_error():
    with pytest.raises(ValueError, match="gravity"):
        _controller("sideways")


def test_attitude_law_22_inside_the_controller():
    """(22) in the loop: at zero position error with a tilted, yawed quadrotor, u_p = u_h e3 gives
    Θ_r = (0, 0, ψ_r = 0) and dΘ_r = 0 (first step), so u*_τ = −K_Θ[:, :3] Θ (dΘ = 0) and
    u_τ = ½u*_τ + û² u*_τ/(‖u*_τ‖ û + σ) with û(0) = 0.1, σ(0) = 1, R_Θ = I; the rotors get
    G_M⁻¹ [u_τ; u_h] (4)."""
    ctrl = _controller("feedforward")
    zeta = np.zeros((2, 6))
    ctrl.reset(zeta0=zeta)
    meas = _zero_error_measurement(zeta)
    meas.euler = np.array([[0.1, -0.05, 0.02], [-0.2, 0.1, -0.3]])
    cmd = ctrl.step(0.0, meas, np.zeros(6))
    Ka = _model_gain(np.array([41.0, 41.0, 113.0]), [100.0] * 3)
    u_star = -meas.euler @ Ka[:, :3].T
    s = np.linalg.norm(u_star, axis=1, keepdims=True)
    expected = 0.5 * u_star + 0.01 * u_star / (0.1 * s + 1.0)
    np.testing.assert_allclose(ctrl.signals["u_tau"], expected, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(ctrl.signals["euler_ref"], 0.0, atol=1e-15)
    by_hand = np.array([[0, 1, 0, -1], [1, 0, -1, 0], [1, -1, 1, -1], [1, 1, 1, 1]], dtype=float)
    np.testing.assert_allclose(cmd @ by_hand.T, np.column_stack([expected, np.full(2, HOVER)]), atol=1e-12)


def test_yaw_error_is_wrapped():
    """ψ = −3.1 rad against ψ_r = 3.1 rad is 0.083 rad away, not 6.2: the policy sees the short way."""
    from quadsim.controllers.tracking import angles_near

    got = angles_near(np.array([[0.0, 0.0, -3.1]]), np.array([[0.0, 0.0, 3.1]]))
    np.testing.assert_allclose(got[0, 2] - 3.1, 2 * np.pi - 6.2, atol=1e-12)
    # far from the branch cut nothing changes
    angles = np.array([[0.1, -0.2, 0.3]])
    np.testing.assert_allclose(angles_near(angles, np.zeros((1, 3))), angles, atol=1e-15)


def test_attitude_references_and_the_tilt_limit_are_their_oracles_bit_for_bit():
    """The compiled references (17)/E13 and the thrust-vector limit against numpy's: the same
    expressions in the same order, with the same libm, so the same bits."""
    from oracles import laws
    from quadsim.controllers.attitude_reference import limit_thrust_vector

    rng = np.random.default_rng(5)
    u_p = rng.normal(0, 3, (500, 3))
    u_p[:, 2] = rng.uniform(-2, 15, 500)
    yaw, euler = rng.uniform(-3, 3, 500), rng.uniform(-0.7, 0.7, (500, 3))
    for got, want in ((exact_attitude_reference(u_p, yaw), laws.exact_attitude_reference(u_p, yaw)),
                      (paper_attitude_reference(u_p, euler), laws.paper_attitude_reference(u_p, euler))):  # fmt: skip
        np.testing.assert_array_equal(np.stack(got), np.stack(want))
    got, limited = limit_thrust_vector(u_p, 0.6, 2.0, 14.0)
    want, want_limited = laws.limit_thrust_vector(u_p, 0.6, 2.0, 14.0)
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(limited, want_limited)
    assert 0 < limited.sum() < 500
    inside = u_p[~limited]
    same, none = limit_thrust_vector(inside, 0.6, 2.0, 14.0)
    assert same is inside and not none.any()  # inside the limits the input itself comes back
