"""The replicated team builder against dm_control attaching every copy (the builder it replaced).

``build_team`` composes one copy with dm_control and replicates its MJCF; the reference here is
``compose_team_mjcf(airframe, N)``, which attaches all N copies with dm_control.  Compared: the
MJCF itself, the compiled model MuJoCo makes of it, and trajectories stepped by MuJoCo.
"""

import xml.etree.ElementTree as ET
from pathlib import Path

import mujoco
import numpy as np
import pytest

from quadsim.sim.plants.rotor_forces import RotorActuators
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


@pytest.mark.parametrize("airframe", AIRFRAMES, ids=list(AIRFRAMES))
def test_team_without_rotor_actuators(airframe):
    """Compiled without the rotor actuators, the model is otherwise the same, and the actuators' numbers come along."""
    path = AIRFRAMES[airframe]
    full, bare = build_team(path, 4), build_team(path, 4, actuators=False)
    assert full.actuated and not bare.actuated
    assert bare.model.nu == 0 and full.model.nu == 16
    assert bare.xml == full.xml  # team.xml keeps them
    no_actuator = tuple(a for a in ARRAYS if not a.startswith("actuator_"))
    for size in SIZES:
        if size != "nu":
            assert getattr(bare.model, size) == getattr(full.model, size), size
    for name in no_actuator:
        np.testing.assert_array_equal(getattr(bare.model, name), getattr(full.model, name), err_msg=name)
    m = full.model
    expected = RotorActuators.from_model(m, full.actuator_ids)
    for field in RotorActuators.__dataclass_fields__:
        np.testing.assert_array_equal(getattr(bare.rotors, field), getattr(expected, field), err_msg=field)
    np.testing.assert_array_equal(bare.rotors.gear, m.actuator_gear[full.actuator_ids])
    np.testing.assert_array_equal(bare.rotor_site_ids, m.actuator_trnid[full.actuator_ids, 0])
    np.testing.assert_array_equal(bare.actuator_ids, -1)
    for attr in ("body_ids", "qpos_adr", "qvel_adr", "rotor_geom_ids"):
        np.testing.assert_array_equal(getattr(bare, attr), getattr(full, attr), err_msg=attr)


def test_team_xml_loads_back(tmp_path):
    team = build_team(AIRFRAMES["f450"], 5, actuators=False)
    (tmp_path / "team.xml").write_text(team.xml)
    back = load_team_xml(tmp_path / "team.xml")
    assert back.actuated and back.n_quads == 5 and back.model.nu == 20
    np.testing.assert_array_equal(back.actuator_ids, np.arange(20).reshape(5, 4))
    np.testing.assert_array_equal(back.rotor_geom_ids, team.rotor_geom_ids)
    assert names(back.model, mujoco.mjtObj.mjOBJ_GEOM, back.model.ngeom) == names(team.model, mujoco.mjtObj.mjOBJ_GEOM, team.model.ngeom)
