"""The sensor suite (quadsim/sim/effects/sensors.py) and its wiring (``physics.effects.sensors``).

The accelerometer against MuJoCo's own accelerometer sensor, the noise and bias levels against
their stated densities, the fix schedule and latency, the telemetry's delay; a flight that
logs the estimate beside the truth, seeded; and the scenario's checks.
"""

import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import quadsim.api as qs
from quadsim.assembly.build import build_plant
from quadsim.assembly.spec import run_spec
from quadsim.errors import ScenarioError
from quadsim.sim.effects.sensors import SensorSuite
from quadsim.sim.rotations import body_rates_to_euler_rates

T = 0.004
G = 9.80665

BODY = """
<mujoco>
  <option timestep="{h}" integrator="Euler" gravity="0 0 -{g}"/>
  <worldbody>
    <body name="b" pos="0 0 1">
      <freejoint/>
      <geom type="sphere" size="0.1" mass="1.3" contype="0" conaffinity="0"/>
      <site name="imu"/>
    </body>
  </worldbody>
  <sensor><accelerometer site="imu"/><gyro site="imu"/></sensor>
</mujoco>
"""


def test_accelerometer_and_gyro_agree_with_mujocos_own_sensors():
    """A sphere spinning freely (constant ω, no torque) under a constant world force: MuJoCo's
    accelerometer and gyro sensors against the suite's noiseless readings from the velocities."""
    h = 0.001
    model = mujoco.MjModel.from_xml_string(BODY.format(h=h, g=G))
    data = mujoco.MjData(model)
    data.qvel[3:] = [0.4, -0.3, 1.1]  # body frame
    data.xfrc_applied[1, :3] = [2.0, -1.0, 15.0]  # N, world frame, at the COM
    mujoco.mj_forward(model, data)
    every = int(round(T / h))
    suite = SensorSuite(1, np.random.default_rng(0), T)  # no noise, no bias
    quat = lambda: Rotation.from_quat(data.qpos[[4, 5, 6, 3]])  # noqa: E731 - MuJoCo's quaternion is w first
    euler = lambda: quat().as_euler("ZYX")[::-1][None]  # noqa: E731 - [φ, θ, ψ]
    suite.reset(data.qpos[None, :3], data.qvel[None, :3], euler())
    for _ in range(50):
        v0 = data.qvel[:3].copy()
        mujoco.mj_step(model, data, nstep=every)
        e = euler()  # the plants report Euler rates: dΘ from the body rate
        r = suite(data.qpos[None, :3], data.qvel[None, :3], e, body_rates_to_euler_rates(e, data.qvel[None, 3:]))
        mujoco.mj_forward(model, data)  # sensordata of the state reached
        assert not np.allclose(v0, data.qvel[:3])
        # constant force: the acceleration over the sample is MuJoCo's at its end (to rounding of Δv/T)
        assert np.allclose(r.accel[0], data.sensordata[:3], atol=1e-9)
        assert np.allclose(r.gyro[0], data.sensordata[3:], atol=1e-12)


def test_noise_and_bias_have_the_stated_levels():
    n, steps = 2000, 250
    suite = SensorSuite(
        n, np.random.default_rng(1), T, gyro_density=0.002, gyro_bias_std=0.01, gyro_bias_walk=0.003,
        accel_density=0.03, accel_bias_std=0.05,
    )  # fmt: skip
    zero = np.zeros((n, 3))
    suite.reset(zero, zero, zero)
    b_accel = suite.accel_bias.copy()
    gyro = []
    for _ in range(steps):
        r = suite(zero, zero, zero, zero)
        gyro.append(r.gyro - suite.gyro_bias)
    # the bias's spread after t = steps·T: σ² = σ_b0² + walk²·t
    t = steps * T
    assert np.std(suite.gyro_bias) == pytest.approx(np.sqrt(0.01**2 + 0.003**2 * t), rel=0.03)  # 6000 samples: se 0.9 %
    assert np.std(b_accel) == pytest.approx(0.05, rel=0.03)
    assert np.std(np.array(gyro)) == pytest.approx(0.002 / np.sqrt(T), rel=0.01)  # 1.5e6 samples
    white = r.accel - b_accel - np.array([0.0, 0.0, G])  # at rest, level: +g e3
    assert np.std(white) == pytest.approx(0.03 / np.sqrt(T), rel=0.03)


def test_fixes_come_every_mth_sample_d_samples_late_with_their_own_position():
    m, d = 4, 6
    suite = SensorSuite(1, np.random.default_rng(2), T, fix_every=m, fix_delay=d, telemetry=True, telemetry_delay=3)
    p0 = np.zeros((1, 3))
    suite.reset(p0, p0, p0, np.zeros((1, 4)))
    arrived = {}
    rotor = []
    for k in range(40):
        p = np.array([[float(k), 0.0, 0.0]])
        r = suite(p, p0, p0, p0, np.full((1, 4), float(k)))
        rotor.append(r.rotor[0, 0])
        if r.fix_p is not None:
            arrived[k] = r.fix_p[0, 0]
    assert arrived == {k: float(k - d) for k in range(d, 40) if (k - d) % m == 0}
    assert rotor == [max(0.0, k - 3.0) for k in range(40)]


def _short(data_set=()):
    return qs.load("scenarios/realistic_sensors.yaml", ["controller.policy=model", "duration=1.0", "faults=[]", *data_set])


def test_a_flight_logs_the_estimate_beside_the_truth_seeded():
    a, b = qs.run(_short()), qs.run(_short())
    log = a.result.log
    for key in ("p", "v", "euler", "euler_rate"):
        est = log[f"estimate.{key}"]
        assert est.shape == log[key].shape and np.isfinite(est).all()
        assert not np.array_equal(est, log[key])  # the controller flies on the estimate, not the truth
        assert np.array_equal(est, b.result.log[f"estimate.{key}"])  # same seed, same sensors
    assert a.result.loop == "python"
    err = a.metrics["estimator_error_rms"]
    # a 1 cm fix at 50 Hz through the filter: well under 5 cm RMS in the first second
    assert max(err["p_m"]) < 0.05
    other = qs.run(_short(["seed=1"]))
    assert not np.array_equal(other.result.log["estimate.p"], log["estimate.p"])


def test_learning_flights_sense_the_truth():
    """Learning is a calibration in calm air (D14): its plant has no sensor suite."""
    spec = run_spec(_short())
    assert build_plant(spec).sensed_signals() == {}  # the run's plant has the suite: nothing sensed yet
    plant = build_plant(spec, learning=True)
    assert plant.sensed_signals() is None
    assert plant.sense_period == spec.attitude_period and not plant.effects.sensors.enabled


def test_without_the_suite_there_is_no_estimate_in_the_log():
    log = qs.run(qs.load("realistic_triangle", ["controller.policy=model", "duration=0.2", "faults=[]"])).result.log
    assert not any(k.startswith("estimate.") for k in log)


@pytest.mark.parametrize(
    "sets, field",
    [
        (["physics.effects.noise.position_std=0.01"], "physics.effects.sensors"),
        (["physics.effects.sensors.position_fix.rate=40"], "position_fix.rate"),
        (["physics.effects.sensors.position_fix.latency=0.005"], "position_fix.latency"),
    ],
)
def test_bad_sensor_settings_are_scenario_errors(sets, field):
    with pytest.raises(ScenarioError, match=field.replace(".", r"\.")):
        _short(sets)
