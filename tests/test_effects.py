"""The fidelity effects (quadsim/sim/effects/) against physics and numbers computed independently.

Statistical checks use fixed seeds (deterministic) and tolerances derived from the sample sizes in
the comments: a failure means the model is wrong, not that the dice were unlucky.
"""

from pathlib import Path

import numpy as np
import pytest
from scipy.signal import welch
from scipy.spatial.transform import Rotation

from quadsim.sim.airframe import Airframe
from quadsim.sim.effects import (
    DrydenWind,
    MotorLag,
    Saturation,
    SensorNoise,
    dryden_low_altitude,
    dryden_psd,
    parasitic_drag,
    rotor_drag,
    rotor_speed_scale,
    saturate,
)

REPO = Path(__file__).resolve().parent.parent
F450 = REPO / "models" / "f450" / "f450.xml"
A = 0.225 / np.sqrt(2)  # the X frame: arm 0.225 m at ±45° from the nose
ROTORS = np.array([[A, -A, 0.03], [-A, A, 0.03], [A, A, 0.03], [-A, -A, 0.03]])  # f450.xml sites (PX4 quad X order)


# --- motor lag ----------------------------------------------------------------------------------


@pytest.mark.parametrize("n_steps", [1, 7, 50])
def test_motor_lag_step_reaches_63_percent_after_one_time_constant(n_steps):
    tau = 0.05  # models/f450/README.md
    lag = MotorLag(tau, dt=tau / n_steps, n_quads=3)
    lag.reset(300.0)
    target = np.array([[400.0, 300.0, 200.0, 300.0]] * 3)
    for _ in range(n_steps):
        x = lag.step(target)
    # exact discretisation: after t = τ, x − x0 = (1 − e⁻¹)(u − x0) however τ is cut into steps
    # (round-off only: n multiplications by exp(−h/τ))
    np.testing.assert_allclose((x - 300.0)[:, [0, 2]] / (target - 300.0)[:, [0, 2]], 1 - np.exp(-1), rtol=1e-12)
    assert 1 - np.exp(-1) == pytest.approx(0.632, abs=5e-4)
    np.testing.assert_allclose(x[:, [1, 3]], 300.0, rtol=1e-15)  # no step: stays


def test_motor_lag_per_rotor_time_constants_and_hover_reset():
    tau = np.array([0.03, 0.05, 0.07, 0.05])
    lag = MotorLag(tau, dt=0.001, n_quads=2)
    np.testing.assert_array_equal(lag.reset(310723.98), 310723.98)
    np.testing.assert_array_equal(lag.step(np.full((2, 4), 310723.98)), 310723.98)  # hover holds
    lag.reset(0.0)
    for _ in range(50):  # t = 0.05 s
        x = lag.step(np.ones((2, 4)))
    np.testing.assert_allclose(x, np.broadcast_to(1 - np.exp(-0.05 / tau), (2, 4)), rtol=1e-12)
    # an explicit step length overrides dt: one step of 0.05 s = fifty of 1 ms
    lag.reset(0.0)
    np.testing.assert_allclose(lag.step(np.ones((2, 4)), dt=0.05), x, rtol=1e-12)
    with pytest.raises(ValueError):
        MotorLag(0.0, 0.001, 1)


# --- saturation ---------------------------------------------------------------------------------


def test_saturation_clips_at_the_f450_range():
    low, high = Airframe.from_mjcf(F450).rotor_range  # 0 .. 6.867 N (T/W = 2)
    sat = Saturation.from_range((low, high))
    cmd = np.array([[-5.0, 0.0, 3.1, 7.0], [high, high + 1e-6, -1e-9, 1.0]])
    out = sat(cmd)
    np.testing.assert_array_equal(out, [[0.0, 0.0, 3.1, high], [high, high, 0.0, 1.0]])
    np.testing.assert_array_equal(sat.saturated(cmd), [[True, False, False, True], [False, True, True, False]])
    assert out is not cmd and cmd[0, 0] == -5.0  # the input is not touched
    np.testing.assert_array_equal(Saturation.from_range(None)(cmd), cmd)  # unlimited actuator
    np.testing.assert_array_equal(saturate(cmd, None, 1.0), np.minimum(cmd, 1.0))
    with pytest.raises(ValueError):
        Saturation(1.0, 0.0)


# --- drag ---------------------------------------------------------------------------------------


def random_rotations(n, seed=0):
    return Rotation.random(n, random_state=seed).as_matrix()


def test_rotor_drag_is_minus_k_d_times_in_plane_airspeed():
    k_d = 0.105  # N s/m per rotor, models/f450/README.md
    R = random_rotations(5)
    rng = np.random.default_rng(1)
    # airspeeds in each body's rotor plane: R (a, b, 0)
    v_body = np.column_stack([rng.normal(size=(5, 2)) * 5, np.zeros(5)])
    v = np.einsum("nij,nj->ni", R, v_body)
    f, t = rotor_drag(R, v, ROTORS, k_d)
    # four rotors, each −k_d v: −4 k_d v, to round-off of the rotations
    np.testing.assert_allclose(f, -4 * k_d * v, rtol=1e-12, atol=1e-14)
    # linear: twice the airspeed, twice the force
    np.testing.assert_allclose(rotor_drag(R, 2 * v, ROTORS, k_d)[0], 2 * f, rtol=1e-12, atol=1e-14)
    # moment of forces at the hub height h = 0.03 m above the COM: τ = R ((0, 0, h) × Rᵀ F)
    t_body = np.cross([0.0, 0.0, 0.03], -4 * k_d * v_body)
    np.testing.assert_allclose(t, np.einsum("nij,nj->ni", R, t_body), rtol=1e-12, atol=1e-14)
    # airspeed along the rotor axes (body z) gives no rotor drag
    f_axial, t_axial = rotor_drag(R, 3.0 * R[:, :, 2], ROTORS, k_d)
    np.testing.assert_allclose(f_axial, 0.0, atol=1e-14)
    np.testing.assert_allclose(t_axial, 0.0, atol=1e-14)


def test_rotor_drag_scale_and_rotation():
    k_d = 0.105
    R = np.tile(np.eye(3), (2, 1, 1))
    v = np.array([[1.0, 0, 0], [1.0, 0, 0]])
    hover = 310723.98
    # RotorPy's law: drag ∝ rotor speed ω = sqrt(ω²): rotor 3 of quad 2 at 4× hover ω² drags 2×
    scale = rotor_speed_scale([[hover] * 4, [hover, hover, 4 * hover, hover]], hover)
    np.testing.assert_allclose(scale, [[1, 1, 1, 1], [1, 1, 2, 1]], rtol=1e-15)
    f, t = rotor_drag(R, v, ROTORS, k_d, scale=scale)
    np.testing.assert_allclose(f[:, 0], [-4 * k_d, -5 * k_d], rtol=1e-15)
    # the extra drag of rotor 3 (front left, 3 cm up) pitches and yaws: (A, A, 0.03) × (−k_d, 0, 0) = (0, −0.03 k_d, A k_d)
    np.testing.assert_allclose(t[1] - t[0], [0, -0.03 * k_d, A * k_d], atol=1e-15)
    # a pure yaw rate r, no wind: each rotor moves at r l tangentially; the drags cancel as forces
    # and damp the yaw: τ_z = −4 k_d l² r
    r = 2.0
    f, t = rotor_drag(R[:1], np.zeros((1, 3)), ROTORS, k_d, omega=[[0, 0, r]])
    np.testing.assert_allclose(f, 0.0, atol=1e-15)
    np.testing.assert_allclose(t[0, 2], -4 * k_d * 0.225**2 * r, rtol=1e-12)


def test_parasitic_drag_is_quadratic_in_airspeed():
    c_d = 0.055  # N/(m/s)², models/f450/README.md
    v = np.array([[3.0, 4.0, 0.0], [0.0, 0.0, -2.0], [0.0, 0.0, 0.0]])
    f, t = parasitic_drag(v, c_d)
    # |F| = c_d |v|², against v: 0.055·25 = 1.375 N and 0.055·4 = 0.22 N
    np.testing.assert_allclose(f, [[-1.375 * 0.6, -1.375 * 0.8, 0], [0, 0, 0.22], [0, 0, 0]], rtol=1e-12)
    np.testing.assert_array_equal(t, 0.0)
    np.testing.assert_allclose(parasitic_drag(2 * v, c_d)[0], 4 * f, rtol=1e-12)
    np.testing.assert_allclose(parasitic_drag(v, 0.2, quadratic=False)[0], -0.2 * v)


# --- sensor noise -------------------------------------------------------------------------------

STD = dict(std_p=0.02, std_v=[0.05, 0.05, 0.1], std_euler=0.005, std_euler_rate=0.02)


def test_sensor_noise_has_the_stated_standard_deviations():
    n_quads, n_calls = 500, 20  # n = 10 000 samples per component
    noise = SensorNoise(n_quads, np.random.default_rng(7), **STD)
    true = [np.full((n_quads, 3), c) for c in (1.0, -2.0, 0.3, 0.0)]
    out = np.array([np.concatenate(noise(*true), axis=1) for _ in range(n_calls)]) - np.concatenate(true, axis=1)
    sample = out.reshape(-1, 12)
    n = sample.shape[0]
    stated = np.array([0.02] * 3 + [0.05, 0.05, 0.1] + [0.005] * 3 + [0.02] * 3)
    # Gaussian: the sample std has relative standard error 1/sqrt(2(n−1)) = 0.71 %; 5 of them: 3.5 %
    np.testing.assert_allclose(sample.std(axis=0, ddof=1), stated, rtol=5 / np.sqrt(2 * (n - 1)))
    # zero mean: standard error σ/sqrt(n) = 1 % of σ; 5 of them
    assert np.all(np.abs(sample.mean(axis=0)) < 5 * stated / np.sqrt(n))
    # components independent: |correlation| of independent samples has standard error 1/sqrt(n) = 1 %
    corr = np.corrcoef(sample.T) - np.eye(12)
    assert np.abs(corr).max() < 5 / np.sqrt(n)


@pytest.mark.parametrize("delay", [0, 1, 4])
def test_sensor_delay_is_the_stated_lag(delay):
    noise = SensorNoise(2, np.random.default_rng(0), delay=delay)  # no noise: the values themselves
    z = np.zeros((2, 3))
    outs = []
    for t in range(12):
        p = np.full((2, 3), float(t))
        outs.append(noise(p, 2 * p, z, -p)[0][0, 0])
    # call t returns the sample of call t − k; before that, the first sample
    assert outs == [float(max(t - delay, 0)) for t in range(12)]
    # the other fields ride along: v of the same (delayed) sample
    assert noise(np.full((2, 3), 12.0), np.full((2, 3), 24.0), z, z)[1][1, 2] == 2 * max(12 - delay, 0)


def test_sensor_noise_is_seeded_and_delay_carries_the_noise_of_its_sample():
    a, b, c = (SensorNoise(3, np.random.default_rng(s), delay=2, **STD) for s in (5, 5, 6))
    state = [np.zeros((3, 3))] * 4
    ra = [a(*state) for _ in range(6)]
    rb = [b(*state) for _ in range(6)]
    rc = [c(*state) for _ in range(6)]
    assert all(np.array_equal(x, y) for ta, tb in zip(ra, rb) for x, y in zip(ta, tb))
    assert not np.array_equal(ra[-1][0], rc[-1][0])
    with pytest.raises(TypeError):
        SensorNoise(1, 3)  # a seed is not a Generator: no hidden global state


# --- wind -----------------------------------------------------------------------------------------


def test_dryden_low_altitude_numbers():
    # MIL-F-8785C low altitude at h = 100 ft = 30.48 m, W20 = 10 m/s, by hand:
    # 0.177 + 0.000823·100 = 0.2593;  L_u = 100 / 0.2593^1.2 = 505.3 ft = 154.0 m;  L_w = 100 ft
    # σ_w = 1.0 m/s;  σ_u = 1.0 / 0.2593^0.4 = 1.716 m/s
    L, s = dryden_low_altitude(30.48, 10.0)
    np.testing.assert_allclose(L, [154.0, 154.0, 30.48], rtol=2e-3)
    np.testing.assert_allclose(s, [1.716, 1.716, 1.0], rtol=2e-3)
    # clamped below 10 ft: 1 m is treated as 10 ft
    np.testing.assert_allclose(dryden_low_altitude(1.0, 5.0)[0], dryden_low_altitude(3.048, 5.0)[0])


def test_wind_same_seed_same_gusts_other_seed_other_gusts():
    kw = dict(n_quads=3, dt=0.01, mean_wind=[4.0, 3.0, 0.0], altitude=5.0)
    a = DrydenWind(rng=np.random.default_rng(11), **kw).sample(200)
    b = DrydenWind(rng=np.random.default_rng(11), **kw).sample(200)
    c = DrydenWind(rng=np.random.default_rng(12), **kw).sample(200)
    assert a.shape == (200, 3, 3)
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - c).max() > 0.1
    # each quadrotor gets its own gusts
    assert np.abs(a[:, 0] - a[:, 1]).max() > 0.1
    # no gusts: the constant wind alone
    calm = DrydenWind(rng=np.random.default_rng(11), gusts=False, **kw).sample(5)
    np.testing.assert_array_equal(calm, np.broadcast_to([4.0, 3.0, 0.0], (5, 3, 3)))


def aliased(f, fs, **kw):
    """One-sided PSD of the sampled process: the continuous one folded about Nyquist, Σ_k S(|f + k fs|).

    The tail falls as f⁻²: stopping at |k| = 500 leaves out ≈ 2 ∫_500^∞ C/(k fs)² dk = 2C/(500 fs²),
    1/(2·500) = 0.1 % of the PSD at Nyquist (C/(fs/2)²) and less below it.
    """
    k = np.arange(-500, 501)
    return dryden_psd(np.abs(f[:, None] + k[None, :] * fs), **kw).sum(axis=1)


def test_gust_spectrum_and_variance_match_dryden():
    n_quads, dt, n_steps, nperseg = 64, 0.05, 16384, 2048
    V, h = 10.0, 5.0
    wind = DrydenWind(n_quads, dt, np.random.default_rng(2024), mean_wind=[0.0, V, 0.0], altitude=h)
    gusts = wind.sample(n_steps) - wind.mean_wind  # (T, N, 3) world frame
    uvw = np.einsum("nji,tnj->tni", wind.axes, gusts)  # back to the gust axes
    L, sigma = dryden_low_altitude(h, V)  # W20 = |mean wind| by default, V = |mean wind| (Taylor)
    np.testing.assert_allclose(wind.length[0], L)
    assert np.allclose(wind.axes[0][:, 0], [0, 1, 0])  # u along the mean wind
    # variance: the sample variance of a process with correlation ρ over T_tot = n dt has relative
    # std sqrt(2 Σ ρ² dt / T_tot) ≤ sqrt(2 (L_u/V) / T_tot) per quadrotor (exponential ρ is the
    # widest); 64 independent quadrotors: sqrt(2·3.66/819/64) = 1.2 %; 5 of them: 6 %
    rel = 5 * np.sqrt(2 * (L[0] / V) / (n_steps * dt) / n_quads)
    np.testing.assert_allclose(uvw.var(axis=(0, 1)), sigma**2, rtol=rel)

    # Welch, Hann window, no overlap: K = 8 segments × 64 quadrotors = 512 independent periodograms
    # per bin, each ±100 %: relative std 1/sqrt(K) per bin.  Hann correlates neighbouring bins
    # (ρ² = 4/9 at ±1, 1/36 at ±2), so a band of M bins has relative std sqrt(1.944 / (K M)).
    # Window bias (leakage of the low-frequency peak), computed from the Dryden correlation
    # functions for this set-up, is below 1 % from 0.04 Hz up.  Tolerance: 5 std + 1 %.
    f, S = welch(uvw, fs=1 / dt, window="hann", nperseg=nperseg, noverlap=0, detrend=False, axis=0)
    S = S.mean(axis=1)  # (F, 3): average over quadrotors
    K = (n_steps // nperseg) * n_quads
    edges = np.geomspace(0.04, 10.0, 13)
    worst = []
    for axis, name in enumerate("uvw"):
        expected = aliased(f, 1 / dt, sigma=sigma[axis], length=L[axis], airspeed=V, axis=name)
        wrong = aliased(f, 1 / dt, sigma=sigma[axis], length=L[axis], airspeed=V, axis="v" if name == "u" else "u")
        misses = []
        for lo, hi in zip(edges[:-1], edges[1:]):
            band = (f >= lo) & (f < hi)
            M = band.sum()
            tol = 5 * np.sqrt(1.944 / (K * M)) + 0.01
            ratio = S[band, axis].mean() / expected[band].mean()
            worst.append(abs(ratio - 1) / tol)
            assert abs(ratio - 1) < tol, (name, lo, hi, ratio, tol)
            misses.append(abs(S[band, axis].mean() / wrong[band].mean() - 1) > tol)
        # positive control: the other Dryden form (same σ and L) is rejected in most bands
        assert sum(misses) >= 6, (name, misses)
    assert max(worst) < 1


def test_gust_discretisation_is_exact():
    """White box: the sampled filter's autocovariance C Φᵏ P Cᵀ is the Dryden correlation at t = k h.

    Dryden (MIL-F-8785C): σ² exp(−Vτ/L) along the wind, σ² exp(−Vτ/L)(1 − Vτ/(2L)) across it.
    Exact discretisation (Van Loan) and a stationary start (Lyapunov) leave round-off only.
    """
    V, dt = 10.0, 0.05
    wind = DrydenWind(1, dt, np.random.default_rng(0), mean_wind=[0.0, V, 0.0], altitude=5.0)
    for k in range(3):
        Phi, C, S, Ps = wind._Phi[0, k], wind._C[0, k], wind._S[0, k], wind._P_sqrt[0, k]
        P = Ps @ Ps.T
        np.testing.assert_allclose(Phi @ P @ Phi.T + S @ S.T, P, rtol=1e-12, atol=1e-15)  # stationary
        for lag in (0, 1, 10, 50, 200):
            x = lag * dt * V / wind.length[0, k]
            dryden = wind.sigma[0, k] ** 2 * np.exp(-x) * (1.0 if k == 0 else 1 - x / 2)
            assert C @ np.linalg.matrix_power(Phi, lag) @ P @ C == pytest.approx(dryden, rel=1e-10, abs=1e-14)


def test_wind_axes_follow_the_mean_wind():
    wind = DrydenWind(2, 0.01, np.random.default_rng(0), mean_wind=[[3.0, 0, 0], [0, -2.0, 0]], altitude=[5.0, 50.0])
    np.testing.assert_allclose(wind.axes[0], np.eye(3), atol=1e-15)
    np.testing.assert_allclose(wind.axes[1][:, 0], [0, -1, 0], atol=1e-15)  # u along (0, −1, 0)
    np.testing.assert_allclose(wind.axes[1][:, 2], [0, 0, 1])
    assert wind.length[1, 2] == pytest.approx(50.0) and wind.sigma[1, 2] == pytest.approx(0.2)  # σ_w = 0.1 W20
    np.testing.assert_allclose(wind.airspeed_used, [3.0, 2.0])
    with pytest.raises(TypeError):
        DrydenWind(1, 0.01, 42)


def test_motor_lag_step_mean_is_the_impulse_of_the_continuous_lag():
    """The force a plant holds over a step is the lag's mean over it: its integral, by quadrature, over the step."""
    from scipy.integrate import quad

    tau, h = 0.05, 1e-3
    lag = MotorLag(tau, dt=h, n_quads=1)
    lag.reset(1.0)
    x0 = lag.state.copy()
    mean = lag.step_mean(3.0)
    want = quad(lambda s: 3.0 + (x0[0, 0] - 3.0) * np.exp(-s / tau), 0.0, h)[0] / h
    np.testing.assert_allclose(mean, want, rtol=1e-12)
    np.testing.assert_allclose(lag.state, 3.0 + (x0 - 3.0) * np.exp(-h / tau), rtol=1e-14)
