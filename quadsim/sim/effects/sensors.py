"""A flight computer's sensors: gyro, accelerometer, delayed position fixes, rotor telemetry.

One call per IMU sample (the attitude period ``T``) takes the team's true state and returns
what the sensors read, each ``(N, …)``:

* **gyro**: the body rates ``ω = W(Θ) dΘ`` plus a bias and white noise.  The bias starts at
  ``N(0, σ_b0²)`` per axis and walks, ``b ← b + σ_w √T ξ``.
* **accelerometer**: the specific force in the body frame, ``f = R(Θ)ᵀ (Δv/T − g)``, where
  ``Δv`` is the change of the true velocity since the previous sample (what an IMU's
  delta-velocity integrates over its sample, gravity's reaction included: ``f = +g e3`` at
  rest), plus a constant bias ``N(0, σ²)`` per axis and white noise.
* **position fix**: the position and ZYX attitude plus white noise, taken every ``m``-th sample
  and delivered ``d`` samples later (motion capture, or a GNSS receiver with a compass).
* **rotor telemetry** (optional): the delivered rotor input (ω², the commands' units) plus white
  noise, ``k`` samples late.

White noise of density ``D`` sampled at ``1/T`` has ``σ = D/√T`` per sample.  Everything is
drawn from the generator given, in a fixed order per call; same seed, same readings.
"""

from __future__ import annotations

from collections import deque
from typing import NamedTuple

import numpy as np

from quadsim.controllers.kinematics import body_rates
from quadsim.controllers.state_estimator import rotation_matrix


class SensorReadings(NamedTuple):
    """One sample's readings: gyro [rad/s] and accelerometer [m/s²] (N, 3), body frame; the fix
    (position [m], ZYX attitude [rad], (N, 3) each) that arrives now, or None; rotor telemetry (N, 4) or None."""

    gyro: np.ndarray
    accel: np.ndarray
    fix_p: np.ndarray | None
    fix_euler: np.ndarray | None
    rotor: np.ndarray | None


class SensorSuite:
    """The sensors of a team of N (module docstring).

    Parameters
    ----------
    n_quads : int
    rng : numpy.random.Generator
    period : float
        T, the sample period [s].
    gyro_density, gyro_bias_std, gyro_bias_walk : float
        [rad/s/√Hz], [rad/s], [rad/s/√s].
    accel_density, accel_bias_std : float
        [m/s²/√Hz], [m/s²].
    fix_every, fix_delay : int
        m ≥ 1 samples between fixes, d ≥ 0 samples of latency.
    fix_std, fix_euler_std : float
        [m], [rad].
    telemetry : bool
        Whether the rotors report their input.
    telemetry_std : float
        [input units].
    telemetry_delay : int
        k ≥ 0 samples.
    gravity : float
        |g| [m/s²], world z up.
    """

    def __init__(
        self, n_quads: int, rng: np.random.Generator, period: float, *, gyro_density=0.0, gyro_bias_std=0.0, gyro_bias_walk=0.0,
        accel_density=0.0, accel_bias_std=0.0, fix_every: int = 1, fix_delay: int = 0, fix_std=0.0, fix_euler_std=0.0,
        telemetry: bool = False, telemetry_std=0.0, telemetry_delay: int = 0, gravity: float = 9.80665,
    ):  # fmt: skip
        if not isinstance(rng, np.random.Generator):
            raise TypeError("rng must be a numpy.random.Generator")
        for name, k, low in (("fix_every", fix_every, 1), ("fix_delay", fix_delay, 0), ("telemetry_delay", telemetry_delay, 0)):
            if int(k) != k or k < low:
                raise ValueError(f"{name} must be a whole number ≥ {low}, got {k}")
        self.n, self.rng, self.T = int(n_quads), rng, float(period)
        root = 1.0 / np.sqrt(self.T)
        self.gyro_std, self.accel_std = gyro_density * root, accel_density * root
        self.gyro_bias_std, self.gyro_walk_step = float(gyro_bias_std), gyro_bias_walk * np.sqrt(self.T)
        self.accel_bias_std = float(accel_bias_std)
        self.fix_every, self.fix_delay = int(fix_every), int(fix_delay)
        self.fix_std, self.fix_euler_std = float(fix_std), float(fix_euler_std)
        self.telemetry, self.telemetry_std, self.telemetry_delay = bool(telemetry), float(telemetry_std), int(telemetry_delay)
        self.g = np.array([0.0, 0.0, -float(gravity)])

    def _fix_of(self, p, euler) -> tuple[np.ndarray, np.ndarray]:
        noise = self.rng.standard_normal((2, self.n, 3))
        return p + self.fix_std * noise[0], euler + self.fix_euler_std * noise[1]

    def reset(self, p, v, euler, rotor=None) -> tuple[np.ndarray, np.ndarray]:
        """Draw the biases, start at rest in the state given; returns a first fix ``(p, Θ)`` for the estimator's start."""
        self.gyro_bias = self.gyro_bias_std * self.rng.standard_normal((self.n, 3))
        self.accel_bias = self.accel_bias_std * self.rng.standard_normal((self.n, 3))
        self._v = np.array(v, dtype=float)
        self.k = 0
        self._fixes: deque = deque()
        first = self._fix_of(np.asarray(p, dtype=float), np.asarray(euler, dtype=float))
        if self.telemetry:
            r = np.zeros((self.n, 4)) if rotor is None else np.asarray(rotor, dtype=float)
            self._rotor = deque([r.copy() for _ in range(self.telemetry_delay + 1)], maxlen=self.telemetry_delay + 1)
        return first

    def __call__(self, p, v, euler, euler_rate, rotor=None) -> SensorReadings:
        """One sample of the true state (each (N, 3); ``rotor`` the delivered input (N, 4)); the readings."""
        p, v, euler = (np.asarray(a, dtype=float) for a in (p, v, euler))
        n = self.n
        white = self.rng.standard_normal((2, n, 3))
        self.gyro_bias = self.gyro_bias + self.gyro_walk_step * self.rng.standard_normal((n, 3))
        gyro = body_rates(euler, euler_rate) + self.gyro_bias + self.gyro_std * white[0]
        R = rotation_matrix(euler)
        specific = (v - self._v) / self.T - self.g
        self._v = v.copy()
        accel = np.einsum("nji,nj->ni", R, specific) + self.accel_bias + self.accel_std * white[1]
        if self.k % self.fix_every == 0:
            self._fixes.append((self.k, *self._fix_of(p, euler)))
        fix_p = fix_euler = None
        if self._fixes and self._fixes[0][0] + self.fix_delay == self.k:
            _, fix_p, fix_euler = self._fixes.popleft()
        telemetry = None
        if self.telemetry:
            r = np.zeros((n, 4)) if rotor is None else np.asarray(rotor, dtype=float)
            self._rotor.append(r + self.telemetry_std * self.rng.standard_normal((n, 4)))
            telemetry = self._rotor[0].copy()
        self.k += 1
        return SensorReadings(gyro, accel, fix_p, fix_euler, telemetry)
