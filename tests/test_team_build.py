"""The replicated team builder against dm_control attaching every copy (the builder it replaced).

``build_team`` composes one copy with dm_control and replicates its MJCF; the reference here is
``compose_team_mjcf(airframe, N)``, which attaches all N copies with dm_control.  Compared: the
MJCF itself, the compiled model MuJoCo makes of it, and trajectories stepped by MuJoCo.
"""

import copy
import xml.etree.ElementTree as ET
from pathlib import Path

import mujoco
import numpy as np
import pytest

from quadsim.sim.plants.rotor_forces import RotorActuators, rotor_wrench_map
from quadsim.sim.team import build_team, compose_team_mjcf, load_team_xml

REPO = Path(__file__).resolve().parent.parent
AIRFRAMES = {"paper_quad": REPO / "models" / "paper_quad" / "paper_quad.xml", "f450": REPO / "models" / "f450" / "f450.xml"}
OBJECTS = [
    mujoco.mjtObj.mjOBJ_BODY,
    mujoco.mjtObj.mjOBJ_JOINT,
    mujoco.mjtObj.mjOBJ_GEOM,
    mujoco.mjtObj.mjOBJ_SITE,
    mujoco.mjtObj.mjOBJ_ACTUATOR,
    mujoco.mjtObj.mjOBJ_MATERIAL,
    mujoco.mjtObj.mjOBJ_TEXTURE,
    mujoco.mjtObj.mjOBJ_CAMERA,
    mujoco.mjtObj.mjOBJ_LIGHT,
]
SIZES = ("nq", "nv", "nu", "na", "nbody", "njnt", "ngeom", "nsite", "nmat", "ntex", "ncam", "nlight", "nsensor")
ARRAYS = (
    "body_parentid", "body_mass", "body_inertia", "body_pos", "body_quat", "body_ipos", "body_iquat", "body_subtreemass",
    "jnt_type", "jnt_qposadr", "jnt_dofadr", "geom_type", "geom_size", "geom_pos", "geom_quat", "geom_bodyid",
    "geom_contype", "geom_conaffinity", "geom_matid", "geom_rgba", "site_pos", "site_quat", "site_bodyid",
    "actuator_trntype", "actuator_trnid", "actuator_gear", "actuator_gainprm", "actuator_biasprm", "actuator_ctrlrange",
    "actuator_ctrllimited", "actuator_forcerange", "actuator_forcelimited", "mat_rgba",
)  # fmt: skip


def names(model, kind, count):
    return [mujoco.mj_id2name(model, kind, i) for i in range(count)]


def object_names(model):
    """Every named object kind → its names, in id order."""
    sizes = (model.nbody, model.njnt, model.ngeom, model.nsite, model.nu, model.nmat, model.ntex, model.ncam, model.nlight)
    return {kind: names(model, kind, n) for kind, n in zip(OBJECTS, sizes)}


def attached(airframe, n, **options):
    root = compose_team_mjcf(airframe, n, **options)
    xml = root.to_xml_string()
    return xml, mujoco.MjModel.from_xml_string(xml, root.get_assets())


def assert_same_model(new, old, arrays=ARRAYS):
    for size in SIZES:
        assert getattr(new, size) == getattr(old, size), size
    for name in arrays:
        np.testing.assert_array_equal(getattr(new, name), getattr(old, name), err_msg=name)
    assert object_names(new) == object_names(old)
    assert new.opt.timestep == old.opt.timestep and new.opt.integrator == old.opt.integrator
    assert new.opt.disableflags == old.opt.disableflags


@pytest.mark.parametrize("airframe", AIRFRAMES, ids=list(AIRFRAMES))
def test_replicated_team_is_the_attached_team(airframe):
    path = AIRFRAMES[airframe]
    old_xml, old = attached(path, 3)
    team = build_team(path, 3)
    assert ET.canonicalize(team.xml, strip_text=True) == ET.canonicalize(old_xml, strip_text=True)
    assert_same_model(team.model, old)
    assert names(team.model, mujoco.mjtObj.mjOBJ_ACTUATOR, 12) == [f"quad{i}/thrust{k}" for i in range(3) for k in range(1, 5)]
    # the same trajectories, bit for bit: 300 steps of random rotor commands from a random state
    rng = np.random.default_rng(0)
    d_new, d_old = mujoco.MjData(team.model), mujoco.MjData(old)
    qpos = old.qpos0.copy()
    qpos[team.qpos_index[:, :3]] = rng.normal(size=(3, 3))
    quat = rng.normal(size=(3, 4))
    qpos[team.qpos_index[:, 3:]] = quat / np.linalg.norm(quat, axis=1, keepdims=True)
    qvel = rng.normal(size=old.nv)
    for d in (d_new, d_old):
        d.qpos[:], d.qvel[:] = qpos, qvel
    hover = team.model.body_subtreemass[team.body_ids[0]] * 9.81 / 4 / team.model.actuator_gainprm[0, 0]
    for _ in range(30):
        ctrl = hover * (1 + 0.3 * rng.normal(size=old.nu))
        for d, m in ((d_new, team.model), (d_old, old)):
            d.ctrl[:] = ctrl
            mujoco.mj_step(m, d, nstep=10)
    assert np.abs(d_old.qpos - qpos).max() > 0.1  # it did move
    np.testing.assert_array_equal(d_new.qpos, d_old.qpos)
    np.testing.assert_array_equal(d_new.qvel, d_old.qvel)


def test_options_reach_the_replicated_team():
    old_xml, old = attached(AIRFRAMES["paper_quad"], 2, timestep=0.002, contacts=True, integrator="implicitfast")
    team = build_team(AIRFRAMES["paper_quad"], 2, timestep=0.002, contacts=True, integrator="implicitfast")
    assert_same_model(team.model, old)
    assert team.model.opt.timestep == 0.002 and team.model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST


def test_an_unnamed_airframe_element_is_copied_as_attach_copies_it(tmp_path):
    """An element of the airframe with no name (nothing that says ``quad0/``) is still one per copy."""
    text = AIRFRAMES["paper_quad"].read_text()
    sky = '<texture type="skybox" builtin="gradient" rgb1="0.3 0.5 0.7" rgb2="0 0 0" width="32" height="32"/>'
    airframe = tmp_path / "sky_quad.xml"
    airframe.write_text(text.replace("<asset>", "<asset>\n    " + sky, 1))
    old_xml, old = attached(airframe, 3)
    team = build_team(airframe, 3)
    assert old.ntex == 1 + 3  # the arena's grid and one sky per copy
    assert ET.canonicalize(team.xml, strip_text=True) == ET.canonicalize(old_xml, strip_text=True)
    assert_same_model(team.model, old)


def random_state(model, qpos_adr, qvel_adr, rng):
    """Free joints at random positions, unit quaternions and velocities."""
    qpos, qvel = model.qpos0.copy(), np.zeros(model.nv)
    quat = rng.normal(size=(qpos_adr.size, 4))
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    for i, (a, b) in enumerate(zip(qpos_adr, qvel_adr)):
        qpos[a : a + 3], qpos[a + 3 : a + 7] = rng.normal(size=3), quat[i]
        qvel[b : b + 6] = rng.normal(size=6)
    return qpos, qvel


def dynamics(model, qpos, qvel):
    """Mass matrix and bias forces MuJoCo computes at one state."""
    data = mujoco.MjData(model)
    data.qpos[:], data.qvel[:] = qpos, qvel
    mujoco.mj_forward(model, data)
    mass = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, mass)
    return mass, data.qfrc_bias.copy()


@pytest.mark.parametrize("airframe", AIRFRAMES, ids=list(AIRFRAMES))
def test_team_compiled_for_physics_alone(airframe):
    """Without the rotor actuators the team is compiled for physics alone (``compile_physics``):
    the visual geoms and the sites are gone, each airframe is fused into its frame, and MuJoCo
    computes the same mass matrix and bias forces as for the full team; the rotors' wrench map
    and the actuators' numbers come along."""
    path = AIRFRAMES[airframe]
    n = 4
    full, bare = build_team(path, n), build_team(path, n, actuators=False)
    fm, bm = full.model, bare.model
    assert full.actuated and not bare.actuated
    assert bm.nu == 0 and fm.nu == 16
    assert bare.xml == full.xml  # team.xml keeps everything
    for size in ("nq", "nv", "njnt"):
        assert getattr(bm, size) == getattr(fm, size), size
    assert bm.nsite == 0  # nothing refers to them once the actuators are gone: the rotor layout is kept instead
    assert bm.nbody == 1 + np.count_nonzero(fm.body_jntnum[1:])  # bodies without joints fused into their parents
    collides = (fm.geom_contype != 0) | (fm.geom_conaffinity != 0)
    assert bm.ngeom == np.count_nonzero(collides) < fm.ngeom
    geom = mujoco.mjtObj.mjOBJ_GEOM
    assert names(bm, geom, bm.ngeom) == [g for g, c in zip(names(fm, geom, fm.ngeom), collides) if c]
    np.testing.assert_array_equal(bm.body_subtreemass[bare.body_ids], fm.body_subtreemass[full.body_ids])
    qpos, qvel = random_state(fm, full.qpos_adr, full.qvel_adr, np.random.default_rng(3))
    (m_full, bias_full), (m_bare, bias_bare) = (dynamics(m, qpos, qvel) for m in (fm, bm))
    scale = np.abs(m_full).max()
    np.testing.assert_allclose(m_bare, m_full, rtol=0, atol=1e-14 * scale)  # sums of the same products: round-off
    np.testing.assert_allclose(bias_bare, bias_full, rtol=0, atol=1e-13 * np.abs(bias_full).max())
    # the rotors act on the frames, as they did on the airframes: the same wrench per unit force
    bodies, wrench = bare.rotor_wrench()
    np.testing.assert_array_equal(bodies, bare.body_ids)
    _, expected_wrench = rotor_wrench_map(fm, full.rotor_site_ids, full.rotors.gear)
    np.testing.assert_allclose(wrench, expected_wrench, rtol=0, atol=1e-15)
    np.testing.assert_allclose(bare.rotor_arms()[1], full.rotor_arms()[1], rtol=0, atol=1e-15)
    expected = RotorActuators.from_model(fm, full.actuator_ids)
    for field in RotorActuators.__dataclass_fields__:
        np.testing.assert_array_equal(getattr(bare.rotors, field), getattr(expected, field), err_msg=field)
    np.testing.assert_array_equal(bare.rotor_site_ids, -1)
    np.testing.assert_array_equal(bare.actuator_ids, -1)
    np.testing.assert_array_equal(bare.rotor_geom_ids, -1)  # the discs are visual: rendering uses team.xml
    for attr in ("qpos_adr", "qvel_adr"):
        np.testing.assert_array_equal(getattr(bare, attr), getattr(full, attr), err_msg=attr)


def test_an_airframe_with_a_sensor_keeps_its_sites(tmp_path):
    """A sensor may read a site, so a team compiled for physics alone keeps the sites then, and
    its rotor wrench is read from them: the same as the full model's."""
    text = AIRFRAMES["paper_quad"].read_text()
    airframe = tmp_path / "gyro_quad.xml"
    airframe.write_text(text.replace("</mujoco>", '  <sensor>\n    <gyro name="gyro" site="imu"/>\n  </sensor>\n</mujoco>'))
    full, bare = build_team(airframe, 3), build_team(airframe, 3, actuators=False)
    assert bare.model.nsensor == 3 and bare.model.nsite == full.model.nsite and bare.rotor_layout is None
    bodies, wrench = bare.rotor_wrench()
    np.testing.assert_array_equal(bodies, bare.body_ids)
    np.testing.assert_allclose(wrench, full.rotor_wrench()[1], rtol=0, atol=1e-15)


def fly_free(model, steps, seed):
    """``steps`` of ``mj_step`` from rest with random wrenches on every body: the final ``qpos``, ``qvel``."""
    rng = np.random.default_rng(seed)
    data = mujoco.MjData(model)
    for _ in range(steps):
        data.xfrc_applied[1:] = rng.normal(scale=[2.0, 2.0, 12.0, 0.05, 0.05, 0.05], size=(model.nbody - 1, 6))
        mujoco.mj_step(model, data)
    return data.qpos.copy(), data.qvel.copy()


def test_passive_forces_are_skipped_only_where_there_are_none(tmp_path):
    """With nothing for them to compute, springs and dampers are disabled: MuJoCo steps the team to
    the same numbers, bit for bit; an airframe with gravity compensation keeps them."""
    bare = build_team(AIRFRAMES["paper_quad"], 3, actuators=False).model
    off = mujoco.mjtDisableBit.mjDSBL_SPRING | mujoco.mjtDisableBit.mjDSBL_DAMPER
    assert bare.opt.disableflags & off == off
    passive = copy.copy(bare)  # the same model with MuJoCo's passive forces computed
    passive.opt.disableflags &= ~off
    for a, b in zip(fly_free(bare, 300, 1), fly_free(passive, 300, 1)):
        np.testing.assert_array_equal(a, b)
    lifted = tmp_path / "lifted.xml"  # half its weight compensated: a passive force
    body = '<body name="quad" pos="0 0 0"'
    lifted.write_text(AIRFRAMES["paper_quad"].read_text().replace(body, body + ' gravcomp="0.5"', 1))
    assert build_team(lifted, 2, actuators=False).model.opt.disableflags & off == 0


def test_the_constraint_stage_is_skipped_only_where_nothing_could_make_a_constraint():
    """With contacts off and no equality, limit or dry friction, MuJoCo's constraint stage is
    disabled: the same numbers bit for bit (qacc is qacc_smooth either way); contacts on keep it,
    and so would a limit, dry friction or an equality (:func:`has_constraints` on small models)."""
    bare = build_team(AIRFRAMES["paper_quad"], 3, actuators=False).model
    off = int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
    assert bare.opt.disableflags & off
    solved = copy.copy(bare)  # the same model with the constraint stage run
    solved.opt.disableflags &= ~off
    for a, b in zip(fly_free(bare, 300, 2), fly_free(solved, 300, 2)):
        np.testing.assert_array_equal(a, b)
    assert not build_team(AIRFRAMES["paper_quad"], 3, contacts=True, actuators=False).model.opt.disableflags & off
    from quadsim.sim.team import CONSTRAINT_SOURCES, has_constraints

    def model(body: str, extra: str = "") -> mujoco.MjModel:
        return mujoco.MjModel.from_xml_string(
            f'<mujoco><option><flag contact="disable"/></option><worldbody>{body}</worldbody>{extra}</mujoco>'
        )

    free = '<body name="a"><freejoint/><geom size="0.1"/></body>'
    assert not has_constraints(model(free))
    assert has_constraints(model('<body><joint type="hinge" range="-1 1" limited="true"/><geom size="0.1"/></body>'))
    assert has_constraints(model('<body><joint type="hinge" frictionloss="0.1"/><geom size="0.1"/></body>'))
    assert has_constraints(
        model(free + '<body name="b" pos="1 0 0"><freejoint/><geom size="0.1"/></body>', '<equality><weld body1="a" body2="b"/></equality>')
    )
    rope = '<site name="anchor" pos="0 0 2"/><site name="post" pos="0.5 0 2.2"/>' + free.replace("</body>", '<site name="hook"/></body>')

    def tendon(attributes: str = "", post: str = "") -> str:
        sites = f'<site site="anchor"/><site site="post" {post}/><site site="hook"/>'
        return f'<tendon><spatial name="rope" stiffness="100" springlength="0.5" {attributes}>{sites}</spatial></tendon>'

    assert not has_constraints(model(rope, tendon()))
    assert has_constraints(model(rope, tendon('limited="true" range="0 1"')))
    assert has_constraints(model(rope, tendon('frictionloss="0.1"')))
    assert has_constraints(model(rope, tendon(post='capstan="0.5"')))
    # every constraint type MuJoCo knows has its source checked: a new one fails here until it is
    names = {name for name in dir(mujoco.mjtConstraint) if name.startswith("mjCNSTR_")}
    assert names == set(CONSTRAINT_SOURCES), names ^ set(CONSTRAINT_SOURCES)


def test_team_xml_loads_back(tmp_path):
    team = build_team(AIRFRAMES["f450"], 5, actuators=False)
    (tmp_path / "team.xml").write_text(team.xml)
    back = load_team_xml(tmp_path / "team.xml")
    team = build_team(AIRFRAMES["f450"], 5)  # what a run that flew the team without actuators renders
    assert back.actuated and back.n_quads == 5 and back.model.nu == 20
    np.testing.assert_array_equal(back.actuator_ids, np.arange(20).reshape(5, 4))
    np.testing.assert_array_equal(back.rotor_geom_ids, team.rotor_geom_ids)
    assert names(back.model, mujoco.mjtObj.mjOBJ_GEOM, back.model.ngeom) == names(team.model, mujoco.mjtObj.mjOBJ_GEOM, team.model.ngeom)
