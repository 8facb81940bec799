"""What a flight computer senses: the sensor suite read through the state estimator (``physics.effects.sensors``).

Per control period the plant's true state goes through
:class:`~quadsim.sim.effects.sensors.SensorSuite` (gyro, accelerometer, delayed position
fixes, optional rotor telemetry) and :class:`~quadsim.controllers.state_estimator.StateEstimator`
(kinematics only), whose estimate is what the controller gets.  :meth:`FlightSensing.signals`
is that estimate (and the telemetry, the estimated biases) for the log, beside the truth.
"""

from __future__ import annotations

import numpy as np

from quadsim.controllers.state_estimator import EstimatorConfig, StateEstimator
from quadsim.sim.effects.sensors import SensorSuite
from quadsim.sim.plants.base import TeamState


class FlightSensing:
    """The sensors and the estimator of a team of N, sampled every ``period`` seconds.

    Parameters
    ----------
    spec : the scenario's ``physics.effects.sensors`` section
    n_quads : int
    period : float
        T, the control (attitude) period [s]: one sample per :meth:`__call__`.
    rng : numpy.random.Generator
    gravity : float
        |g| [m/s²] (the physics' own).
    """

    def __init__(self, spec, n_quads: int, period: float, rng: np.random.Generator, gravity: float):
        fix = spec.position_fix
        every = int(round(1.0 / (fix.rate * period)))
        delay = int(round(fix.latency / period))
        g, a, t = spec.gyro, spec.accelerometer, spec.rotor_telemetry
        self.suite = SensorSuite(
            n_quads, rng, period, gyro_density=g.noise_density, gyro_bias_std=g.bias_std, gyro_bias_walk=g.bias_walk,
            accel_density=a.noise_density, accel_bias_std=a.bias_std, fix_every=every, fix_delay=delay,
            fix_std=fix.position_std, fix_euler_std=fix.euler_std, telemetry=t.enabled, telemetry_std=t.noise_std,
            telemetry_delay=t.delay_steps, gravity=gravity,
        )  # fmt: skip
        e = spec.estimator
        config = EstimatorConfig(
            period=period, accel_std=self.suite.accel_std, accel_bias_walk=e.accel_bias_walk * np.sqrt(period),
            accel_bias_std=a.bias_std, fix_std=fix.position_std, fix_delay=delay, fix_period=every * period,
            attitude_gain=e.attitude_gain, bias_gain=e.bias_gain, source=e.attitude, gravity=gravity,
        )  # fmt: skip
        self.estimator = StateEstimator(n_quads, config)
        self._signals: dict[str, np.ndarray] = {}

    def reset(self, state: TeamState, rotor: np.ndarray | None = None) -> None:
        """Start the sensors on ``state`` (at rest) and the estimator on their first fix."""
        p, euler = self.suite.reset(state.p, state.v, state.euler, rotor)
        self.estimator.reset(p, euler)

    def __call__(self, truth: TeamState, rotor: np.ndarray | None = None) -> TeamState:
        """One sample: the estimate of ``truth`` that the sensors allow; ``rotor`` the delivered input (N, 4)."""
        r = self.suite(truth.p, truth.v, truth.euler, truth.euler_rate, rotor)
        est = self.estimator.step(r.gyro, r.accel, r.fix_p, r.fix_euler)
        self._signals = {
            "estimate.p": est.p,
            "estimate.v": est.v,
            "estimate.euler": est.euler,
            "estimate.euler_rate": est.euler_rate,
            "estimate.gyro_bias_error": est.gyro_bias - self.suite.gyro_bias,
        }
        if r.rotor is not None:
            self._signals["telemetry.rotor_input"] = r.rotor
        return TeamState(est.p, est.v, est.euler, est.euler_rate)

    def signals(self) -> dict[str, np.ndarray]:
        """The last sample's log signals: ``estimate.*`` (N, 3) and, with telemetry, ``telemetry.rotor_input`` (N, 4)."""
        return self._signals
