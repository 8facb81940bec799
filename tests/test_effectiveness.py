"""Rotor-effectiveness identification, estimation and detection (controllers/effectiveness.py).

Every expected value is computed independently of the code under test: scipy's rotations for
the kinematics, hand-made constant-acceleration motions for the finite differences, a known
``B``/``ρ`` for synthetic data, per-quadrotor ``numpy.linalg`` solves for the least squares and
the closed-form weighted least-squares solution for the recursive estimator.
"""

from __future__ import annotations

import ast
import math
import sys
from pathlib import Path

import numpy as np
import pytest
from quadsim.controllers.detectors import FaultDetector
from quadsim.controllers.effectiveness import (
    EffectivenessEstimator,
    euler_rate_matrix,
    identify_input_map,
    measured_outputs,
    thrust_axis,
)
from scipy.spatial.transform import Rotation

REPO = Path(__file__).resolve().parents[1]
G = 9.81
DT = 0.005  # 200 Hz, the controller's rate
HOVER = G / 4  # ω² per rotor at hover on the paper airframe (k/m = 1)

#: healthy input map of the paper airframe, written out by hand: f = Σ ω² (k/m = 1),
#: ω̇ = diag(41, 41, 113) G_m[:3] ω² with G_m's rows roll [0,1,0,-1], pitch [1,0,-1,0], yaw [1,-1,1,-1]
B_PAPER = np.array(
    [
        [1.0, 1.0, 1.0, 1.0],
        [0.0, 41.0, 0.0, -41.0],
        [41.0, 0.0, -41.0, 0.0],
        [113.0, -113.0, 113.0, -113.0],
    ]
)


def team_maps(n, rng, spread=0.05):
    """N slightly different airframes: B_paper with 5 % random entry errors (still invertible)."""
    return B_PAPER[None] * (1.0 + spread * rng.standard_normal((n, 4, 4)))


# --------------------------------------------------------------------------- kinematics


def test_thrust_axis_and_rate_matrix_match_scipy_rotations():
    rng = np.random.default_rng(1)
    euler = rng.uniform([-1.2, -1.2, -np.pi], [1.2, 1.2, np.pi], (50, 3))
    R = Rotation.from_euler("ZYX", euler[:, ::-1]).as_matrix()  # intrinsic Z-Y-X = Rz(ψ) Ry(θ) Rx(φ)
    np.testing.assert_allclose(thrust_axis(euler), R[:, :, 2], atol=1e-14)
    # ω_body from [ω]× = Rᵀ dR/dt, dR/dt by a central difference (error O(h²) ≈ 1e-10 at h = 1e-5)
    rate = rng.normal(0, 1, (50, 3))
    h = 1e-5
    Rp = Rotation.from_euler("ZYX", (euler + h * rate)[:, ::-1]).as_matrix()
    Rm = Rotation.from_euler("ZYX", (euler - h * rate)[:, ::-1]).as_matrix()
    Omega = np.swapaxes(R, 1, 2) @ (Rp - Rm) / (2 * h)
    omega = np.stack([Omega[:, 2, 1], Omega[:, 0, 2], Omega[:, 1, 0]], axis=1)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", euler_rate_matrix(euler), rate), omega, atol=1e-8)


def test_measured_outputs_exact_for_constant_accelerations():
    """Two motions for which the finite differences are exact (round-off only, ~1e-12)."""
    dt, n = 0.01, 3
    rng = np.random.default_rng(2)
    # (a) constant tilt, constant world acceleration a: f = (a + g e3)·R e3 exactly, ω̇ = 0
    euler = rng.uniform(-0.5, 0.5, (n, 3))
    a = rng.normal(0, 2, (n, 3))
    v0 = rng.normal(0, 1, (n, 3))
    zero = np.zeros((n, 3))
    y = measured_outputs(v0, v0 + a * dt, euler, euler, zero, zero, dt, G)
    R = Rotation.from_euler("ZYX", euler[:, ::-1]).as_matrix()
    np.testing.assert_allclose(y[:, 0], np.einsum("ni,ni->n", a + [0, 0, G], R[:, :, 2]), atol=1e-11)
    np.testing.assert_array_equal(y[:, 1:], 0.0)
    # (b) fixed roll/pitch, yaw accelerating at ψ̈, vertical acceleration a_z: the thrust axis'
    # z-component cφcθ does not depend on ψ, so f = (a_z + g) cφ cθ; ω = ψ̇ [−sθ, sφcθ, cφcθ] and
    # ω̇ = ψ̈ [−sθ, sφcθ, cφcθ] exactly.
    phi, theta, psi0, psidot0, psiddot, az = 0.3, -0.2, 1.0, 0.5, 4.0, 1.7
    t0 = 0.37
    e0 = np.array([[phi, theta, psi0 + psidot0 * t0 + 0.5 * psiddot * t0**2]])
    e1 = np.array([[phi, theta, psi0 + psidot0 * (t0 + dt) + 0.5 * psiddot * (t0 + dt) ** 2]])
    r0 = np.array([[0.0, 0.0, psidot0 + psiddot * t0]])
    r1 = np.array([[0.0, 0.0, psidot0 + psiddot * (t0 + dt)]])
    vz = np.array([[0.0, 0.0, 0.2]])
    y = measured_outputs(vz, vz + [0, 0, az * dt], e0, e1, r0, r1, dt, G)
    expected = [(az + G) * math.cos(phi) * math.cos(theta)] + list(
        psiddot * np.array([-math.sin(theta), math.sin(phi) * math.cos(theta), math.cos(phi) * math.cos(theta)])
    )
    np.testing.assert_allclose(y[0], expected, atol=1e-10)


def test_measured_outputs_midpoint_attitude_wraps_yaw():
    """Yaw crossing ±π: the midpoint is ψ = π (not 0), so a horizontal acceleration along x
    projects on the axis at ψ = π: with φ = 0.2, θ = 0, R e3 = [sφ sψ, −sφ cψ, cφ] = [0, sφ, cφ]."""
    e0 = np.array([[0.2, 0.0, np.pi - 0.01]])
    e1 = np.array([[0.2, 0.0, -np.pi + 0.01]])
    zero = np.zeros((1, 3))
    y = measured_outputs(zero, np.array([[0.0, 1.0, 0.0]]) * DT, e0, e1, zero, zero, DT, 0.0)
    assert y[0, 0] == pytest.approx(math.sin(0.2), abs=1e-12)


# --------------------------------------------------------------------------- batch identification


def excitation(n, T, rng, amplitude=0.5):
    """Hover plus independent uniform dithers on each rotor: excites all 4 columns and the intercept."""
    return HOVER + rng.uniform(-amplitude, amplitude, (n, T, 4))


def test_identify_input_map_noiseless_is_exact():
    rng = np.random.default_rng(3)
    n, T = 3, 40
    B, c = team_maps(n, rng), rng.normal(0, 0.3, (n, 4))
    U = excitation(n, T, rng)
    Y = np.einsum("noj,ntj->nto", B, U) + c[:, None, :]
    fit = identify_input_map(Y, U)
    # round-off: entries of B up to ~120, condition ~1e2 → ~1e-12; 1e-10 leaves two orders
    np.testing.assert_allclose(fit.B, B, atol=1e-10)
    np.testing.assert_allclose(fit.offset, c, atol=1e-10)
    assert np.all(fit.residual_std < 1e-10)
    assert fit.B.shape == (n, 4, 4) and fit.condition.shape == (n,) and np.all(np.isfinite(fit.condition))
    # and without the intercept on data that have none
    fit0 = identify_input_map(Y - c[:, None, :], U, intercept=False)
    np.testing.assert_allclose(fit0.B, B, atol=1e-10)
    np.testing.assert_array_equal(fit0.offset, 0.0)


def test_identify_input_map_noisy_within_standard_errors():
    rng = np.random.default_rng(4)
    n, T = 4, 3000
    sigma = np.array([0.3, 5.0, 5.0, 10.0])  # per output: f [m/s²], ω̇ [rad/s²]
    B, c = team_maps(n, rng), rng.normal(0, 0.3, (n, 4))
    U = excitation(n, T, rng)
    Y = np.einsum("noj,ntj->nto", B, U) + c[:, None, :] + sigma * rng.standard_normal((n, T, 4))
    fit = identify_input_map(Y, U)
    # the standard errors, recomputed per quadrotor with lstsq and (XᵀX)⁻¹
    for i in range(n):
        X = np.hstack([U[i], np.ones((T, 1))])
        theta, *_ = np.linalg.lstsq(X, Y[i], rcond=None)
        np.testing.assert_allclose(fit.B[i], theta[:4].T, rtol=1e-9, atol=1e-9)
        s = np.sqrt(((Y[i] - X @ theta) ** 2).sum(0) / (T - 5))
        np.testing.assert_allclose(fit.residual_std[i], s, rtol=1e-9)
        se = np.sqrt(np.diag(np.linalg.inv(X.T @ X)))[:, None] * s[None, :]
        np.testing.assert_allclose(fit.B_std[i], se[:4].T, rtol=1e-7)
        np.testing.assert_allclose(fit.offset_std[i], se[4], rtol=1e-7)
    # 80 estimates with Gaussian errors: P(any |z| > 5) ≈ 80 · 5.7e-7 < 1e-4
    assert np.all(np.abs(fit.B - B) < 5 * fit.B_std)
    assert np.all(np.abs(fit.offset - c) < 5 * fit.offset_std)
    # residual std: relative sampling error ≈ 1/sqrt(2T) ≈ 1.3 %; 8 % is six of those
    np.testing.assert_allclose(fit.residual_std, np.broadcast_to(sigma, (n, 4)), rtol=0.08)


def test_identify_input_map_rejects_unexciting_data():
    rng = np.random.default_rng(5)
    n, T = 2, 50
    B = team_maps(n, rng)
    hover = np.full((n, T, 4), HOVER)  # pure hover: the ones column = commands / HOVER
    with pytest.raises(ValueError, match="rank deficient"):
        identify_input_map(np.einsum("noj,ntj->nto", B, hover), hover)
    U = excitation(n, T, rng)
    U[1, :, 2] = U[1, :, 0]  # quadrotor 1: rotors 0 and 2 always commanded alike
    with pytest.raises(ValueError, match=r"quadrotor\(s\) \[1\]"):
        identify_input_map(np.einsum("noj,ntj->nto", B, U), U)
    with pytest.raises(ValueError, match="more samples"):
        identify_input_map(np.zeros((1, 5, 4)), excitation(1, 5, rng))


# --------------------------------------------------------------------------- recursive estimation


def hover_run(B, rho_of_k, K, rng, sigma=None, u=None, c=None):
    """Synthetic samples y_k = B diag(ρ_k) u + c + noise; returns Y (K, N, 4), U (K, N, 4)."""
    n = B.shape[0]
    u = np.full((n, 4), HOVER) if u is None else u
    c = np.zeros((n, 4)) if c is None else c
    Y, U = np.empty((K, n, 4)), np.broadcast_to(u, (K, n, 4))
    for k in range(K):
        Y[k] = np.einsum("noj,nj->no", B, rho_of_k(k) * u) + c
        if sigma is not None:
            Y[k] += sigma * rng.standard_normal((n, 4))
    return Y, U


def batch_wls(B, c, sigma, Y, U, lam, P0):
    """The RLS target in closed form: argmin λᵏ(ρ−1)ᵀP0⁻¹(ρ−1) + Σ λ^(k−i)|σ⁻¹(y_i − c − B diag(u_i) ρ)|²."""
    K, n, _ = Y.shape
    out = np.empty((n, 4))
    for i in range(n):
        H = lam**K * np.linalg.inv(P0)
        g = H @ np.ones(4)
        for k in range(K):
            M = (B[i] * U[k, i][None, :]) / sigma[i][:, None]
            w = lam ** (K - 1 - k)
            H, g = H + w * M.T @ M, g + w * M.T @ ((Y[k, i] - c[i]) / sigma[i])
        out[i] = np.linalg.solve(H, g)
    return out


@pytest.mark.parametrize("noisy", [False, True])
def test_rls_is_the_exponentially_weighted_least_squares(noisy):
    """With the projection and the covariance ceiling inactive the recursion equals the batch solution."""
    rng = np.random.default_rng(6)
    n, K, T_f = 3, 150, 0.1
    B, c = team_maps(n, rng), rng.normal(0, 0.1, (n, 4))
    sigma = np.tile([0.2, 2.0, 2.0, 5.0], (n, 1))
    rho_true = np.array([[1, 1, 1, 1], [1, 0.6, 1, 1], [0.9, 1, 1, 0.8]])
    U = HOVER + rng.uniform(-0.3, 0.3, (K, n, 4))  # varying commands, so M_k changes
    Y = np.einsum("noj,knj->kno", B, rho_true * U) + c
    if noisy:
        Y = Y + sigma * rng.standard_normal((K, n, 4))
    est = EffectivenessEstimator(B, c, T_f, DT, residual_std=sigma, P0=0.5)
    for k in range(K):
        est.update(Y[k], U[k])
    # both sides are O(1) sums of ~150 terms with condition ~1e2: 1e-9 is far above round-off
    np.testing.assert_allclose(est.estimate, batch_wls(B, c, sigma, Y, U, est.lam, 0.5 * np.eye(4)), atol=1e-9)
    if not noisy:
        np.testing.assert_allclose(est.estimate, rho_true, atol=1e-9)


def test_rls_tracks_a_step_at_hover_within_the_stated_samples():
    """Constant hover commands, ρ of one rotor steps 1 → 0.55 at a sample the estimator is not told.
    With constant M the weighted LS leaves exactly the fraction λⁿ of the step after n samples
    (the prior's weight λᵏ is < 1e-10 of the data's by then), so 95 % is tracked after
    n95 = ⌈ln 20 · T_f / dt⌉ samples (= 60 for T_f = 0.1 s, dt = 5 ms) and not earlier."""
    rng = np.random.default_rng(7)
    n, T_f, k0, delta = 2, 0.1, 337, 0.45
    B = team_maps(n, rng)
    est = EffectivenessEstimator(B, None, T_f, DT)
    lam = math.exp(-DT / T_f)
    n95 = math.ceil(math.log(20) * T_f / DT)
    assert n95 == 60

    def rho(k):
        r = np.ones((n, 4))
        if k >= k0:
            r[1, 2] = 1 - delta
        return r

    Y, U = hover_run(B, rho, k0 + 2 * n95, rng)
    err = []
    for k in range(len(Y)):
        err.append(est.update(Y[k], U[k]) - rho(k))
    err = np.array(err)
    after = np.arange(1, 2 * n95 + 1)  # samples since the step, inclusive
    np.testing.assert_allclose(err[k0:, 1, 2], delta * lam**after, rtol=1e-6, atol=1e-12)
    assert abs(err[k0 + n95 - 1, 1, 2]) <= 0.05 * delta < abs(err[k0 + n95 - 2, 1, 2])
    # nothing else moves
    mask = np.ones((n, 4), bool)
    mask[1, 2] = False
    assert np.abs(err[:, mask]).max() < 1e-9


def healthy_noise_level():
    """Output noise giving a healthy ρ̂ scatter of ~0.016 at T_f = 0.1 s (checked below), i.e.
    the default threshold 0.15 is ≈ 9 σ: the regime FaultDetector's defaults are sized for."""
    return np.array([0.5, 16.0, 16.0, 40.0])


def predicted_std(B, sigma, lam, u=HOVER):
    """σ² (1−λ)/(1+λ) (M̃ᵀM̃)⁻¹ for constant commands u, per quadrotor: (N, 4)."""
    Mw = B * u / sigma[..., :, None]
    cov = (1 - lam) / (1 + lam) * np.linalg.inv(np.swapaxes(Mw, -1, -2) @ Mw)
    return np.sqrt(np.einsum("nii->ni", cov))


@pytest.fixture(scope="module")
def healthy_noisy_run():
    """60 s of noisy healthy hover for 3 quadrotors: estimates (K, N, 4) and confidences."""
    rng = np.random.default_rng(8)
    n, T_f, K = 3, 0.1, int(60 / DT)
    B, c = team_maps(n, rng), rng.normal(0, 0.1, (n, 4))
    sigma = np.broadcast_to(healthy_noise_level(), (n, 4))
    est = EffectivenessEstimator(B, c, T_f, DT, residual_std=sigma)
    Y, U = hover_run(B, lambda k: 1.0, K, rng, sigma=sigma, c=c)
    R, S = np.empty((K, n, 4)), np.empty((K, n, 4))
    for k in range(K):
        R[k] = est.update(Y[k], U[k])
        S[k] = est.confidence
    return R, S, predicted_std(B, sigma, est.lam)


def test_rls_noise_stays_within_the_predicted_bound(healthy_noisy_run):
    R, S, std = healthy_noisy_run
    settled = slice(int(1.0 / DT), None)  # after 10 T_f
    assert 0.01 < std.max() < 0.03  # the scenario is the one the detector defaults are sized for
    # confidence reports the steady-state standard error: σ̂² is an EW mean over ~80 squared
    # residuals (20 samples × 4 outputs), ±16 % (1σ) in variance, ±8 % in std, floored at 1
    # (which lifts the mean by ~3 %): mean within 6 %, every sample within 35 % (> 4 σ)
    np.testing.assert_allclose(S[settled].mean(axis=0), std, rtol=0.06)
    assert np.all(np.abs(S[settled] / std - 1) < 0.35)
    # the empirical scatter matches (≈ 12000/40 = 300 independent windows: ±4 % → 15 %)
    np.testing.assert_allclose(R[settled].std(axis=0), std, rtol=0.15)
    # bound: |ρ̂ − 1| < 5.5 σ over 11 800 strongly correlated samples (≈ 600 independent):
    # P(exceed) ≈ 600 · 3.8e-8 per rotor
    assert np.all(np.abs(R[settled] - 1) < 5.5 * std)


def test_confidence_shrinks_with_excitation_and_is_bounded_without():
    rng = np.random.default_rng(9)
    n, T_f = 2, 0.1
    B = team_maps(n, rng)
    sigma = np.broadcast_to(healthy_noise_level(), (n, 4))
    est = EffectivenessEstimator(B, None, T_f, DT, residual_std=sigma)
    prior = est.confidence.copy()
    np.testing.assert_allclose(prior, math.sqrt(1.0 / (1 + est.lam)))  # P0 = 1, σ̂² = 1
    # 60 s with the rotors off: no information, forgetting alone would multiply P by λ⁻¹²⁰⁰⁰ = e^600
    off = np.zeros((n, 4))
    for _ in range(int(60 / DT)):
        est.update(sigma * rng.standard_normal((n, 4)), off)
    assert np.all(np.linalg.eigvalsh(est.P) <= est.p_max * (1 + 1e-12))
    assert np.all(est.confidence < 1.3 * prior)  # σ̂² of pure noise ≈ 1 (±16 %)
    np.testing.assert_array_equal(est.estimate, 1.0)  # nothing to learn from, nothing learnt
    # excitation: 1 s of hover brings it to the steady-state standard error, ≥ 10 × smaller
    Y, U = hover_run(B, lambda k: 1.0, int(1 / DT), rng, sigma=sigma)
    for k in range(len(Y)):
        est.update(Y[k], U[k])
    std = predicted_std(B, sigma, est.lam)
    assert np.all(est.confidence < 0.1 * prior)
    np.testing.assert_allclose(est.confidence, std, rtol=0.4)
    np.testing.assert_allclose(est.estimate, 1.0, atol=6 * std.max())


def test_covariance_guard_is_what_keeps_p_bounded():
    """Without the ceiling (p_max = inf) P grows exactly as λ⁻ᵏ P0 on unexcited data — e^50
    after 5 s — while the guarded estimator stays at P0."""
    n, T_f, K = 1, 0.1, int(5 / DT)
    B = team_maps(n, np.random.default_rng(10))
    plain = EffectivenessEstimator(B, None, T_f, DT, p_max=np.inf)
    guarded = EffectivenessEstimator(B, None, T_f, DT)
    for _ in range(K):
        plain.update(np.zeros((n, 4)), np.zeros((n, 4)))
        guarded.update(np.zeros((n, 4)), np.zeros((n, 4)))
    np.testing.assert_allclose(plain.P[0], np.eye(4) * plain.lam**-K, rtol=1e-9)
    np.testing.assert_allclose(guarded.P[0], np.eye(4), rtol=1e-12)


def test_unexcited_rotor_is_flagged_untrustworthy_others_still_identified():
    """Rotor 1 commanded to zero (its column of M vanishes): its ρ is unobservable and its
    confidence sits at the prior level, while ρ_0, ρ_2, ρ_3 (3 columns of an invertible B) are
    identified exactly from noiseless data."""
    rng = np.random.default_rng(11)
    n = 2
    B = team_maps(n, rng)
    u = np.full((n, 4), HOVER)
    u[:, 1] = 0.0
    rho_true = np.array([[0.8, 0.3, 0.9, 1.0], [1.0, 0.3, 0.7, 0.95]])
    est = EffectivenessEstimator(B, None, 0.1, DT)
    Y, U = hover_run(B, lambda k: rho_true, int(10 / DT), rng, u=u)  # unguarded: P_11 ∝ λ⁻²⁰⁰⁰ = e^100
    for k in range(len(Y)):
        est.update(Y[k], U[k])
    seen = [0, 2, 3]
    np.testing.assert_allclose(est.estimate[:, seen], rho_true[:, seen], atol=1e-9)
    np.testing.assert_allclose(est.estimate[:, 1], 1.0, atol=1e-9)  # unobservable: held at the prior
    # σ̂² → 0 on noiseless data but is floored at 1: rotor 1 shows the ceiling sqrt(p_max/(1+λ)),
    # the others (1−λ)/(1+λ) (M_sᵀM_s)⁻¹ of their three columns (MᵀM is block diagonal)
    conf = est.confidence
    np.testing.assert_allclose(conf[:, 1], math.sqrt(1.0 / (1 + est.lam)), rtol=1e-9)
    Ms = (B * u[:, None, :])[:, :, seen]
    cov = (1 - est.lam) / (1 + est.lam) * np.linalg.inv(np.swapaxes(Ms, 1, 2) @ Ms)
    np.testing.assert_allclose(conf[:, seen], np.sqrt(np.einsum("nii->ni", cov)), rtol=1e-6)
    assert np.all(conf[:, seen] < 0.01 * conf[:, 1:2])


# --------------------------------------------------------------------------- detection


def test_detector_no_false_flag_on_healthy_noisy_estimates(healthy_noisy_run):
    R, _, std = healthy_noisy_run
    det = FaultDetector(R.shape[1])
    for k in range(len(R)):
        det.update(k * DT, R[k])
    assert not det.flags.any()
    assert np.isnan(det.first_detection_time).all()
    # and not by luck: the closest healthy estimate stays several σ above the raise level 0.85
    assert R[int(1 / DT) :].min() > 0.85 + 3 * std.max()


def test_detector_delay_is_dwell_plus_estimator_lag():
    """Noiseless step 1 → 0.5 on quadrotor 0, rotor 3, at sample k0.  The estimate after n samples
    is 0.5 + 0.5 λⁿ (see the step test): it first drops below 0.85 at n_c = smallest n with
    0.5 λⁿ < 0.35, i.e. n_c = ⌈ln(0.35/0.5)/ln λ⌉ (ties impossible); the flag follows dwell later."""
    rng = np.random.default_rng(12)
    n, T_f, k0 = 2, 0.1, 401
    B = team_maps(n, rng)
    est, det = EffectivenessEstimator(B, None, T_f, DT), FaultDetector(n)
    lam = math.exp(-DT / T_f)
    n_c = math.ceil(math.log(0.35 / 0.5) / math.log(lam))
    t_cross = (k0 + n_c - 1) * DT  # sample index of the n-th sample since the step
    expected = t_cross + det.dwell

    def rho(k):
        r = np.ones((n, 4))
        if k >= k0:
            r[0, 3] = 0.5
        return r

    Y, U = hover_run(B, rho, k0 + 200, rng)
    raised_at = None
    for k in range(len(Y)):
        flags = det.update(k * DT, est.update(Y[k], U[k]))
        if raised_at is None and flags[0, 3]:
            raised_at = k * DT
    assert raised_at == pytest.approx(expected, abs=1e-9)
    assert det.first_detection_time[0, 3] == pytest.approx(expected, abs=1e-9)
    assert expected - k0 * DT == pytest.approx(n_c * DT - DT + 0.05)  # ≈ lag (8 samples) + dwell
    others = np.ones((n, 4), bool)
    others[0, 3] = False
    assert not det.flags[others].any() and np.isnan(det.first_detection_time[others]).all()


def test_detector_dwell_is_exact_and_short_dips_are_ignored():
    det = FaultDetector(1, threshold=0.15, dwell=0.05)
    low = np.array([[0.8, 1.0, 1.0, 1.0]])
    high = np.ones((1, 4))
    # 10 samples below (0.045 s from first to last): not enough
    for k in range(10):
        assert not det.update(k * DT, low)[0, 0]
    det.update(10 * DT, high)
    # now 11 samples below: raised on the 11th, exactly dwell after the first
    for k in range(11, 22):
        f = det.update(k * DT, low)[0, 0]
        assert f == (k == 21)
    assert det.first_detection_time[0, 0] == pytest.approx(21 * DT)
    assert det.first_detection_time[0, 0] - 11 * DT == pytest.approx(0.05)


def test_detector_hysteresis_does_not_chatter():
    """ρ̂ = 0.87 + 0.04 sin(2π t / 0.03 s) crosses the raise level 0.85 every 15 ms (shorter than
    dwell: never raised).  After a 0.1 s dip it is raised once and stays raised while the same
    oscillation continues below the clear level 0.925; it clears only when ρ̂ > 0.925."""
    det = FaultDetector(1)
    assert det.raise_level == pytest.approx(0.85) and det.clear_level == pytest.approx(0.925)
    t = np.arange(0, 3.0, DT)
    sig = 0.87 + 0.04 * np.sin(2 * np.pi * t / 0.03)
    sig[(t >= 1.0) & (t < 1.1)] = 0.80  # a genuine fault
    sig[t >= 2.5] = 0.95  # recovered
    flags = np.array([det.update(tk, np.array([[s, 1, 1, 1]]))[0, 0] for tk, s in zip(t, sig)])
    assert not flags[t < 1.0].any()
    changes = np.flatnonzero(np.diff(flags.astype(int)))
    assert len(changes) == 2  # one raise, one clear
    assert t[changes[0] + 1] == pytest.approx(1.05) and t[changes[1] + 1] == pytest.approx(2.5)
    assert det.first_detection_time[0, 0] == pytest.approx(1.05)
    det.reset()
    assert not det.flags.any() and np.isnan(det.first_detection_time).all()


# --------------------------------------------------------------------------- the model-free boundary


@pytest.mark.parametrize("module", ["effectiveness.py", "fault_allocation.py"])
def test_modules_import_only_numpy_scipy_stdlib_and_siblings(module):
    path = REPO / "controllers" / module
    siblings = {p.stem for p in (REPO / "controllers").glob("*.py")}
    allowed = {"numpy", "scipy"} | set(sys.stdlib_module_names)
    bad = {"quadsim", "mujoco", "dm_control", "os", "io", "pathlib", "pickle", "json", "importlib", "subprocess"}
    imported = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            imported += [alias.name.split(".")[0] for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level == 0:
                imported.append(node.module.split(".")[0])
            else:
                assert node.level == 1, f"{module}: relative import leaves controllers/"
                assert node.module in siblings, f"{module}: from .{node.module} is not a sibling"
    assert imported, "the scan saw no imports at all"
    assert all(name in allowed and name not in bad for name in imported), imported
