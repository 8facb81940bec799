"""The F450 airframe (models/f450/, the X frame as it flies) against MuJoCo itself: it loads, hovers,
and its thrust and torque authority are the published numbers.

The published numbers (models/f450/README.md, Quan 2017 / RflySim's F450) are written out here,
not read from the MJCF, so a typo in the file or a unit slip shows up as a failure.  The left side
of each assertion is MuJoCo's ``qacc`` or its warnings.
"""

from pathlib import Path

import mujoco
import numpy as np
import pytest

from quadsim.sim.airframe import Airframe
from quadsim.sim.plants.base import TeamState
from quadsim.sim.plants.mujoco_plant import MujocoPlant
from quadsim.sim.team import build_team

REPO = Path(__file__).resolve().parent.parent
F450 = REPO / "models" / "f450" / "f450.xml"
SCENE = REPO / "models" / "f450" / "scene.xml"

# models/f450/README.md
MASS = 1.4  # kg
J_DIAG = np.array([0.0211, 0.0219, 0.0366])  # kg m², [Q17] in the X frame's axes (nose between two arms)
J_XY, J_XZ, J_YZ = -3.3e-6, 8.2e-5, 1.6e-5  # kg m², the products of the battery's estimated offset
J = np.array([[J_DIAG[0], J_XY, J_XZ], [J_XY, J_DIAG[1], J_YZ], [J_XZ, J_YZ, J_DIAG[2]]])
#: ctrl = c_T ω², the rotor's thrust in newtons: per unit of ctrl the thrust coefficient is 1 N and
#: the drag torque c_M / c_T of the motor (c_T = 1.105e-5 N/(rad/s)², c_M = 1.779e-7 N m/(rad/s)²)
C_T_PHYSICAL = 1.105e-5  # N / (rad/s)²
C_T = 1.0  # N per unit of ctrl
C_M = 1.779e-7 / C_T_PHYSICAL  # N m per unit of ctrl
ARM = 0.225  # m, 450 mm motor-to-motor diagonal
G = 9.81
HOVER = MASS * G / (4 * C_T)  # ctrl per rotor: 3.4335 N, i.e. ω² = 310 724 (rad/s)² ≈ (557.4 rad/s)²
S = 1 / np.sqrt(2)
#: the X frame's mixer written from PX4's quad X (README): rotor 1 front right (x > 0, y < 0) and 2 rear
#: left counter-clockwise (drag torque −z), 3 front left and 4 rear right clockwise (+z); roll = y / l,
#: pitch = −x / l, yaw = drag sign, collective 1, with the arm l = 0.225 m from the centre
G_X = np.array([[-S, S, S, -S], [-S, S, -S, S], [-1.0, -1.0, 1.0, 1.0], [1.0, 1.0, 1.0, 1.0]])


@pytest.fixture(scope="module")
def airframe():
    return Airframe.from_mjcf(F450)


def test_loads_with_airframe_from_mjcf_unchanged(airframe):
    assert airframe.name == "f450"
    # exact decimals through MuJoCo's parser: to round-off
    assert airframe.mass == pytest.approx(MASS, rel=1e-12)
    # MuJoCo diagonalises the full inertia; the Airframe turns it back into the body axes: round-off of
    # an eigen-decomposition, ~1e-14 relative
    np.testing.assert_allclose(airframe.inertia, J_DIAG, rtol=1e-12)
    np.testing.assert_allclose(airframe.inertia_tensor, J, rtol=1e-10, atol=1e-15)
    assert airframe.thrust_coeff == pytest.approx(C_T, rel=1e-12)
    assert airframe.arm == pytest.approx(ARM, rel=1e-12)
    np.testing.assert_allclose(airframe.mixer, G_X, rtol=1e-12, atol=1e-15)
    # the gear's yaw entry is c_M / c_T written to 14 digits: l_τ = c_M to ~1e-13 relative
    assert airframe.yaw_coeff == pytest.approx(C_M, rel=1e-12)
    assert airframe.gravity == pytest.approx(G)
    assert airframe.hover_command == pytest.approx(4 * HOVER, rel=1e-12)
    assert C_M / C_T == pytest.approx(0.0161, abs=1e-4)  # drag-to-thrust ratio, inside 0.01–0.02 m


def test_thrust_to_weight_from_ctrlrange(airframe):
    low, high = airframe.rotor_range
    assert low == 0.0
    # ctrlrange top 6.867 N = 2 m g / 4 to 4 digits: T/W = 2 to 1e-9
    assert 4 * C_T * high / (MASS * G) == pytest.approx(2.0, rel=1e-9)
    assert np.sqrt(high / C_T_PHYSICAL) == pytest.approx(788.32, abs=0.01)  # rad/s, the top rotor speed


def forward(model, ctrl, quat=(1, 0, 0, 0)):
    data = mujoco.MjData(model)
    data.qpos[3:7] = quat
    data.ctrl[:] = ctrl
    mujoco.mj_forward(model, data)
    return data


def test_hover_command_is_mujoco_statics():
    """ω² = m g / (4 c_T) on every rotor: MuJoCo's qacc is zero (thrust = weight, torques cancel)."""
    model = mujoco.MjModel.from_xml_path(str(F450))
    data = forward(model, np.full(4, HOVER))
    # a relative thrust error ε gives ε g of vertical acceleration; round-off in k ω² is ~1e-16,
    # so |qacc| ~ 1e-15.  1e-9 m/s² would still catch a c_T or mass wrong in its 9th digit.
    np.testing.assert_allclose(data.qacc, 0.0, atol=1e-9)
    # positive control: 1 % more thrust on every rotor lifts at 0.01 g
    data = forward(model, np.full(4, 1.01 * HOVER))
    np.testing.assert_allclose(data.qacc[2], 0.01 * G, rtol=1e-9)


def test_full_command_gives_one_g_up_and_is_clamped(airframe):
    """At the top of ctrlrange the net acceleration is (T/W − 1) g = g; beyond it MuJoCo clamps."""
    model = mujoco.MjModel.from_xml_path(str(F450))
    top = airframe.rotor_range[1]
    np.testing.assert_allclose(forward(model, np.full(4, top)).qacc[:3], [0, 0, G], rtol=1e-8, atol=1e-9)
    np.testing.assert_allclose(forward(model, np.full(4, 3 * top)).qacc[:3], [0, 0, G], rtol=1e-8, atol=1e-9)


@pytest.mark.parametrize("quat", [(1, 0, 0, 0), (0.9, 0.1, -0.2, 0.3)])
def test_angular_acceleration_per_unit_torque_command(quat):
    """qacc of the body rates = J⁻¹ diag(l c_T, l c_T, c_M) u for ω² = hover + G_X⁻¹ [u; 0], J the full tensor.

    At rest there is no gyroscopic term, so the body angular acceleration is J⁻¹ τ exactly; the
    rotor sites sit 3 cm above the centre of mass, which adds no moment (thrust is parallel to
    that offset).  The products of inertia (0.4 % of J_xx) couple the axes: ``b_τ ⊙ u`` of the
    paper's diagonal model is within 1 % of it.
    """
    model = mujoco.MjModel.from_xml_path(str(F450))
    quat = np.asarray(quat) / np.linalg.norm(quat)
    u_tau = np.array([0.2, -0.15, 0.5])  # N, well inside the range around hover
    cmd = HOVER + np.linalg.solve(G_X, np.append(u_tau, 0.0))
    assert (cmd > 0).all()
    data = forward(model, cmd, quat)
    torque = np.array([ARM * C_T, ARM * C_T, C_M]) * u_tau
    # MuJoCo solves with its principal axes, we with the tensor: round-off only
    np.testing.assert_allclose(data.qacc[3:], np.linalg.solve(J, torque), rtol=1e-9)
    # the paper's diagonal model b_τ ⊙ u, and the products to first order: J⁻¹ = D⁻¹ − D⁻¹ P D⁻¹ + O((P/D)²);
    # the second order is (8.2e-5 / 0.0211)² · max|D⁻¹ τ| = 3e-5 rad/s² here
    b_tau = np.array([ARM * C_T / J_DIAG[0], ARM * C_T / J_DIAG[1], C_M / J_DIAG[2]])
    P = J - np.diag(J_DIAG)
    np.testing.assert_allclose(data.qacc[3:], b_tau * u_tau - (P @ (b_tau * u_tau)) / J_DIAG, atol=1e-4)
    assert np.abs(data.qacc[3:] - b_tau * u_tau).max() > 1e-3  # the products are there: the coupling is seen
    # total thrust unchanged (u_z = 0 added): qacc_lin = R e3 · 4 c_T HOVER / m − g e3
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, quat)
    np.testing.assert_allclose(data.qacc[:3], R.reshape(3, 3)[:, 2] * G - [0, 0, G], atol=1e-9)
    # and the Airframe the plants use reads the same gains
    np.testing.assert_allclose(Airframe.from_mjcf(F450).b_tau, b_tau, rtol=1e-12)


def test_scene_hover_keyframe_steps_one_second_without_warning():
    model = mujoco.MjModel.from_xml_path(str(SCENE))
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("hover").id)
    np.testing.assert_allclose(data.ctrl, HOVER, rtol=1e-12)  # the keyframe's 3.4335 N is m g / 4 exactly
    q0 = data.qpos.copy()
    mujoco.mj_step(model, data, nstep=int(round(1.0 / model.opt.timestep)))
    assert [w.number for w in data.warning] == [0] * len(data.warning)
    # statics to round-off: after 1 s, drift ~1e-14 m
    np.testing.assert_allclose(data.qpos, q0, atol=1e-9)
    # a manoeuvre (roll command, then full thrust) also steps without a warning
    data.ctrl[:] = HOVER + np.linalg.solve(G_X, [0.1, 0, 0, 0])
    mujoco.mj_step(model, data, nstep=300)
    data.ctrl[:] = model.actuator_ctrlrange[:, 1]
    mujoco.mj_step(model, data, nstep=700)
    assert [w.number for w in data.warning] == [0] * len(data.warning)
    assert data.qpos[2] > 1.0 and abs(data.qvel[3]) > 0.1  # it climbed and it rolled


def test_team_of_f450_hovers_in_the_mujoco_plant():
    team = build_team(F450, 2)
    plant = MujocoPlant(team)
    p0 = np.array([[0.0, 0.0, 1.0], [2.0, -1.0, 1.5]])
    z = np.zeros((2, 3))
    plant.reset(TeamState(p0, z.copy(), np.array([[0, 0, 0.0], [0, 0, 1.2]]), z.copy()))
    plant.step(np.full((2, 4), HOVER), 1000)
    assert plant.check() is None
    np.testing.assert_allclose(plant.measure().p, p0, atol=1e-9)
