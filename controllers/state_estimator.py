"""A flight computer's state estimator: gyro, accelerometer and delayed position fixes → ``p, ṗ, Θ, dΘ``.

Kinematics only (no mass, inertia or rotor model), batched over the team ``(N, …)``:

* **Attitude**, a complementary filter on SO(3) (Mahony, Hamel, Pflimlin 2008, the passive
  filter): the rotation ``R̂`` (body → world, ``R = Rz(ψ) Ry(θ) Rx(φ)`` as in the paper's
  ``R(Θ)``) integrates the gyro less its estimated bias, ``R̂ ← R̂ exp([(ω_g − b̂_g) T]×)``, and is
  pulled towards a measured attitude by the error ``e = vex(Pa(R̂ᵀ R_y))``:
  ``R̂ ← R̂ exp([k_P T e]×)``, ``b̂_g ← b̂_g − k_I T e``.  ``source="imu"``: roll and pitch from
  the accelerometer's gravity direction each sample (``e = v_y × v̂``, ``v_y = f/|f|``,
  ``v̂ = R̂ᵀ e3``; it assumes the vehicle does not accelerate), heading from the fix;
  ``source="fix"``: the whole attitude from the fix (motion capture).
* **Position and velocity**, a Kalman filter per world axis on ``x = [p, v, b_a]`` (``b_a`` the
  accelerometer's bias in the world frame, a random walk), driven by the specific force turned
  to the world frame with the gravity added back, ``a = R̂ f + g``:

      x⁺ = A x + B a,   A = [[1, T, −T²/2], [0, 1, −T], [0, 0, 1]],   B = [T²/2, T, 0]ᵀ,
      Q = σ_a² B Bᵀ + diag(0, 0, σ_b²),

  corrected by each position fix ``y = p + n``, ``n ~ N(0, σ_p²)``.  A fix taken ``d``
  samples before it arrives updates the state of its own time, kept in a history of ``d + 1``
  samples with the accelerations since, which are then applied again (exact for a constant
  latency: no later fix has arrived yet).  Every axis and quadrotor has the same noise, so
  the covariance ``P`` (3 × 3) is one for all.

The output ``body_rate = ω_g − b̂_g``, ``euler_rate = W(Θ̂)⁻¹ body_rate`` (eq. (1)'s ``W``).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .angles import wrap_angles
from .kinematics import euler_rate_matrix

__all__ = ["EstimatorConfig", "Estimate", "StateEstimator", "rotation_matrix", "euler_of", "so3_exp", "kalman_matrices"]


class EstimatorConfig(NamedTuple):
    """The estimator's settings (a sensor data sheet's numbers, not the airframe's).

    Attributes
    ----------
    period : T, the IMU sample period (the attitude period) [s]
    accel_std : σ_a, the accelerometer's noise per sample [m/s²]
    accel_bias_walk : σ_b, the accelerometer bias's random-walk step per sample [m/s²]
    accel_bias_std : the initial bias's σ [m/s²] (the prior of ``b_a``)
    fix_std : σ_p, the position fix's noise [m]
    fix_delay : d, the fix's latency in samples
    fix_period : the time between two fixes [s] (the fix's attitude correction acts over it)
    attitude_gain : k_P [1/s], the complementary filter's proportional gain
    bias_gain : k_I [1/s²], its integral gain (the gyro bias)
    source : "imu" (roll, pitch from the accelerometer, heading from the fix) or "fix"
    gravity : |g| [m/s²], world z up
    """

    period: float
    accel_std: float
    accel_bias_walk: float
    accel_bias_std: float
    fix_std: float
    fix_delay: int
    fix_period: float
    attitude_gain: float
    bias_gain: float
    source: str = "imu"
    gravity: float = 9.80665


class Estimate(NamedTuple):
    """The estimated state of the team, each ``(N, 3)``, and the estimated sensor biases."""

    p: np.ndarray
    v: np.ndarray
    euler: np.ndarray
    euler_rate: np.ndarray
    body_rate: np.ndarray
    gyro_bias: np.ndarray
    accel_bias: np.ndarray


def rotation_matrix(euler) -> np.ndarray:
    """``R(Θ) = Rz(ψ) Ry(θ) Rx(φ)`` (body → world) of ``(..., 3)`` ZYX angles, ``(..., 3, 3)``."""
    e = np.asarray(euler, dtype=float)
    sn, cn = np.sin(e), np.cos(e)
    sf, st, ss, cf, ct, cs = sn[..., 0], sn[..., 1], sn[..., 2], cn[..., 0], cn[..., 1], cn[..., 2]
    R = np.empty(e.shape[:-1] + (3, 3))
    R[..., 0, 0], R[..., 0, 1], R[..., 0, 2] = cs * ct, cs * st * sf - ss * cf, cs * st * cf + ss * sf
    R[..., 1, 0], R[..., 1, 1], R[..., 1, 2] = ss * ct, ss * st * sf + cs * cf, ss * st * cf - cs * sf
    R[..., 2, 0], R[..., 2, 1], R[..., 2, 2] = -st, ct * sf, ct * cf
    return R


def euler_of(R) -> np.ndarray:
    """ZYX angles ``[φ, θ, ψ]`` of rotations ``(..., 3, 3)`` (the inverse of :func:`rotation_matrix`)."""
    R = np.asarray(R, dtype=float)
    phi = np.arctan2(R[..., 2, 1], R[..., 2, 2])
    theta = -np.arcsin(np.clip(R[..., 2, 0], -1.0, 1.0))
    psi = np.arctan2(R[..., 1, 0], R[..., 0, 0])
    return np.stack([phi, theta, psi], axis=-1)


def _skew(w: np.ndarray) -> np.ndarray:
    K = np.zeros(w.shape[:-1] + (3, 3))
    K[..., 0, 1], K[..., 0, 2], K[..., 1, 2] = -w[..., 2], w[..., 1], -w[..., 0]
    K[..., 1, 0], K[..., 2, 0], K[..., 2, 1] = w[..., 2], -w[..., 1], w[..., 0]
    return K


def so3_exp(w) -> np.ndarray:
    """``exp([w]×)`` of rotation vectors ``(..., 3)`` by Rodrigues' formula, ``(..., 3, 3)``."""
    w = np.asarray(w, dtype=float)
    angle = np.sqrt(np.einsum("...i,...i->...", w, w))[..., None, None]
    K = _skew(w)
    half = np.sinc(angle / (2.0 * np.pi))  # sin(θ/2)/(θ/2), 1 at θ = 0
    a = np.sinc(angle / np.pi)  # sin θ / θ
    return np.eye(3) + a * K + (0.5 * half * half) * (K @ K)  # (1 − cos θ)/θ² = ½ (sin(θ/2)/(θ/2))²


def _vex_pa(M: np.ndarray) -> np.ndarray:
    """``vex((M − Mᵀ)/2)``: the rotation vector of a near-identity ``M`` to first order."""
    return 0.5 * np.stack([M[..., 2, 1] - M[..., 1, 2], M[..., 0, 2] - M[..., 2, 0], M[..., 1, 0] - M[..., 0, 1]], axis=-1)


def kalman_matrices(config: EstimatorConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``A, B, H, Q, R`` of the per-axis filter on ``[p, v, b_a]`` (module docstring)."""
    T = float(config.period)
    A = np.array([[1.0, T, -0.5 * T * T], [0.0, 1.0, -T], [0.0, 0.0, 1.0]])
    B = np.array([0.5 * T * T, T, 0.0])
    H = np.array([[1.0, 0.0, 0.0]])
    Q = config.accel_std**2 * np.outer(B, B) + np.diag([0.0, 0.0, config.accel_bias_walk**2])
    R = np.array([[config.fix_std**2]])
    return A, B, H, Q, R


class StateEstimator:
    """The team's estimator (module docstring): :meth:`reset`, then :meth:`step` once per IMU sample.

    Parameters
    ----------
    n_quads : int
        N.
    config : EstimatorConfig

    Raises
    ------
    ValueError
        For a negative or fractional latency, a negative noise, or an unknown source.
    """

    def __init__(self, n_quads: int, config: EstimatorConfig):
        if config.source not in ("imu", "fix"):
            raise ValueError(f"attitude source must be 'imu' or 'fix', got {config.source!r}")
        if int(config.fix_delay) != config.fix_delay or config.fix_delay < 0:
            raise ValueError(f"fix_delay must be a whole number of samples ≥ 0, got {config.fix_delay}")
        if min(config.accel_std, config.accel_bias_walk, config.accel_bias_std, config.attitude_gain, config.bias_gain) < 0:
            raise ValueError("noise levels and gains must be ≥ 0")
        if not (config.fix_std > 0 and config.period > 0 and config.fix_period > 0):
            raise ValueError("fix_std, period and fix_period must be > 0")
        self.n_quads, self.config = int(n_quads), config
        self.A, self.B, self.H, self.Q, self.R_fix = kalman_matrices(config)
        self.g = np.array([0.0, 0.0, -float(config.gravity)])
        self.d = int(config.fix_delay)

    def reset(self, p, euler) -> Estimate:
        """Start at the first fix ``p``, ``euler`` (N, 3) at rest: zero velocity and biases."""
        n, d = self.n_quads, self.d
        self.R = rotation_matrix(np.asarray(euler, dtype=float).reshape(n, 3))
        self.gyro_bias = np.zeros((n, 3))
        self.body_rate = np.zeros((n, 3))
        c = self.config
        x = np.zeros((n, 3, 3))  # quad, world axis, [p, v, b_a]
        x[:, :, 0] = np.asarray(p, dtype=float).reshape(n, 3)
        P0 = np.diag([c.fix_std**2, 0.0, c.accel_bias_std**2])
        # histories of the last d + 1 samples (oldest first): posterior state and covariance, attitude, and the
        # acceleration that led into each sample
        self._x = np.repeat(x[None], d + 1, axis=0)
        self._P = np.repeat(P0[None], d + 1, axis=0)
        self._R = np.repeat(self.R[None], d + 1, axis=0)
        self._a = np.zeros((d + 1, n, 3))
        self._head = d  # the ring's newest slot; the oldest is the next one
        return self.estimate()

    def _slot(self, age: int) -> int:
        """The ring's slot of the sample ``age`` samples before the newest."""
        return (self._head - age) % (self.d + 1)

    @property
    def x(self) -> np.ndarray:
        """The current state ``[p, v, b_a]`` per quadrotor and world axis, (N, 3, 3) (a view)."""
        return self._x[self._head]

    @property
    def P(self) -> np.ndarray:
        """The current state's error covariance (3, 3), the same for every axis and quadrotor."""
        return self._P[self._head]

    def step(self, gyro, accel, fix_p=None, fix_euler=None) -> Estimate:
        """One IMU sample, and a fix when one arrives; returns the estimate at this sample.

        Parameters
        ----------
        gyro : (N, 3) body rates measured [rad/s]
        accel : (N, 3) specific force measured, body frame [m/s²]
        fix_p, fix_euler : (N, 3) the position [m] and attitude (ZYX) [rad] measured ``fix_delay``
            samples ago, arriving now; None when no fix arrives.  With ``source="imu"`` only the
            fix's heading ψ is used.
        """
        c, T = self.config, self.config.period
        gyro, accel = np.asarray(gyro, dtype=float), np.asarray(accel, dtype=float)
        rate = gyro - self.gyro_bias
        self.R = self.R @ so3_exp(rate * T)
        self.body_rate = rate
        if c.source == "imu":  # roll and pitch: the measured gravity direction against the estimated one
            norm = np.linalg.norm(accel, axis=1, keepdims=True)
            v_y = accel / np.where(norm > 0, norm, 1.0)
            v_hat = self.R[:, 2, :]  # R̂ᵀ e3, the world's up in the body frame
            correction = np.cross(v_y, v_hat)
            self.R = self.R @ so3_exp(c.attitude_gain * T * correction)
            self.gyro_bias = self.gyro_bias - c.bias_gain * T * correction
        a = np.einsum("nij,nj->ni", self.R, accel) + self.g
        self._push(a)
        if fix_p is not None:
            self._fix(np.asarray(fix_p, dtype=float), None if fix_euler is None else np.asarray(fix_euler, dtype=float))
        return self.estimate()

    def _propagate(self, x: np.ndarray, P: np.ndarray, a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return x @ self.A.T + a[..., None] * self.B, self.A @ P @ self.A.T + self.Q

    def _push(self, a: np.ndarray) -> None:
        x, P = self._propagate(self._x[self._head], self._P[self._head], a)
        self._head = self._slot(-1)
        h = self._head
        self._x[h], self._P[h], self._R[h], self._a[h] = x, P, self.R, a

    def _fix(self, p: np.ndarray, euler: np.ndarray | None) -> None:
        """A fix of the sample ``d`` back: update that sample, apply the accelerations since again."""
        c = self.config
        old = self._slot(self.d)
        P = self._P[old]
        S = P[0, 0] + self.R_fix[0, 0]
        K = P[:, 0] / S  # (3,)
        x = self._x[old]
        x = x + (p - x[:, :, 0])[..., None] * K
        P = P - np.outer(K, P[0])
        self._x[old], self._P[old] = x, P
        for age in range(self.d - 1, -1, -1):
            k, prev = self._slot(age), self._slot(age + 1)
            self._x[k], self._P[k] = self._propagate(self._x[prev], self._P[prev], self._a[k])
        if euler is None:
            return
        past = self._R[old]
        if c.source == "fix":
            e = _vex_pa(np.swapaxes(past, -1, -2) @ rotation_matrix(euler))
        else:  # heading only: a rotation about the world's z, seen in the body frame
            dpsi = wrap_angles(euler[:, 2] - euler_of(past)[:, 2])
            e = dpsi[:, None] * past[:, 2, :]
        # the fix's period, over which its correction acts: the gains are per second
        gain = min(1.0, c.attitude_gain * c.fix_period)
        self.R = self.R @ so3_exp(gain * e)
        self.gyro_bias = self.gyro_bias - c.bias_gain * c.fix_period * e

    def estimate(self) -> Estimate:
        """The current estimate (copies)."""
        euler = euler_of(self.R)
        W = euler_rate_matrix(euler)
        euler_rate = np.linalg.solve(W, self.body_rate[..., None])[..., 0]
        x = self._x[self._head]
        return Estimate(
            x[:, :, 0].copy(), x[:, :, 1].copy(), euler, euler_rate, self.body_rate.copy(), self.gyro_bias.copy(), x[:, :, 2].copy()
        )
