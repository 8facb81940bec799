"""Rotor forces as generalised forces against MuJoCo's own site actuators and ``mj_applyFT``.

The reference is always MuJoCo with the rotor actuators in the model; the other side is the
same team compiled without them, the rotors applied by
:class:`~quadsim.sim.plants.rotor_forces.RotorForces`.  The two differ only in how the wrench
reaches the generalised forces (MuJoCo's site Jacobian per actuator, or the free joint's
generalised forces written by us, with the moments ``r × F`` of the off-centre forces), i.e. by
rounding: ~1e-16 relative per step.  Closed-loop flights stay stable, so those differences stay near 1e-13 after seconds of
flight; 1e-9 leaves four orders of margin and is far below any modelling error (a missing
``r × F`` of a 0.02 m hub height, or a fault on the wrong rotor, moves states by > 1e-3).
"""

from pathlib import Path

import mujoco
import numpy as np
import pytest

from quadsim.assembly import build
from quadsim.assembly.spec import rotor_forces, run_spec
from quadsim.run import fly
from quadsim.scenario import ScenarioError, load_scenario, parse_scenario
from quadsim.sim.faults import Fault, FaultSchedule
from quadsim.sim.plants.base import TeamState
from quadsim.sim.plants.mujoco_plant import MujocoPlant
from quadsim.sim.team import build_team

REPO = Path(__file__).resolve().parent.parent
PAPER = REPO / "models" / "paper_quad" / "paper_quad.xml"
F450 = REPO / "models" / "f450" / "f450.xml"
FLIGHT_TOL = 1e-9


@pytest.fixture(scope="module")
def skewed(tmp_path_factory):
    """The paper airframe made awkward: centre of mass off the body origin, the body and every rotor
    site rotated, gears with all six components, the force clipped: every term of the wrench map counts."""
    text = PAPER.read_text()
    text = text.replace('<body name="quad" pos="0 0 0"', '<body name="quad" pos="0 0 0" euler="0.05 -0.03 0.2"')
    text = text.replace('<inertial pos="0 0 0"', '<inertial pos="0.012 -0.02 0.006" euler="0.1 0 0.3"')
    for k, euler in enumerate(["0.1 -0.05 0", "-0.08 0 0.3", "0 0.12 -0.2", "0.05 0.05 0.05"], start=1):
        text = text.replace(f'<site name="rotor{k}"', f'<site name="rotor{k}" euler="{euler}"')
    for k, sign in enumerate(["", "-", "", "-"], start=1):
        text = text.replace(
            f'<motor name="thrust{k}" class="rotor" site="rotor{k}" gear="0 0 1 0 0 {sign}0.904"/>',
            f'<motor name="thrust{k}" class="rotor" site="rotor{k}" gear="0.05 -0.03 1 0.02 -0.01 {sign}0.904" '
            'forcelimited="true" forcerange="0 3.5"/>',
        )
    assert text.count('gear="0.05 -0.03 1') == 4 and text.count("euler=") == 6
    path = tmp_path_factory.mktemp("airframe") / "skewed_quad.xml"
    path.write_text(text)
    return path


def random_state(n, rng):
    return TeamState(
        p=rng.normal(scale=2.0, size=(n, 3)),
        v=rng.normal(size=(n, 3)),
        euler=np.column_stack([rng.uniform(-0.8, 0.8, n), rng.uniform(-0.8, 0.8, n), rng.uniform(-3, 3, n)]),
        euler_rate=rng.normal(size=(n, 3)),
    )


def pair(airframe, n, faults=None, **options):
    """The same team twice: with its rotor actuators, and compiled without them (rotor forces)."""
    fs = faults or FaultSchedule.none(n)
    return (
        MujocoPlant(build_team(airframe, n, **options), fs),
        MujocoPlant(build_team(airframe, n, actuators=False, **options), fs),
    )


@pytest.mark.parametrize("airframe", ["paper", "f450", "skewed"])
def test_accelerations_equal_the_actuators(airframe, skewed):
    """qacc from one mj_forward: every rotor alone and all together, in and out of the control range."""
    path = {"paper": PAPER, "f450": F450, "skewed": skewed}[airframe]
    rng = np.random.default_rng(1)
    n = 3
    act, frc = pair(path, n, FaultSchedule(n, [Fault(1, 2, 0.3, 0.0), Fault(2, 0, 0.6, 0.0)]))
    state = random_state(n, rng)
    for plant in (act, frc):
        plant.reset(state)
    hi = act.team.rotors.ctrlrange[0, 0, 1]
    cases = [np.eye(4)[k] * np.ones((n, 1)) * 0.3 * hi for k in range(4)]
    cases.append(rng.uniform(-0.2, 1.2, size=(n, 4)) * hi)  # some below 0, some above the range
    for cmd in cases:
        act.data.ctrl[act.team.actuator_ids] = cmd
        mujoco.mj_forward(act.model, act.data)
        frc.rotors.command(cmd)
        frc.rotors.apply()  # the kinematics are those of the last mj_forward (reset), the same state
        mujoco.mj_forward(frc.model, frc.data)
        a, f = act.data.qacc, frc.data.qacc
        assert np.abs(a - f).max() <= 1e-12 * (1 + np.abs(a).max()), np.abs(a - f).max()
    # positive control: the rotors do act (the last case against no thrust at all)
    frc.rotors.command(np.zeros((n, 4)))
    frc.rotors.apply()
    mujoco.mj_forward(frc.model, frc.data)
    assert np.abs(frc.data.qacc - a).max() > 1.0


@pytest.mark.parametrize("airframe", ["paper", "skewed"])
def test_generalized_forces_equal_mj_applyFT(airframe, skewed):
    """The rotors' wrench plus an extra world-frame wrench (the drag's) as generalised forces: against
    MuJoCo's ``mj_applyFT`` at the centre of mass of each body, at random orientations (quaternions
    not quite unit, as integration leaves them) and a centre of mass off the body origin."""
    path = {"paper": PAPER, "skewed": skewed}[airframe]
    rng = np.random.default_rng(7)
    n = 4
    plant = MujocoPlant(build_team(path, n, actuators=False), FaultSchedule.none(n))
    plant.reset(random_state(n, rng))
    m, d, rotors = plant.model, plant.data, plant.rotors
    d.qpos[rotors._qpos_adr[:, None] + np.arange(3, 7)] *= rng.uniform(0.999, 1.001, size=(n, 1))
    mujoco.mj_kinematics(m, d)
    mujoco.mj_comPos(m, d)
    hi = plant.team.rotors.ctrlrange[0, 0, 1]
    rotors.command(rng.uniform(0.1, 0.9, size=(n, 4)) * hi)
    extra = rng.normal(size=(n, 3)), rng.normal(scale=0.1, size=(n, 3))
    rotors.apply(extra)
    expected = np.zeros(m.nv)
    for i, b in enumerate(rotors.bodies):
        R = d.xmat[b].reshape(3, 3)
        force = R @ rotors._body_wrench[i, :3] + extra[0][i]
        torque = R @ rotors._body_wrench[i, 3:] + extra[1][i]
        mujoco.mj_applyFT(m, d, force, torque, d.xipos[b], int(b), expected)
    scale = np.abs(expected).max()
    assert scale > 1.0  # the rotors do push
    np.testing.assert_allclose(d.qfrc_applied, expected, rtol=0, atol=1e-13 * scale)


def test_rotor_forces_need_the_free_body(tmp_path):
    """Rotor sites on a hinged child body would move the hinge too: refused, naming the body."""
    text = PAPER.read_text()
    hinged = '<body name="rotors"><joint name="hinge" type="hinge"/><inertial pos="0 0 0" mass="0.01" diaginertia="1e-5 1e-5 1e-5"/>'
    text = text.replace('<site name="rotor1"', hinged + '<site name="rotor1"', 1)
    text = text.replace('<site name="imu"', '</body><site name="imu"', 1)
    path = tmp_path / "hinged.xml"
    path.write_text(text)
    with pytest.raises(ValueError, match="'quad0/rotors'.*free joint"):
        MujocoPlant(build_team(path, 5, actuators=False), FaultSchedule.none(5))


def ring(n, duration, faults=True):
    angles = 2 * np.pi * np.arange(n) / n
    offsets = np.stack([3 * np.cos(angles), 3 * np.sin(angles), np.zeros(n)], axis=1)
    adjacency = np.zeros((n, n))
    adjacency[np.arange(n), (np.arange(n) - 1) % n] = 1.0
    return {
        "name": f"ring{n}",
        "duration": duration,
        "team": {"initial_positions": (offsets + [0, 0, 0.5]).tolist()},
        "observer": {"initial_state": "own_offset"},
        "leader": {"initial_state": [0, 0, 0, 1.0, 0.5, 0.2]},
        "graph": {"adjacency": adjacency.tolist(), "pin_gains": [1.0] + [0.0] * (n - 1)},
        "formation": {"offsets": offsets.tolist()},
        "controller": {"name": "model_based", "policy": "model"},
        # inside a control period (5 ms) on purpose: each fault takes effect at its own physics step
        "faults": [
            {"quad": 2, "rotor": 3, "effectiveness": 0.5, "time": 0.302},
            {"quad": n, "rotor": 1, "effectiveness": 0.7, "time": 0.5},
        ]
        if faults
        else [],
    }


FAULTS = "faults=[{quad: 2, rotor: 3, effectiveness: 0.5, time: 0.302}, {quad: 3, rotor: 1, effectiveness: 0.7, time: 0.5}]"
FLIGHTS = {
    "paper N=3": lambda: load_scenario(REPO / "scenarios" / "paper_triangle.yaml", ["duration=1.5", "controller.policy=model", FAULTS]),
    "ring N=10": lambda: parse_scenario(ring(10, 1.0), "ring10"),
    "ring N=10, lag, drag, gusts, no saturation": lambda: parse_scenario(
        ring(10, 1.0)
        | {
            "physics": {
                "effects": {
                    "motor_lag": {"enabled": True, "time_constant": 0.03},
                    "saturation": False,
                    "drag": {"rotor_coefficient": 0.05, "body_coefficient": 0.03},
                    "wind": {"mean": [1.0, 0.5, 0.0], "gusts": True, "wind_speed_6m": 2.0},
                }
            }
        },
        "ring10_effects",
    ),
    "realistic N=3 (F450, every effect)": lambda: load_scenario(
        REPO / "scenarios" / "realistic_triangle.yaml",
        ["duration=1.0", "controller.policy=model", "controller.name=model_based", "controller.position={Q: [10, 10, 10]}", FAULTS],
    ),
}


def with_actuation(scenario, actuation):
    return scenario.model_copy(update={"physics": scenario.physics.model_copy(update={"actuation": actuation})})


@pytest.mark.parametrize("flight", FLIGHTS, ids=list(FLIGHTS))
def test_closed_loop_flights_agree(flight):
    """The same scenario, faults and all, flown on both paths: the logged states agree to 1e-9."""
    scenario = FLIGHTS[flight]()
    logs = {}
    for actuation in ("actuators", "forces"):
        s = with_actuation(scenario, actuation)
        assert rotor_forces(s) == (actuation == "forces")
        result = fly(s)
        assert not result.diverged, result.divergence
        logs[actuation] = result.log
    a, f = logs["actuators"], logs["forces"]
    assert (a["effectiveness"][-1] < 1).sum() == 2  # both faults happened
    assert np.ptp(a["p"][:, :, 0], axis=0).min() > 0.1  # every quadrotor flew
    for key in ("p", "v", "euler", "euler_rate", "rotor_cmd"):
        dev = np.abs(a[key] - f[key]).max()
        assert dev <= FLIGHT_TOL, (key, dev)


def test_a_bad_command_stops_the_rotors_and_names_the_quad():
    """What MuJoCo does with a NaN ctrl (mjWARN_BADCTRL: every control 0 for that step), the rotor forces do too."""
    act, frc = pair(PAPER, 3)
    state = random_state(3, np.random.default_rng(2))
    for plant in (act, frc):
        plant.reset(state)
        plant.step(np.full((3, 4), 2.5), 5)
        assert plant.check() is None  # positive control
    cmd = np.full((3, 4), 2.5)
    cmd[2, 1] = np.nan
    for plant in (act, frc):
        plant.step(cmd, 5)
    div_a, div_f = act.check(), frc.check()
    assert div_a is not None and div_f is not None
    assert div_a.quad == div_f.quad == 2 and "BADCTRL" in div_a.message and "BADCTRL" in div_f.message
    np.testing.assert_allclose(frc.data.qpos, act.data.qpos, rtol=0, atol=1e-12)
    np.testing.assert_allclose(frc.data.qvel, act.data.qvel, rtol=0, atol=1e-12)


def test_a_bad_acceleration_names_the_quad_on_both_paths():
    """An unclipped 1e9 command on one rotor: |qacc| > mjMAXVAL, MuJoCo resets, and the plant says which quadrotor."""
    from quadsim.scenario.schema import Effects

    no_clip = Effects(saturation=False)
    for team in (build_team(PAPER, 3), build_team(PAPER, 3, actuators=False)):
        plant = MujocoPlant(team, effects=no_clip)
        plant.reset(random_state(3, np.random.default_rng(3)))
        cmd = np.full((3, 4), 2.5)
        plant.step(cmd, 5)
        assert plant.check() is None
        cmd[1, 0] = 1e9
        plant.step(cmd, 1)
        div = plant.check()
        assert div is not None and "BADQACC" in div.message and div.quad == 1, (team.actuated, div)


def test_clipping_and_unclipping_match():
    """Commands beyond the control range: clipped by both, and not clipped by either with saturation off."""
    from quadsim.scenario.schema import Effects

    rng = np.random.default_rng(4)
    state = random_state(3, rng)
    cmd = np.where(rng.random((3, 4)) < 0.5, -3.0, 1500.0)  # below 0 and above 1000 (the paper airframe's range)
    ends = {}
    for effects in (None, Effects(saturation=False)):
        act, frc = (MujocoPlant(t, effects=effects) for t in (build_team(PAPER, 3), build_team(PAPER, 3, actuators=False)))
        for plant in (act, frc):
            plant.reset(state)
            plant.step(cmd, 3)
        np.testing.assert_allclose(frc.data.qvel, act.data.qvel, rtol=1e-12, atol=1e-12)
        ends[effects is None] = act.data.qvel.copy()
    assert np.abs(ends[True] - ends[False]).max() > 1.0  # the clip mattered


def test_actuation_choice():
    paper = load_scenario(REPO / "scenarios" / "paper_triangle.yaml", ["controller.policy=model"])
    ring10 = parse_scenario(ring(10, 1.0), "ring10")
    assert not rotor_forces(paper) and rotor_forces(ring10)  # auto: by team size
    assert rotor_forces(with_actuation(paper, "forces")) and not rotor_forces(with_actuation(ring10, "actuators"))
    rk4 = ring10.model_copy(update={"physics": ring10.physics.model_copy(update={"integrator": "RK4"})})
    assert not rotor_forces(rk4)  # RK4 evaluates the forces within the step: auto keeps the actuators
    with pytest.raises(ScenarioError, match="RK4"):
        rotor_forces(with_actuation(rk4, "forces"))
    with pytest.raises(ValueError, match="integrator"):
        MujocoPlant(build_team(PAPER, 2, integrator="RK4", actuators=False))
    assert build.build_plant(run_spec(paper)).team.actuated and not build.build_plant(run_spec(ring10)).team.actuated


def test_team_xml_of_a_forces_run_has_the_actuators(tmp_path):
    from quadsim.run import write_outputs
    from quadsim.sim.team import load_team_xml

    s = parse_scenario(ring(10, 0.05, faults=False), "ring10")
    assert rotor_forces(s)
    write_outputs(s, fly(s), tmp_path, figures=False)
    team = load_team_xml(tmp_path / "team.xml")
    assert team.actuated and team.model.nu == 40 and team.rotor_geom_ids.shape == (10, 4)


@pytest.mark.parametrize(
    "attributes, needs",
    [('biastype="affine" biasprm="0.1 0 0"', "no bias"), ('dyntype="filter" dynprm="0.05"', "no activation dynamics")],
)
def test_an_actuator_it_cannot_reproduce_is_refused(tmp_path, attributes, needs):
    """Rotor forces replace plain ``gain · ctrl`` site actuators only; anything else must not be dropped silently."""
    motor = '<motor name="thrust1" class="rotor" site="rotor1"'
    path = tmp_path / "odd_quad.xml"
    path.write_text(PAPER.read_text().replace(motor, f'<general name="thrust1" class="rotor" site="rotor1" {attributes}', 1))
    build_team(path, 2)  # a valid airframe with its actuators
    with pytest.raises(ValueError, match=f"quad0/thrust1.*{needs}"):
        build_team(path, 2, actuators=False)


@pytest.mark.parametrize("integrator", ["Euler", "implicit", "implicitfast"])
def test_every_single_stage_integrator_agrees(integrator):
    """Forces set from the state at a step's start are exact for these integrators: 0.5 s of varying commands, a fault inside."""
    rng = np.random.default_rng(5)
    act, frc = pair(PAPER, 3, FaultSchedule(3, [Fault(0, 1, 0.4, 0.137)]), integrator=integrator)
    state = random_state(3, rng)
    for plant in (act, frc):
        plant.reset(state)
    for _ in range(100):
        cmd = 2.45 * (1 + 0.2 * rng.normal(size=(3, 4)))
        for plant in (act, frc):
            plant.step(cmd, 5)
    assert act.check() is None and np.abs(act.data.qvel).max() > 1.0
    np.testing.assert_allclose(frc.data.qpos, act.data.qpos, rtol=0, atol=1e-12)
    np.testing.assert_allclose(frc.data.qvel, act.data.qvel, rtol=0, atol=1e-12)
