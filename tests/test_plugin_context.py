"""What a plug-in is told: ``context.airframe`` against MuJoCo's own numbers, the gyro rates of ``meas``.

The nominal parameters (mass, inertia, rotor positions, the allocation) equal what MuJoCo reads
from the MJCF; hover per rotor × thrust coefficient × 4 = m g; ``meas.body_rate`` equals the free
joint's angular velocity (MuJoCo's ``qvel[3:6]``, body frame).
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

import quadsim.api as qs
from quadsim.assembly import build
from quadsim.assembly.plugin_context import context_of
from quadsim.assembly.spec import run_spec
from quadsim.sim.plants.base import TeamState


@pytest.mark.parametrize("airframe, units", [("models/paper_quad/paper_quad.xml", "omega^2"), ("models/f450/f450.xml", "N")])
def test_the_airframe_parameters_are_mujocos(airframe, units):
    spec = run_spec(qs.load("paper_triangle", set=[f"airframe={airframe}", "controller.name=examples.pd_controller:PDFormation"]))
    a = context_of(spec).airframe
    model = mujoco.MjModel.from_xml_path(str(spec.airframe_path))
    body = model.body("quad").id
    assert a.mass == model.body_subtreemass[body]
    # the inertia about the body axes: the rotational block of MuJoCo's mass matrix at rest (the free
    # joint at the centre of mass), products included; MuJoCo's principal form round-trips to ~1e-16 kg m²
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    M = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, M)
    np.testing.assert_allclose(a.inertia_tensor, M[3:6, 3:6], rtol=0, atol=1e-15)
    np.testing.assert_array_equal(a.inertia, np.diag(a.inertia_tensor))
    assert a.gravity == -model.opt.gravity[2] and a.command_units == units
    ids = [model.actuator(f"thrust{k + 1}").id for k in range(4)]
    gain, gear = model.actuator_gainprm[ids, 0], model.actuator_gear[ids]
    sites = np.array([model.site_pos[model.site(f"rotor{k + 1}").id] for k in range(4)])
    assert np.allclose(a.rotor_positions, sites, rtol=0, atol=1e-12)
    # each rotor's wrench on the body: thrust k along z at its site, drag torque gear_yaw · k about z
    thrust = gain * gear[:, 2]
    torque = np.cross(sites, np.column_stack([np.zeros(4), np.zeros(4), thrust])) + np.column_stack([np.zeros((4, 2)), gear[:, 5] * gain])
    expected = np.vstack([torque[:, 0], torque[:, 1], torque[:, 2], thrust])
    assert np.allclose(a.allocation, expected, rtol=1e-12, atol=1e-12)
    assert np.array_equal(np.sign(gear[:, 5]), -a.spin_directions)
    assert 4 * a.hover_command_per_rotor * a.thrust_coeff == pytest.approx(a.mass * a.gravity, rel=1e-12)
    assert (
        a.rotor_range == tuple(model.actuator_ctrlrange[ids[0]])
        and a.thrust_coeff == gain[0]
        and a.drag_torque_coeff == abs(gear[0, 5]) * gain[0]
    )
    assert context_of(spec).hover_command == pytest.approx(4 * a.hover_command_per_rotor, rel=1e-15)
    assert context_of(spec).observer_initial_state == "zero"
    own = run_spec(
        qs.load("paper_triangle", set=["observer.initial_state=own_offset", "controller.name=examples.pd_controller:PDFormation"])
    )
    assert context_of(own).observer_initial_state == "own_offset"
    with pytest.raises(ValueError):
        a.inertia[0] = 1.0  # frozen


def test_body_rates_are_mujocos_angular_velocity():
    spec = run_spec(qs.load("paper_triangle", set=["faults=[]"]))
    plant = build.build_plant(spec)
    rng = np.random.default_rng(3)
    n = spec.n_quads
    euler = rng.uniform(-0.6, 0.6, (n, 3))
    plant.reset(TeamState(np.array(spec.initial_p) + [0, 0, 2], np.zeros((n, 3)), euler, rng.uniform(-2, 2, (n, 3))))
    commands = rng.uniform(1.0, 4.0, (n, 4))
    plant.step(commands, 37)
    meas = plant.measure()
    qvel = plant.data.qvel
    omega = np.array([qvel[a + 3 : a + 6] for a in plant._qvel_adr])  # a free joint's angular velocity is in the body frame
    assert np.abs(omega).max() > 0.5
    assert np.allclose(meas.body_rate, omega, rtol=0, atol=1e-12)
    assert np.allclose(plant.sense().body_rate, omega, rtol=0, atol=1e-12)
