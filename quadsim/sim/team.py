"""Compose a team: one airframe attached N times under ``quad{i}/`` prefixes (dm_control mjcf).

Each airframe is attached to a frame in the arena and the *frame* gets the free joint
(a free joint must sit at the top level).  The airframe file's own free joint, which
lets it fly alone in ``python -m mujoco.viewer``, is removed before attaching.  Every
index the simulation needs is looked up by name here, once.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from dm_control import mjcf  # noqa: E402

from quadsim import resources  # noqa: E402
from quadsim.sim import names  # noqa: E402


@dataclass
class Team:
    """A compiled team model and the index arrays into it.

    Attributes
    ----------
    model : the compiled ``MjModel``
    xml : the composed MJCF text (written to ``team.xml`` by a run)
    n_quads : N
    body_ids : (N,) id of each airframe's free body (the attachment frame)
    qpos_adr : (N,) start of each free joint in ``qpos`` (7 numbers: pos, quat wxyz)
    qvel_adr : (N,) start of each free joint in ``qvel`` (6 numbers: world lin. vel., body ang. vel.)
    actuator_ids : (N, 4) thrust actuators, rotor order 1..4
    rotor_geom_ids : (N, 4) visual rotor discs (rendering colours them)
    """

    model: mujoco.MjModel
    xml: str
    n_quads: int
    body_ids: np.ndarray
    qpos_adr: np.ndarray
    qvel_adr: np.ndarray
    actuator_ids: np.ndarray
    rotor_geom_ids: np.ndarray

    @property
    def qpos_index(self) -> np.ndarray:
        """(N, 7) indices of each quadrotor's free-joint coordinates in ``qpos``."""
        return self.qpos_adr[:, None] + np.arange(7)

    @property
    def qvel_index(self) -> np.ndarray:
        """(N, 6) indices of each quadrotor's free-joint velocities in ``qvel``."""
        return self.qvel_adr[:, None] + np.arange(6)


def compose_team_mjcf(
    airframe_path: str | Path,
    n_quads: int,
    timestep: float = 0.001,
    contacts: bool = False,
    integrator: str = "Euler",
) -> mjcf.RootElement:
    """The arena with ``n_quads`` copies of the airframe under ``quad{i}/``."""
    if n_quads < 1:
        raise ValueError("a team needs at least one quadrotor")
    arena = mjcf.from_path(str(resources.arena_path()))
    arena.model = "team"
    arena.option.timestep = timestep
    arena.option.integrator = integrator
    arena.option.flag.contact = "enable" if contacts else "disable"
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


def index_team(model: mujoco.MjModel, xml: str) -> Team:
    """Look up every index a team simulation needs, by name."""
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
    act = np.array(
        [[model.actuator(names.quad_prefix(i) + names.thrust_actuator(k)).id for k in range(4)] for i in range(n)]
    )
    geoms = np.array(
        [[model.geom(names.quad_prefix(i) + names.rotor_geom(k)).id for k in range(4)] for i in range(n)]
    )
    return Team(
        model=model,
        xml=xml,
        n_quads=n,
        body_ids=body_ids,
        qpos_adr=model.jnt_qposadr[jnt].astype(int),
        qvel_adr=model.jnt_dofadr[jnt].astype(int),
        actuator_ids=act,
        rotor_geom_ids=geoms,
    )


def build_team(
    airframe_path: str | Path,
    n_quads: int,
    timestep: float = 0.001,
    contacts: bool = False,
    integrator: str = "Euler",
) -> Team:
    """Compose, compile and index a team of ``n_quads`` copies of one airframe."""
    root = compose_team_mjcf(airframe_path, n_quads, timestep, contacts, integrator)
    xml = root.to_xml_string()
    model = mujoco.MjModel.from_xml_string(xml, root.get_assets())
    return index_team(model, xml)


def load_team_xml(path: str | Path) -> Team:
    """A team from a ``team.xml`` a run wrote (self-contained MJCF)."""
    path = Path(path)
    xml = path.read_text()
    model = mujoco.MjModel.from_xml_string(xml)
    return index_team(model, xml)
