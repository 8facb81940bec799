"""Compose a team: one airframe N times under ``quad{i}/`` prefixes (dm_control mjcf).

Each airframe is attached to a frame in the arena and the *frame* gets the free joint
(a free joint must sit at the top level).  The airframe file's own free joint, which
lets it fly alone in ``python -m mujoco.viewer``, is removed before attaching.  Every
index the simulation needs is looked up by name here, once.

dm_control composes the arena with **one** copy under ``quad0/`` (prefixes, default classes
scoped to the copy, the frame with the free joint), and that copy's MJCF is then replicated
with ``quad0/`` renamed ``quad{i}/``, because ``mjcf`` costs about 60 ms per attached copy and
more as the model grows (N = 100: 6 s; replicated: 0.2 s).  The result is the MJCF that
attaching N times gives, element for element (``tests/test_team_build.py``).
"""

from __future__ import annotations

import re
import warnings
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

with warnings.catch_warnings():
    # dm_control picks its GL backend when it is imported: with MUJOCO_GL unset it tries GLFW
    # first, which warns where there is no display before dm_control moves on to EGL or OSMesa
    warnings.filterwarnings("ignore", message=r".*(DISPLAY|WAYLAND_DISPLAY) environment variable is missing")
    from dm_control import mjcf  # noqa: E402

from quadsim import resources  # noqa: E402
from quadsim.sim import names  # noqa: E402
from quadsim.sim.plants.rotor_forces import RotorActuators, rotor_arms, rotor_wrench_map  # noqa: E402


@dataclass
class Team:
    """A compiled team model and the index arrays into it.

    Attributes
    ----------
    model : the compiled ``MjModel``
    xml : the composed MJCF text, always with the rotor actuators (written to ``team.xml`` by a run)
    n_quads : N
    body_ids : (N,) id of each airframe's free body (the attachment frame)
    qpos_adr : (N,) start of each free joint in ``qpos`` (7 numbers: pos, quat wxyz)
    qvel_adr : (N,) start of each free joint in ``qvel`` (6 numbers: world lin. vel., body ang. vel.)
    actuator_ids : (N, 4) thrust actuators, rotor order 1..4 (-1 where ``model`` has none)
    rotor_geom_ids : (N, 4) visual rotor discs (rendering colours them; -1 where ``model`` has none)
    rotors : the rotor actuators' parameters, ``(N, 4, …)``, read from a compiled model that has them
    rotor_site_ids : (N, 4) the rotor sites the actuators act on (-1 where ``model`` has none)
    actuated : whether ``model`` holds the rotor actuators; False: compiled without them, for
        :class:`~quadsim.sim.plants.rotor_forces.RotorForces` (``physics.actuation: forces``),
        and for the physics alone (:func:`compile_physics`)
    rotor_layout : for a model without the rotor sites, ``(bodies (N,), wrench (N, 4, 6), arms (N, 4, 3))``
        of :meth:`rotor_wrench` and :meth:`rotor_arms`, read from a team of one that has them
    """

    model: mujoco.MjModel
    xml: str
    n_quads: int
    body_ids: np.ndarray
    qpos_adr: np.ndarray
    qvel_adr: np.ndarray
    actuator_ids: np.ndarray
    rotor_geom_ids: np.ndarray
    rotors: RotorActuators
    rotor_site_ids: np.ndarray
    actuated: bool = True
    rotor_layout: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    @property
    def qpos_index(self) -> np.ndarray:
        """(N, 7) indices of each quadrotor's free-joint coordinates in ``qpos``."""
        return self.qpos_adr[:, None] + np.arange(7)

    @property
    def qvel_index(self) -> np.ndarray:
        """(N, 6) indices of each quadrotor's free-joint velocities in ``qvel``."""
        return self.qvel_adr[:, None] + np.arange(6)

    def rotor_wrench(self) -> tuple[np.ndarray, np.ndarray]:
        """``(bodies (N,), wrench (N, 4, 6))`` of :func:`~quadsim.sim.plants.rotor_forces.rotor_wrench_map`."""
        if self.rotor_layout is not None:
            return self.rotor_layout[0], self.rotor_layout[1]
        return rotor_wrench_map(self.model, self.rotor_site_ids, self.rotors.gear)

    def rotor_arms(self) -> tuple[np.ndarray, np.ndarray]:
        """``(bodies (N,), arms (N, 4, 3))`` of :func:`~quadsim.sim.plants.rotor_forces.rotor_arms`."""
        if self.rotor_layout is not None:
            return self.rotor_layout[0], self.rotor_layout[2]
        return rotor_arms(self.model, self.rotor_site_ids)


def _arena(timestep: float, contacts: bool, integrator: str) -> mjcf.RootElement:
    """The arena alone, with the team's options."""
    arena = mjcf.from_path(str(resources.arena_path()))
    arena.model = "team"
    arena.option.timestep = timestep
    arena.option.integrator = integrator
    arena.option.flag.contact = "enable" if contacts else "disable"
    return arena


def compose_team_mjcf(
    airframe_path: str | Path,
    n_quads: int,
    timestep: float = 0.001,
    contacts: bool = False,
    integrator: str = "Euler",
) -> mjcf.RootElement:
    """The arena with ``n_quads`` copies of the airframe under ``quad{i}/``, each attached by dm_control."""
    if n_quads < 1:
        raise ValueError("a team needs at least one quadrotor")
    arena = _arena(timestep, contacts, integrator)
    for i in range(n_quads):
        quad = mjcf.from_path(str(airframe_path))
        quad.model = names.quad_prefix(i).rstrip("/")
        body = quad.find("body", names.AIRFRAME_BODY)
        if body is None:
            raise ValueError(f"{airframe_path}: no body named '{names.AIRFRAME_BODY}'")
        if body.freejoint is not None:
            body.freejoint.remove()
        body.pos = [0.0, 0.0, 0.0]
        frame = arena.attach(quad)
        frame.add("freejoint")
    return arena


_FIRST = names.quad_prefix(0)
_MARK = "quadsim-copies"
_REFERENCE = re.compile('="' + re.escape(_FIRST))  # an attribute value that starts with quad0/


def _text(element: ET.Element) -> str:
    """The element's MJCF without its tail, to compare elements by."""
    tail, element.tail = element.tail, None
    text = ET.tostring(element, encoding="unicode")
    element.tail = tail
    return text


def replicate_team_xml(
    xml: str, arena_xml: str, n_quads: int, drop_actuators: frozenset[str] = frozenset(), drop_sites: bool = False
) -> str:
    """The MJCF of a team of one (``quad0/``) with its quadrotor repeated as ``quad0/ … quad{N-1}/``.

    In every section (``default``, ``asset``, ``worldbody``, ``actuator``, …) the top-level
    elements that the arena alone does not have are quadrotor 1's; they move to the end of the
    section, ``n_quads`` times, with every attribute value that starts with ``quad0/`` renamed
    (a reference inside a list of names would not be).  That is where, and how, dm_control's
    attach puts them.

    Parameters
    ----------
    xml : a team of one, from :func:`compose_team_mjcf`
    arena_xml : the arena alone, written by dm_control with the same options
    n_quads : N
    drop_actuators : names (in ``quad0/``) of actuators to leave out of the copies
    drop_sites : leave the quadrotor's sites out of the copies
    """
    root = ET.fromstring(xml)
    arena = {section.tag: [_text(c) for c in section] for section in ET.fromstring(arena_xml)}
    if root.find("keyframe") is not None:
        raise ValueError("a team cannot be replicated from an airframe with keyframes")
    fragments = []
    for section in root:
        theirs = list(arena.get(section.tag, []))
        owned = []
        for child in section:
            text = _text(child)
            if text in theirs:
                theirs.remove(text)
            else:
                owned.append(child)
        if not owned:
            continue
        for child in owned:
            section.remove(child)
        kept = [c for c in owned if not (section.tag == "actuator" and c.get("name") in drop_actuators)]
        if drop_sites and section.tag == "worldbody":
            for element in kept:
                for parent in list(element.iter()):
                    for site in parent.findall("site"):
                        parent.remove(site)
        ET.SubElement(section, _MARK, {"i": str(len(fragments))})
        fragments.append("".join(ET.tostring(c, encoding="unicode") for c in kept))
    text = ET.tostring(root, encoding="unicode")
    for j, fragment in enumerate(fragments):
        copies = "".join(_REFERENCE.sub('="' + names.quad_prefix(i), fragment) for i in range(n_quads))
        text = text.replace(f'<{_MARK} i="{j}" />', copies)
    return text


def _rotor_actuator_ids(model: mujoco.MjModel, n: int) -> np.ndarray:
    """(n, 4) ids of the rotor actuators ``quad{i}/thrust1..4``."""
    return np.array([[model.actuator(names.quad_prefix(i) + names.thrust_actuator(k)).id for k in range(4)] for i in range(n)])


def index_team(
    model: mujoco.MjModel,
    xml: str,
    rotors: RotorActuators | None = None,
    site_names: list[str] | None = None,
    rotor_layout: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
) -> Team:
    """Look up every index a team simulation needs, by name.

    A model without the rotor actuators needs ``rotors`` (read from one that has them) and
    ``site_names``, the rotor sites within one airframe (``rotor1..4``), or, without the sites
    too, their ``rotor_layout`` (:attr:`Team.rotor_layout`).
    """
    n = 0
    while True:
        try:
            model.body(names.quad_prefix(n))
        except KeyError:
            break
        n += 1
    if n == 0:
        raise ValueError("model has no quad0/ body: not a quadsim team")
    body_ids = np.array([model.body(names.quad_prefix(i)).id for i in range(n)])
    jnt = model.body_jntadr[body_ids]
    if (jnt < 0).any() or (model.jnt_type[jnt] != mujoco.mjtJoint.mjJNT_FREE).any():
        raise ValueError("each quad{i}/ frame must carry one free joint")
    geom = mujoco.mjtObj.mjOBJ_GEOM  # -1 where absent: the discs are visual, gone from a model compiled for physics alone
    geoms = np.array([[mujoco.mj_name2id(model, geom, names.quad_prefix(i) + names.rotor_geom(k)) for k in range(4)] for i in range(n)])
    actuated = rotors is None
    if actuated:
        act = _rotor_actuator_ids(model, n)
        rotors = RotorActuators.from_model(model, act)
        sites = model.actuator_trnid[act, 0]
    else:
        act = np.full((n, 4), -1)
        if rotor_layout is None:
            sites = np.array([[model.site(names.quad_prefix(i) + s).id for s in site_names] for i in range(n)])
        else:
            sites = np.full((n, 4), -1)
    return Team(
        model=model,
        xml=xml,
        n_quads=n,
        body_ids=body_ids,
        qpos_adr=model.jnt_qposadr[jnt].astype(int),
        qvel_adr=model.jnt_dofadr[jnt].astype(int),
        actuator_ids=act,
        rotor_geom_ids=geoms,
        rotors=rotors,
        rotor_site_ids=sites,
        actuated=actuated,
        rotor_layout=rotor_layout,
    )


def build_team(
    airframe_path: str | Path,
    n_quads: int,
    timestep: float = 0.001,
    contacts: bool = False,
    integrator: str = "Euler",
    actuators: bool = True,
) -> Team:
    """Compose, compile and index a team of ``n_quads`` copies of one airframe.

    Parameters
    ----------
    actuators : compile the rotor actuators into the model (default); False compiles it
        without them, for rotor forces through ``qfrc_applied``, and for physics alone
        (:func:`compile_physics`, no sites).  ``Team.xml`` is the full model either way, and the
        actuators' parameters and the rotor layout are then read from compiled teams of one.
    """
    one_xml, assets, arena_xml = _team_of_one(airframe_path, n_quads, timestep, contacts, integrator)
    xml = replicate_team_xml(one_xml, arena_xml, n_quads)
    if actuators:
        return index_team(mujoco.MjModel.from_xml_string(xml, assets), xml)
    return _physics_team(one_xml, arena_xml, assets, n_quads, xml)


def _team_of_one(airframe_path: str | Path, n_quads: int, timestep: float, contacts: bool, integrator: str) -> tuple[str, dict, str]:
    """The MJCF of a team of one, its assets, and the arena's alone (what :func:`replicate_team_xml` takes)."""
    if n_quads < 1:
        raise ValueError("a team needs at least one quadrotor")
    root = compose_team_mjcf(airframe_path, 1, timestep, contacts, integrator)
    return root.to_xml_string(), root.get_assets(), _arena(timestep, contacts, integrator).to_xml_string()


def team_xml(airframe_path: str | Path, n_quads: int, timestep: float = 0.001, contacts: bool = False, integrator: str = "Euler") -> str:
    """:attr:`Team.xml` of :func:`build_team`, composed without compiling (a paper-plant run's ``team.xml``)."""
    one_xml, _, arena_xml = _team_of_one(airframe_path, n_quads, timestep, contacts, integrator)
    return replicate_team_xml(one_xml, arena_xml, n_quads)


def _physics_team(one_xml: str, arena_xml: str, assets: dict, n_quads: int, xml: str) -> Team:
    """The team of :func:`build_team` without rotor actuators, compiled for physics alone.

    The actuators' parameters come from the compiled team of one, and the rotor layout (the
    body, wrench and arms of each rotor) from that team compiled the same way, sites kept.  The
    team's copies then go without sites, unless something else could refer to them (a sensor,
    tendon, equality, plugin or other actuator).
    """
    one = mujoco.MjModel.from_xml_string(one_xml, assets)
    act = _rotor_actuator_ids(one, 1)
    rotor_names = frozenset(mujoco.mj_id2name(one, mujoco.mjtObj.mjOBJ_ACTUATOR, int(a)) for a in act[0])
    site_names = [mujoco.mj_id2name(one, mujoco.mjtObj.mjOBJ_SITE, int(s))[len(_FIRST) :] for s in one.actuator_trnid[act[0], 0]]
    rotors_one = RotorActuators.from_model(one, act, check=True)
    rotors = rotors_one.tiled(n_quads)
    physics_one = index_team(compile_physics(replicate_team_xml(one_xml, arena_xml, 1, rotor_names), assets), xml, rotors_one, site_names)
    m1 = physics_one.model
    if m1.nsensor or m1.ntendon or m1.neq or m1.nu or m1.nplugin:
        model = compile_physics(replicate_team_xml(one_xml, arena_xml, n_quads, rotor_names), assets)
        return index_team(model, xml, rotors, site_names)
    model = compile_physics(replicate_team_xml(one_xml, arena_xml, n_quads, rotor_names, drop_sites=True), assets)
    bodies, wrench = physics_one.rotor_wrench()
    _, arms = physics_one.rotor_arms()
    suffix = mujoco.mj_id2name(m1, mujoco.mjtObj.mjOBJ_BODY, int(bodies[0]))[len(_FIRST) :]
    layout = (
        np.array([model.body(names.quad_prefix(i) + suffix).id for i in range(n_quads)]),
        np.repeat(wrench, n_quads, axis=0),
        np.repeat(arms, n_quads, axis=0),
    )
    return index_team(model, xml, rotors, None, layout)


def compile_physics(xml: str, assets: dict | None = None) -> mujoco.MjModel:
    """Compile MJCF for simulation only: without what cannot change the motion.

    MuJoCo's compiler drops the purely visual geoms (``contype = conaffinity = 0``; where one
    gave a body its inertia, the body gets it as an explicit inertial) and the materials
    (``discardvisual``), and fuses each body without joints into its parent (``fusestatic``:
    the airframe into the frame that carries its free joint).  Half the bodies and a ninth of
    the geoms of the paper team remain, and ``mj_step`` need not place the rest every step.
    Where nothing could make a passive force (:func:`has_passive_forces`), MuJoCo's springs and
    dampers are disabled, which skips computing them; where nothing could make a constraint
    (:func:`has_constraints`), so is the constraint stage.  The free joints, and so
    ``qpos``/``qvel``, are those of the full model; rendering uses the full model (``team.xml``).
    """
    spec = mujoco.MjSpec.from_string(xml, assets=assets or {})
    spec.compiler.discardvisual = True
    spec.compiler.fusestatic = True
    model = spec.compile()
    if not has_passive_forces(model):  # mj_passive would add zeros: skip it (the same numbers, ~12 % of mj_step at N = 100)
        model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_SPRING | mujoco.mjtDisableBit.mjDSBL_DAMPER
    if not has_constraints(model):  # no constraint to make or solve: qacc is qacc_smooth either way (~7 % of mj_step at N = 100)
        model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONSTRAINT
    return model


#: MuJoCo's constraint types (``mjtConstraint``) and what makes each, as :func:`has_constraints` checks them;
#: ``tests/test_team_build.py`` fails if MuJoCo gains a type that is not here.
CONSTRAINT_SOURCES = {
    "mjCNSTR_EQUALITY": "an equality",
    "mjCNSTR_FRICTION_DOF": "dry friction on a dof (frictionloss)",
    "mjCNSTR_FRICTION_TENDON": "dry friction on a tendon (frictionloss)",
    "mjCNSTR_FRICTION_CAPSTAN": "capstan friction where a spatial tendon wraps (capstan)",
    "mjCNSTR_LIMIT_JOINT": "a joint limit",
    "mjCNSTR_LIMIT_TENDON": "a tendon limit",
    "mjCNSTR_CONTACT_FRICTIONLESS": "contacts on, or a flex",
    "mjCNSTR_CONTACT_PYRAMIDAL": "contacts on, or a flex",
    "mjCNSTR_CONTACT_ELLIPTIC": "contacts on, or a flex",
}


def has_constraints(model: mujoco.MjModel) -> bool:
    """Whether MuJoCo could make a constraint row (one of :data:`CONSTRAINT_SOURCES`): contacts on,
    an equality, a joint or tendon limit, dry friction on a dof or tendon, capstan friction on a
    tendon's wrap, or a flex (which makes its own contacts and edges)."""
    m = model
    return bool(
        not m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT or m.neq or m.jnt_limited.any()
        or m.tendon_limited.any() or m.dof_frictionloss.any() or m.tendon_frictionloss.any()
        or m.wrap_capstan.any() or m.nflex
    )  # fmt: skip


def has_passive_forces(model: mujoco.MjModel) -> bool:
    """Whether MuJoCo's passive forces can be non-zero: a spring or damper on a joint or tendon,
    gravity compensation, a fluid (``density``, ``viscosity``), a flex or a plugin."""
    m = model
    return bool(
        m.jnt_stiffness.any() or m.dof_damping.any() or m.tendon_stiffness.any() or m.tendon_damping.any()
        or m.body_gravcomp.any() or m.opt.density or m.opt.viscosity or m.nflex or m.nplugin
    )  # fmt: skip


def load_team_xml(path: str | Path) -> Team:
    """A team from a ``team.xml`` a run wrote (self-contained MJCF)."""
    path = Path(path)
    xml = path.read_text()
    model = mujoco.MjModel.from_xml_string(xml)
    return index_team(model, xml)
