"""The model-free state estimator (controllers/state_estimator.py) against independent answers.

Truths in closed form (constant velocity, constant body rate, scipy's rotations), the Kalman
filter's covariance against scipy's discrete Riccati solution and against the spread of its own
errors over many vehicles, the gyro and accelerometer biases it estimates, and a fix's latency.
"""

import numpy as np
import pytest
from quadsim.controllers.state_estimator import EstimatorConfig, StateEstimator, euler_of, kalman_matrices, rotation_matrix, so3_exp
from scipy.linalg import solve_discrete_are
from scipy.spatial.transform import Rotation

T = 0.004
G = 9.80665


def config(**kw):
    base = dict(
        period=T, accel_std=0.1, accel_bias_walk=1e-4, accel_bias_std=0.05, fix_std=0.01, fix_delay=0, fix_period=T,
        attitude_gain=1.0, bias_gain=0.1, source="fix", gravity=G,
    )  # fmt: skip
    base.update(kw)
    return EstimatorConfig(**base)


def specific_force(R, a_world):
    """f = Rᵀ (a − g), g = −G e3: what an accelerometer reads."""
    return np.einsum("nji,nj->ni", R, a_world + np.array([0.0, 0.0, G]))


def test_rotation_matrix_is_scipys_zyx_and_euler_of_inverts_it():
    rng = np.random.default_rng(0)
    e = rng.uniform([-1.2, -1.2, -3.0], [1.2, 1.2, 3.0], size=(50, 3))
    R = Rotation.from_euler("ZYX", e[:, ::-1]).as_matrix()  # intrinsic z, y, x: R = Rz(ψ) Ry(θ) Rx(φ)
    assert np.allclose(rotation_matrix(e), R, atol=1e-14)
    assert np.allclose(euler_of(R), e, atol=1e-12)


def test_so3_exp_is_scipys_rotation_vector():
    w = np.random.default_rng(3).normal(size=(40, 3)) * np.repeat([1e-9, 1e-4, 1.0, 3.0], 10)[:, None]
    assert np.allclose(so3_exp(w), Rotation.from_rotvec(w).as_matrix(), rtol=0, atol=1e-14)


@pytest.mark.parametrize("source", ["imu", "fix"])
def test_noiseless_constant_velocity_and_rotation_are_tracked_exactly(source):
    """Constant body rate and velocity, exact sensors: the estimate is the truth (to rounding) at every sample."""
    n, steps = 3, 1000
    w = np.array([[0.3, -0.2, 0.5], [0.0, 0.0, -1.0], [0.1, 0.4, 0.0]])  # body rates [rad/s]
    v0 = np.array([[1.0, 0.5, -0.2], [0.0, 0.0, 0.0], [-2.0, 1.0, 0.3]])
    p0 = np.array([[0.0, 0.0, 1.0], [2.0, -1.0, 0.0], [0.5, 0.5, 0.5]])
    e0 = np.array([[0.1, -0.05, 0.3], [0.0, 0.0, 0.0], [-0.2, 0.1, -2.0]])
    R0 = Rotation.from_euler("ZYX", e0[:, ::-1])
    est = StateEstimator(n, config(source=source, attitude_gain=0.0 if source == "imu" else 1.0))
    est.reset(p0, e0)
    est.x[:, :, 1] = v0  # start at the true velocity (the filter's start is at rest)
    worst_p = worst_R = 0.0
    for k in range(1, steps + 1):
        R = (R0 * Rotation.from_rotvec(w * k * T)).as_matrix()  # body rate constant: R(t) = R0 exp([ω t]×)
        p = p0 + v0 * k * T
        fix = (p, euler_of(R)) if k % 5 == 0 else (None, None)
        out = est.step(w, specific_force(R, np.zeros((n, 3))), *fix)
        worst_p = max(worst_p, np.abs(out.p - p).max(), np.abs(out.v - v0).max())
        worst_R = max(worst_R, np.abs(rotation_matrix(out.euler) - R).max())
    # rounding: ~1e-16 per step, growing at most linearly over 1000 steps
    assert worst_R < 1e-11 and worst_p < 1e-9
    assert np.allclose(out.body_rate, w)


def test_kalman_covariance_reaches_the_discrete_riccati_solution():
    A, _, H, Q, R = kalman_matrices(config())
    est = StateEstimator(1, config())
    est.reset(np.zeros((1, 3)), np.zeros((1, 3)))
    up = np.array([[0.0, 0.0, G]])
    for _ in range(20000):
        est.step(np.zeros((1, 3)), up, np.zeros((1, 3)), np.zeros((1, 3)))
    prior = A @ est.P @ A.T + Q  # the next sample's predicted covariance
    dare = solve_discrete_are(A.T, H.T, Q, R)
    assert np.allclose(prior, dare, rtol=1e-6, atol=0.0)


def test_kalman_covariance_matches_the_spread_of_its_errors_and_the_biases_are_found():
    """Many vehicles at rest, truth drawn from the filter's own model: the errors' covariance is P."""
    n, steps = 400, 6000
    c = config(source="fix", accel_bias_walk=1e-3)
    rng = np.random.default_rng(1)
    est = StateEstimator(n, c)
    p_true = rng.normal(0.0, c.fix_std, (n, 3))
    est.reset(np.zeros((n, 3)), np.zeros((n, 3)))
    b = rng.normal(0.0, c.accel_bias_std, (n, 3))
    v = np.zeros((n, 3))  # at rest at p_true; the filter starts at 0
    gyro = np.zeros((n, 3))
    for _ in range(steps):
        a_noise = rng.normal(0.0, c.accel_std, (n, 3))
        # the truth at rest; the sensor reads +g e3 + bias + noise; the bias walks
        acc = np.array([0.0, 0.0, G]) + b + a_noise
        b = b + rng.normal(0.0, c.accel_bias_walk, (n, 3))
        fix = p_true + rng.normal(0.0, c.fix_std, (n, 3))
        out = est.step(gyro, acc, fix, np.zeros((n, 3)))
    err = np.stack([out.p - p_true, out.v - v, out.accel_bias - b], axis=-1).reshape(-1, 3)  # 1200 samples of (3,)
    cov = err.T @ err / err.shape[0]
    # each variance from 1200 samples: relative standard error √(2/1200) = 4 %; 20 % is 5 of them
    assert np.allclose(np.diag(cov), np.diag(est.P), rtol=0.2)
    assert np.abs(out.accel_bias - b).max() < 5 * np.sqrt(est.P[2, 2])
    assert np.sqrt(est.P[2, 2]) < 0.5 * c.accel_bias_std  # the bias is found to better than its prior


def test_gyro_bias_converges_with_the_imu_source():
    """At rest, roll/pitch from the accelerometer, heading from the fix: the integral gain finds all three biases."""
    n = 4
    rng = np.random.default_rng(2)
    bias = rng.normal(0.0, 0.02, (n, 3))
    c = config(source="imu", attitude_gain=2.0, bias_gain=0.5, fix_period=5 * T)
    est = StateEstimator(n, c)
    est.reset(np.zeros((n, 3)), np.zeros((n, 3)))
    up = np.tile([0.0, 0.0, G], (n, 1))
    for k in range(1, int(60 / T)):
        gyro = bias + rng.normal(0.0, 0.01, (n, 3))
        fix = (np.zeros((n, 3)), rng.normal(0.0, 0.005, (n, 3))) if k % 5 == 0 else (None, None)
        out = est.step(gyro, up + rng.normal(0.0, 0.1, (n, 3)), *fix)
    # the filter's error dynamics settle in a few 1/k_I-seconds; 60 s leaves noise: 10 % of a 0.02 rad/s bias
    assert np.abs(out.gyro_bias - bias).max() < 2e-3
    assert np.abs(out.euler).max() < 0.01


def test_latency_is_handled_by_reapplying_the_samples_since_the_fix():
    """Constant velocity, exact fixes 5 samples old: the error dies out; taking them as fresh leaves v·L."""
    n, d, v0 = 1, 5, np.array([[1.0, -0.5, 0.2]])
    up = np.array([[0.0, 0.0, G]])
    errors = {}
    for name, delay in (("handled", d), ("ignored", 0)):
        est = StateEstimator(n, config(fix_delay=delay))
        est.reset(np.zeros((n, 3)), np.zeros((n, 3)))
        for k in range(1, 12500):  # the slowest error mode, through the bias state, takes ~20 s to die out
            fix = v0 * (k - d) * T if k >= d else None
            out = est.step(np.zeros((n, 3)), up, fix, None if fix is None else np.zeros((n, 3)))
        errors[name] = np.abs(out.p - v0 * k * T).max()
    lag = np.abs(v0).max() * d * T  # 0.02 m
    assert errors["handled"] < 1e-3 * lag
    assert errors["ignored"] > 0.5 * lag


def test_bad_settings_are_refused():
    with pytest.raises(ValueError, match="source"):
        StateEstimator(1, config(source="gps"))
    with pytest.raises(ValueError, match="fix_delay"):
        StateEstimator(1, config(fix_delay=1.5))
    with pytest.raises(ValueError, match="> 0"):
        StateEstimator(1, config(fix_std=0.0))
