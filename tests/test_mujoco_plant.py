"""The MuJoCo plant against MuJoCo itself, statics and the conventions of docs/paper-notes.md §3.

Numbers on the left of each assertion are read from MuJoCo (``qacc``, ``qfrc_actuator``,
``xmat``, ``mj_objectVelocity``, warnings); the numbers on the right come from the paper's numbers
(docs/paper-notes.md §3–4, allocation (4)) or from the model's own mass, gravity and gains.
Tests taking ``any_team3`` run on both rotor paths: the site actuators, and the team compiled
without them with the rotors as generalised forces, ``qfrc_applied`` (tests/test_rotor_forces.py compares the two).
"""

from pathlib import Path

import mujoco
import numpy as np
import pytest

from quadsim.sim.airframe import G_M
from quadsim.sim.faults import Fault, FaultSchedule
from quadsim.sim.plants.base import TeamState
from quadsim.sim.plants.mujoco_plant import MujocoPlant
from quadsim.sim.team import build_team, load_team_xml

REPO = Path(__file__).resolve().parent.parent
AIRFRAME = REPO / "models" / "paper_quad" / "paper_quad.xml"
B_TAU = np.array([41.0, 41.0, 113.0])  # docs/paper-notes.md §4 (E9)
# Allocation (4) of the paper: u_φ = ω2² − ω4², u_θ = ω1² − ω3², u_ψ = ω1² − ω2² + ω3² − ω4², u_z = Σ ω²
EQ4 = np.array([[0, 1, 0, -1], [1, 0, -1, 0], [1, -1, 1, -1], [1, 1, 1, 1]], float)


def rest(n, euler=None, p=None):
    z = np.zeros((n, 3))
    return TeamState(
        z.copy() if p is None else np.asarray(p, float), z.copy(), z.copy() if euler is None else np.asarray(euler, float), z.copy()
    )


def hover_per_rotor(team, i=0):
    """m g / (4 k_w) from the compiled model's own numbers."""
    m = team.model
    mass = m.body_subtreemass[team.body_ids[i]]
    k_w = team.rotors.gain[i]
    if team.actuated:
        np.testing.assert_array_equal(k_w, m.actuator_gainprm[team.actuator_ids[i], 0])
    assert np.all(k_w == k_w[0])
    return mass * -m.opt.gravity[2] / (4 * k_w[0])


def rot(axis, a):
    c, s = np.cos(a), np.sin(a)
    return {
        "x": np.array([[1, 0, 0], [0, c, -s], [0, s, c]]),
        "y": np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]),
        "z": np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]),
    }[axis]


@pytest.fixture(scope="module")
def team3():
    return build_team(AIRFRAME, 3)


@pytest.fixture(scope="module")
def team3_forces():
    return build_team(AIRFRAME, 3, actuators=False)


@pytest.fixture(params=["actuators", "forces"])
def any_team3(request, team3, team3_forces):
    """The team of three with its rotor actuators, and compiled without them (rotor forces)."""
    return team3 if request.param == "actuators" else team3_forces


def test_allocation_is_eq4():
    np.testing.assert_array_equal(G_M, EQ4)


def test_hover_statics_every_quad(any_team3):
    team3 = any_team3
    plant = MujocoPlant(team3)
    p0 = np.array([[2.25, 2.25, 1.0], [-2.25, 3.38, 0.0], [0.0, -3.38, 0.5]])
    yaw = np.array([[0, 0, 0.0], [0, 0, 0.7], [0, 0, -2.0]])
    plant.reset(rest(3, yaw, p0))
    cmd = np.array([[hover_per_rotor(team3, i)] * 4 for i in range(3)])
    assert np.allclose(cmd.sum(axis=1), 9.81)  # m = 1 kg, k_w = 1 (Section 4 airframe)
    plant.step(cmd, 1000)  # 1 s
    m = plant.measure()
    assert plant.check() is None
    # thrust = weight to a few ulps (~1e-15 g) and torques cancel by symmetry to ~1e-17 N m:
    # after 1 s, drifts of order 1e-14 m and rad.  1e-10 is far below any real imbalance
    # (a 1e-6 thrust error alone would give 5e-6 m).
    np.testing.assert_allclose(m.p, p0, atol=1e-10)
    np.testing.assert_allclose(m.euler, yaw, atol=1e-10)
    np.testing.assert_allclose(m.v, 0, atol=1e-10)
    np.testing.assert_allclose(m.euler_rate, 0, atol=1e-10)


def test_hover_is_not_trivially_still(any_team3):
    """Positive control: 1 % more thrust on one quad moves it by ½·0.0981·1² ≈ 4.9 cm in 1 s."""
    team3 = any_team3
    plant = MujocoPlant(team3)
    plant.reset(rest(3))
    cmd = np.full((3, 4), hover_per_rotor(team3))
    cmd[1] *= 1.01
    plant.step(cmd, 1000)
    z = plant.measure().p[:, 2]
    # semi-implicit Euler on constant acceleration: z = a T²/2 + a T h/2 exactly
    np.testing.assert_allclose(z[1], 0.0981 * (0.5 + 0.0005), rtol=1e-9)
    np.testing.assert_allclose(z[[0, 2]], 0.0, atol=1e-10)


@pytest.mark.parametrize("euler", [[0.0, 0.0, 0.0], [0.3, -0.2, 1.1]])
def test_actuator_layout_gives_b_tau_u(team3, euler):
    """qacc of the body rates is b_τ ⊙ u_τ for ω̄² = G_m⁻¹ [u_τ; u_z] (at rest: no gyroscopic term)."""
    plant = MujocoPlant(team3)
    plant.reset(rest(3, [euler] * 3))
    d, m = plant.data, plant.model
    u_tau = np.array([[0.01, -0.02, 0.005], [-0.03, 0.0, 0.0], [0.0, 0.0, -0.01]])
    u_z = 9.81
    cmd = np.linalg.solve(EQ4, np.column_stack([u_tau, np.full(3, u_z)]).T).T
    assert (cmd > 0).all()
    d.ctrl[team3.actuator_ids] = cmd
    mujoco.mj_forward(m, d)
    qacc = d.qacc[team3.qvel_index]
    # free-joint angular acceleration is in the body frame; b_τ = k_t k_w / J, exact decimals:
    # MuJoCo's arithmetic gives them to ~1e-15 relative
    np.testing.assert_allclose(qacc[:, 3:], B_TAU * u_tau, rtol=1e-9, atol=1e-12)
    nz = u_tau != 0
    assert np.all(np.sign(qacc[:, 3:][nz]) == np.sign(u_tau[nz]))  # b_τ > 0 (E1)
    # thrust along body z, R e3 of docs/paper-notes.md §3: p̈ = R e3 u_z k_w/m − g e3
    f, t, s = euler
    cf, sf, ct, st, cs, ss = np.cos(f), np.sin(f), np.cos(t), np.sin(t), np.cos(s), np.sin(s)
    Re3 = np.array([cs * st * cf + ss * sf, ss * st * cf - cs * sf, ct * cf])
    np.testing.assert_allclose(qacc[:, :3], np.broadcast_to(Re3 * u_z - [0, 0, 9.81], (3, 3)), atol=1e-12)


def test_positive_yaw_command_gives_positive_yaw_acceleration(any_team3):
    """The sign trap of docs/mujoco-notes.md: u_ψ > 0 must yaw the vehicle positively (about +z)."""
    plant = MujocoPlant(any_team3)
    plant.reset(rest(3))
    cmd = np.linalg.solve(EQ4, [0.0, 0.0, 0.1, 9.81])
    plant.step(np.tile(cmd, (3, 1)), 20)
    assert (plant.measure().euler[:, 2] > 0).all() and (plant.measure().euler_rate[:, 2] > 0).all()


def forward_qfrc(plant, team, cmd):
    plant.data.ctrl[team.actuator_ids] = cmd
    mujoco.mj_forward(plant.model, plant.data)
    return plant.data.qfrc_actuator[team.qvel_index].copy(), plant.data.actuator_force[team.actuator_ids].copy()


def test_fault_scales_thrust_and_yaw_torque():
    team_h, team_f = build_team(AIRFRAME, 2), build_team(AIRFRAME, 2)
    rho = 0.3
    healthy = MujocoPlant(team_h)
    faulty = MujocoPlant(team_f, FaultSchedule(2, [Fault(quad=1, rotor=2, effectiveness=rho, time=0.0)]))
    for plant, team in ((healthy, team_h), (faulty, team_f)):
        plant.reset(rest(2))
    np.testing.assert_array_equal(faulty.effectiveness, [[1, 1, 1, 1], [1, 1, rho, 1]])
    # rotor 3 of quadrotor 2 alone: every component of its generalized force (thrust, roll/pitch
    # moment, yaw drag torque) is scaled by ρ — MuJoCo is linear in the gain, so to round-off
    only = np.zeros((2, 4))
    only[1, 2] = 2.0
    qh, fh = forward_qfrc(healthy, team_h, only)
    qf, ff = forward_qfrc(faulty, team_f, only)
    assert abs(qh[1, 2]) > 1 and abs(qh[1, 5]) > 1  # thrust and yaw torque are both there
    np.testing.assert_allclose(qf, rho * qh, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(ff, rho * fh, rtol=1e-12, atol=1e-15)
    # all rotors at hover: the fault removes (1 − ρ) of rotor 3's share, nothing else
    hover = np.full((2, 4), 9.81 / 4)
    qh_all, _ = forward_qfrc(healthy, team_h, hover)
    qf_all, _ = forward_qfrc(faulty, team_f, hover)
    q3, _ = forward_qfrc(healthy, team_h, np.where(np.arange(4) == 2, hover, 0.0) * [[0], [1]])
    np.testing.assert_allclose(qf_all, qh_all - (1 - rho) * q3, atol=1e-12)
    # and that change is what (4) with K_ρ says: Δu = G_m (ρ − 1) ω3² e_3, delivered as
    # thrust k_w u_z and body torques (k_t k_w u_φ, k_t k_w u_θ, l_τ u_ψ) (Section 4 airframe)
    du = EQ4 @ np.array([0.0, 0.0, (rho - 1.0) * 9.81 / 4, 0.0])
    expected = np.array([0.0, 0.0, du[3], 0.164 * du[0], 0.164 * du[1], 0.904 * du[2]])
    np.testing.assert_allclose(qf_all[1] - qh_all[1], expected, atol=1e-12)
    np.testing.assert_allclose(qf_all[0], qh_all[0], atol=0)  # the other quadrotor is untouched


@pytest.mark.parametrize("actuators", [True, False], ids=["actuators", "forces"])
def test_fault_takes_effect_at_its_own_physics_step(actuators):
    team_a, team_b = build_team(AIRFRAME, 1, actuators=actuators), build_team(AIRFRAME, 1)
    plant = MujocoPlant(team_a, FaultSchedule(1, [Fault(0, 0, 0.5, 0.012)]))
    plant.reset(rest(1))
    cmd = np.array([[2.6, 2.4, 2.5, 2.45]])
    for _ in range(4):
        plant.step(cmd, 5)  # the fault falls inside the third call, at step 12
    # reference: the same by hand in MuJoCo, gain halved after exactly 12 steps
    m, d = team_b.model, mujoco.MjData(team_b.model)
    d.qpos[team_b.qpos_index[0, 3]] = 1.0
    d.ctrl[team_b.actuator_ids[0]] = cmd[0]
    mujoco.mj_step(m, d, nstep=12)
    m.actuator_gainprm[team_b.actuator_ids[0, 0], 0] *= 0.5
    mujoco.mj_step(m, d, nstep=8)
    # the actuators: bit for bit; the rotor forces: to rounding (~1e-16 per step; a fault one
    # step early or late would differ by ~1e-6 m/s)
    tol = 0.0 if actuators else 1e-13
    np.testing.assert_allclose(plant.data.qpos, d.qpos, rtol=0, atol=tol)
    np.testing.assert_allclose(plant.data.qvel, d.qvel, rtol=0, atol=tol)
    # a reset restores the healthy gain
    plant.reset(rest(1))
    if actuators:
        assert plant.model.actuator_gainprm[team_a.actuator_ids[0, 0], 0] == 1.0
    else:
        np.testing.assert_array_equal(plant.rotors._params[2], team_a.rotors.gain)


def test_measure_round_trip_and_mujoco_kinematics(team3):
    rng = np.random.default_rng(3)
    state = TeamState(
        p=rng.normal(scale=3.0, size=(3, 3)),
        v=rng.normal(size=(3, 3)),
        euler=np.column_stack([rng.uniform(-1.2, 1.2, 3), rng.uniform(-1.2, 1.2, 3), rng.uniform(-3.1, 3.1, 3)]),
        euler_rate=rng.normal(size=(3, 3)),
    )
    plant = MujocoPlant(team3)
    plant.reset(state)
    got = plant.measure()
    # conversions Θ→quat→Θ and dΘ→ω→dΘ: round-off amplified by at most 1/cos θ ≈ 3 here
    for name in ("p", "v", "euler", "euler_rate"):
        np.testing.assert_allclose(getattr(got, name), getattr(state, name), rtol=0, atol=1e-12, err_msg=name)
    # MuJoCo's own kinematics: orientation R = Rz(ψ) Ry(θ) Rx(φ), world angular velocity
    # ω = ψ̇ e_z + θ̇ Rz(ψ) e_y + φ̇ Rz(ψ) Ry(θ) e_x (ZYX, docs/paper-notes.md §3)
    res = np.zeros(6)
    for i in range(3):
        f, t, s = state.euler[i]
        R = rot("z", s) @ rot("y", t) @ rot("x", f)
        np.testing.assert_allclose(plant.data.xmat[team3.body_ids[i]].reshape(3, 3), R, atol=1e-12)
        df, dt, ds = state.euler_rate[i]
        omega = ds * np.array([0, 0, 1.0]) + dt * rot("z", s)[:, 1] + df * (rot("z", s) @ rot("y", t))[:, 0]
        mujoco.mj_objectVelocity(plant.model, plant.data, mujoco.mjtObj.mjOBJ_BODY, team3.body_ids[i], res, 0)
        np.testing.assert_allclose(res[:3], omega, atol=1e-12)
        np.testing.assert_allclose(res[3:], state.v[i], atol=1e-12)


def test_team_names(team3):
    m = team3.model
    kinds = {
        mujoco.mjtObj.mjOBJ_BODY: m.nbody,
        mujoco.mjtObj.mjOBJ_JOINT: m.njnt,
        mujoco.mjtObj.mjOBJ_GEOM: m.ngeom,
        mujoco.mjtObj.mjOBJ_SITE: m.nsite,
        mujoco.mjtObj.mjOBJ_ACTUATOR: m.nu,
    }
    for kind, count in kinds.items():
        names = [mujoco.mj_id2name(m, kind, i) for i in range(count)]
        named = [n for n in names if n]
        assert len(set(named)) == len(named), f"duplicate {kind} names"
        for n in named:
            if "/" in n:
                head = n.split("/")[0]
                assert head in {f"quad{i}" for i in range(3)}, n
                assert not n.startswith(f"{head}/{head}/"), n  # the doubled-prefix trap of docs/mujoco-notes.md
    for i in range(3):
        for k in range(4):
            assert mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_ACTUATOR, team3.actuator_ids[i, k]) == f"quad{i}/thrust{k + 1}"
        # each quad's actuators sit on its own rotor sites
        sites = m.actuator_trnid[team3.actuator_ids[i], 0]
        assert [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_SITE, s) for s in sites] == [f"quad{i}/rotor{k}" for k in range(1, 5)]
        assert m.body_rootid[m.site_bodyid[sites]].tolist() == [team3.body_ids[i]] * 4


def test_no_contacts_between_quads_by_default():
    overlap = rest(2, p=[[0.0, 0.0, 1.0], [0.05, 0.0, 1.0]])  # bumpers (0.2 m half-size) overlap, 1 m above the floor
    for contacts, expect in ((False, 0), (True, 1)):
        team = build_team(AIRFRAME, 2, contacts=contacts)
        assert bool(team.model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT) == (not contacts)
        plant = MujocoPlant(team)
        plant.reset(overlap)
        plant.step(np.full((2, 4), 9.81 / 4), 1)
        assert (plant.data.ncon > 0) == bool(expect)


def test_nan_command_names_the_quad(any_team3):
    plant = MujocoPlant(any_team3)
    plant.reset(rest(3))
    cmd = np.full((3, 4), 9.81 / 4)
    plant.step(cmd, 5)
    assert plant.check() is None  # positive control
    cmd[1, 2] = np.nan
    plant.step(cmd, 5)
    div = plant.check()
    assert div is not None and div.quad == 1  # 0-based: quadrotor 2
    assert "BADCTRL" in div.message and div.time == pytest.approx(0.010)


def test_bad_acceleration_reset_is_reported(team3):
    plant = MujocoPlant(team3)
    plant.reset(rest(3))
    plant.data.xfrc_applied[team3.body_ids[2], 2] = 1e12  # |qacc| 1e12 > mjMAXVAL: MuJoCo resets
    plant.step(np.full((3, 4), 9.81 / 4), 5)
    div = plant.check()
    assert div is not None and "BADQACC" in div.message and div.quad == 2


def test_bad_velocity_reset_is_reported(any_team3):
    team3 = any_team3
    plant = MujocoPlant(team3)
    plant.reset(rest(3))
    plant.data.qvel[team3.qvel_adr[1] + 1] = 1e11
    plant.step(np.full((3, 4), 9.81 / 4), 5)
    div = plant.check()
    assert div is not None and "BADQVEL" in div.message


def test_time_going_back_is_reported(any_team3):
    plant = MujocoPlant(any_team3)
    plant.reset(rest(3))
    plant.step(np.full((3, 4), 9.81 / 4), 50)
    assert plant.check() is None
    plant.data.time = 0.0  # what a silent reset looks like from outside
    div = plant.check()
    assert div is not None and "reset" in div.message


MODEL_FILES = sorted((REPO / "models").rglob("*.xml"))


@pytest.mark.parametrize("path", MODEL_FILES, ids=[str(p.relative_to(REPO)) for p in MODEL_FILES])
def test_model_file_compiles_and_hovers_without_warnings(path):
    m = mujoco.MjModel.from_xml_path(str(path))
    d = mujoco.MjData(m)
    hover_key = next((k for k in range(m.nkey) if mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_KEY, k) == "hover"), None)
    if hover_key is not None:
        mujoco.mj_resetDataKeyframe(m, d, hover_key)
    elif m.nu:
        body = m.body("quad").id
        d.ctrl[:] = m.body_subtreemass[body] * -m.opt.gravity[2] / (m.nu * m.actuator_gainprm[:, 0])
    q0 = d.qpos.copy()
    mujoco.mj_step(m, d, nstep=int(round(1.0 / m.opt.timestep)))
    assert all(d.warning[i].number == 0 for i in range(len(d.warning))), [
        (mujoco.mjtWarning(i).name, d.warning[i].number) for i in range(len(d.warning)) if d.warning[i].number
    ]
    if m.nu:  # a hover keyframe / command holds the vehicle (statics, as above)
        np.testing.assert_allclose(d.qpos, q0, atol=1e-9)


def test_team_xml_of_a_run_loads_on_its_own(tmp_path, load_paper):
    from quadsim.run import fly, write_outputs

    s = load_paper("duration=0.05", "controller.name=model_based", "faults=[]")
    write_outputs(s, fly(s), tmp_path, figures=False)
    text = (tmp_path / "team.xml").read_text()
    alone = mujoco.MjModel.from_xml_string(text)
    ref = build_team(s.airframe_path, s.n_quads, s.physics.timestep, s.physics.contacts, s.physics.integrator).model
    assert (alone.nq, alone.nv, alone.nu, alone.nbody) == (ref.nq, ref.nv, ref.nu, ref.nbody) == (21, 18, 12, 7)
    assert alone.opt.timestep == ref.opt.timestep and alone.opt.disableflags == ref.opt.disableflags
    np.testing.assert_array_equal(alone.actuator_gainprm, ref.actuator_gainprm)
    np.testing.assert_array_equal(alone.actuator_gear, ref.actuator_gear)
    np.testing.assert_array_equal(alone.body_mass, ref.body_mass)
    np.testing.assert_array_equal(alone.body_inertia, ref.body_inertia)
    team = load_team_xml(tmp_path / "team.xml")
    np.testing.assert_array_equal(team.actuator_ids, np.arange(12).reshape(3, 4))
