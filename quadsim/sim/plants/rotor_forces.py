"""Rotor thrust and drag torque as generalised forces: what the site actuators would apply, without them.

A rotor actuator (``<motor>``/``<general>`` on a site, ``ctrl`` = ω² or thrust) applies the
actuator force ``f = gain · clip(ctrl, ctrlrange)`` along its gear: the force ``f R_s g[:3]``
at the site and the torque ``f R_s g[3:]`` (the yaw drag torque), ``R_s`` the site's frame
(MuJoCo's site transmission).  MuJoCo turns that into generalised forces through a Jacobian
over all degrees of freedom per actuator, so a team of N costs ~N² per step
(docs/mujoco-notes.md); so would ``xfrc_applied``, through ``mj_applyFT`` per body.  Per
quadrotor and rotor the actuator's effect is a constant body-frame wrench per unit of
actuator force about the body's centre of mass (:func:`rotor_wrench_map`: the force, and the
torque plus the moment ``(p_s − c) × F`` of the off-centre force).  Each physics step turns
one summed wrench per quadrotor into the generalised forces of its free joint, with the
orientation in ``qpos``, and writes them into ``qfrc_applied`` (two small compiled kernels,
numba).  The result equals the actuator path up to rounding (``tests/test_rotor_forces.py``).

Everything is read from compiled models once, when the plant is built; nothing is looked up
by name per step.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import mujoco
import numpy as np

from quadsim.controllers.jit import compiled

#: MuJoCo's bound beyond which a control is "bad" (``mju_isBad``: NaN or |x| > mjMAXVAL).
MAXVAL = float(mujoco.mjMAXVAL)
#: ``mju_normalize4``'s threshold
MINVAL = float(mujoco.mjMINVAL)


@dataclass(frozen=True)
class RotorActuators:
    """The parameters of each rotor actuator, as compiled: ``(N, 4, …)``, rotor order 1..4.

    Attributes
    ----------
    gear : (N, 4, 6) the actuator's gear: force direction [:3] and torque [3:] in the site frame
    gain : (N, 4) ``gainprm[0]``, actuator force per unit of ``ctrl``
    ctrlrange : (N, 4, 2) the control range
    ctrllimited : (N, 4) whether ``ctrl`` is clipped to it
    forcerange : (N, 4, 2) the actuator force range
    forcelimited : (N, 4) whether the force is clipped to it
    """

    gear: np.ndarray
    gain: np.ndarray
    ctrlrange: np.ndarray
    ctrllimited: np.ndarray
    forcerange: np.ndarray
    forcelimited: np.ndarray

    @classmethod
    def from_model(cls, model: mujoco.MjModel, actuator_ids: np.ndarray, check: bool = False) -> RotorActuators:
        """Read the actuators ``actuator_ids`` (N, 4) of a compiled model.

        Raises
        ------
        ValueError
            With ``check``, for an actuator :class:`RotorForces` cannot reproduce: not a site
            transmission (or one with a ``refsite``), activation dynamics, a gain that is not
            fixed, a bias, a plugin, a delay, or an armature or damping of its own.
        """
        ids = np.asarray(actuator_ids)
        flat = ids.ravel()
        if check:
            _check_reproducible(model, flat)
        shape = ids.shape
        return cls(
            gear=model.actuator_gear[flat].reshape(*shape, 6).copy(),
            gain=model.actuator_gainprm[flat, 0].reshape(shape).copy(),
            ctrlrange=model.actuator_ctrlrange[flat].reshape(*shape, 2).copy(),
            ctrllimited=model.actuator_ctrllimited[flat].reshape(shape).astype(bool),
            forcerange=model.actuator_forcerange[flat].reshape(*shape, 2).copy(),
            forcelimited=model.actuator_forcelimited[flat].reshape(shape).astype(bool),
        )

    def tiled(self, n_quads: int) -> RotorActuators:
        """Quadrotor 1's actuators for each of ``n_quads`` copies of its airframe."""
        return RotorActuators(*(np.repeat(getattr(self, f)[:1], n_quads, axis=0) for f in self.__dataclass_fields__))


def _check_reproducible(model: mujoco.MjModel, flat: np.ndarray) -> None:
    """Raise unless every actuator in ``flat`` is one :class:`RotorForces` reproduces."""
    needs = {
        "a site transmission": model.actuator_trntype[flat] == mujoco.mjtTrn.mjTRN_SITE,
        "no refsite": model.actuator_trnid[flat, 1] < 0,
        "no activation dynamics": model.actuator_dyntype[flat] == mujoco.mjtDyn.mjDYN_NONE,
        "a fixed gain": model.actuator_gaintype[flat] == mujoco.mjtGain.mjGAIN_FIXED,
        "no bias": (model.actuator_biastype[flat] == mujoco.mjtBias.mjBIAS_NONE) | ~model.actuator_biasprm[flat].any(axis=1),
        "no plugin": model.actuator_plugin[flat] < 0,
    }
    # what newer MuJoCo versions add to an actuator (a delay, its own armature and damping) must be off
    for extra in ("actuator_delay", "actuator_armature", "actuator_damping", "actuator_dampingpoly"):
        if hasattr(model, extra):
            needs[f"no {extra.removeprefix('actuator_')}"] = ~np.asarray(getattr(model, extra))[flat].reshape(flat.size, -1).any(axis=1)
    for what, ok in needs.items():
        if not ok.all():
            bad = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, int(flat[np.argmin(ok)]))
            raise ValueError(f"actuator {bad!r}: rotor forces need {what}")


def _quat_to_mat(q: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(…, 3, 3)`` of unit quaternions ``(…, 4)`` ``[w, x, y, z]`` (as ``mju_quat2Mat``)."""
    w, x, y, z = np.moveaxis(np.asarray(q, dtype=float), -1, 0)
    return np.stack(
        [
            np.stack([w * w + x * x - y * y - z * z, 2 * (x * y - w * z), 2 * (x * z + w * y)], axis=-1),
            np.stack([2 * (x * y + w * z), w * w - x * x + y * y - z * z, 2 * (y * z - w * x)], axis=-1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), w * w - x * x - y * y + z * z], axis=-1),
        ],
        axis=-2,
    )


def rotor_arms(model: mujoco.MjModel, site_ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The body that carries each quadrotor's rotor sites ``(N,)``, and the sites about its centre
    of mass in its frame ``(N, 4, 3)``."""
    site_ids = np.asarray(site_ids)
    body_of = model.site_bodyid[site_ids]
    if (body_of != body_of[:, :1]).any():
        raise ValueError("rotor forces need each quadrotor's four rotor sites on one body")
    bodies = body_of[:, 0]
    return bodies, model.site_pos[site_ids] - model.body_ipos[bodies][:, None, :]


def rotor_wrench_map(model: mujoco.MjModel, site_ids: np.ndarray, gear: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The body that carries each quadrotor's rotor sites and the wrench per unit actuator force.

    Parameters
    ----------
    model : a compiled model holding the rotor sites (with or without the actuators)
    site_ids : (N, 4) the rotor sites
    gear : (N, 4, 6) each rotor actuator's gear (site frame)

    Returns
    -------
    bodies : (N,) the body of each quadrotor's four rotor sites
    wrench : (N, 4, 6) force [:3] and torque about the body's centre of mass [3:], body frame,
        per unit of actuator force
    """
    site_ids = np.asarray(site_ids)
    bodies, arm = rotor_arms(model, site_ids)
    frame = _quat_to_mat(model.site_quat[site_ids])  # site → body frame, (N, 4, 3, 3)
    force = np.einsum("nkij,nkj->nki", frame, gear[..., :3])
    torque = np.einsum("nkij,nkj->nki", frame, gear[..., 3:]) + np.cross(arm, force)
    return bodies, np.concatenate([force, torque], axis=-1)


@compiled
def body_wrench_into(out, ctrl, params, wrench):
    """Sum the rotors into one body-frame wrench per quadrotor, as MuJoCo's actuation does with ``ctrl``.

    ``out`` (N, 6) force [:3] and torque [3:]; ``ctrl`` (N, 4); ``params`` (5, N, 4) the control's
    low and high limits, the gain, the force's low and high limits (±inf where unlimited);
    ``wrench`` (N, 4, 6).  Each control is clipped as ``mju_clip`` clips it (a NaN stays NaN); if
    any is then NaN or beyond mjMAXVAL every control counts as 0 (``mjWARN_BADCTRL``).  Returns
    the flat index of the first bad control, or -1.
    """
    lo, hi, gain, force_lo, force_hi = params[0], params[1], params[2], params[3], params[4]
    n = ctrl.shape[0]
    u = np.empty((n, 4))
    bad = -1
    for i in range(n):
        for k in range(4):
            x = ctrl[i, k]
            if x < lo[i, k]:
                x = lo[i, k]
            elif x > hi[i, k]:
                x = hi[i, k]
            if bad < 0 and not abs(x) <= MAXVAL:
                bad = 4 * i + k
            u[i, k] = x
    for i in range(n):
        for j in range(6):
            out[i, j] = 0.0
        if bad >= 0:
            continue
        for k in range(4):
            f = gain[i, k] * u[i, k]
            if f < force_lo[i, k]:
                f = force_lo[i, k]
            elif f > force_hi[i, k]:
                f = force_hi[i, k]
            for j in range(6):
                out[i, j] += f * wrench[i, k, j]
    return bad


@compiled
def generalized_forces_into(qfrc, qpos, qpos_adr, qvel_adr, com, body_wrench, extra):
    """The rotors' wrench as the generalised forces of each quadrotor's free joint.

    ``qfrc`` (nv,) is ``qfrc_applied`` and ``qpos`` MuJoCo's; ``qpos_adr``, ``qvel_adr`` (N,) the
    free joints' addresses; ``com`` (N, 3) each body's centre of mass in its frame
    (``body_ipos``); ``body_wrench`` (N, 6) body-frame force and torque about the centre of mass;
    ``extra`` (N, 6) a world-frame force and torque about the centre of mass (zeros for none).

    A free joint's first three dofs move the body's origin along the world axes and its last
    three turn it about its own axes, through its origin.  So a force ``F`` and torque ``T``
    (body frame, about the centre of mass ``c``) are ``R F`` on the first three and
    ``T + c × F`` on the last three, ``R`` the orientation in ``qpos``, normalised and turned
    into a matrix as ``mju_normalize4`` and ``mju_quat2Mat`` do.  That is what ``mj_applyFT``
    makes of ``xfrc_applied`` at the centre of mass, without its Jacobian over all nv degrees of
    freedom per body (``tests/test_rotor_forces.py`` compares the two).
    """
    for i in range(qpos_adr.shape[0]):
        a = qpos_adr[i] + 3
        w, x, y, z = qpos[a], qpos[a + 1], qpos[a + 2], qpos[a + 3]
        norm = np.sqrt(w * w + x * x + y * y + z * z)
        if norm < MINVAL:
            w, x, y, z = 1.0, 0.0, 0.0, 0.0
        elif abs(norm - 1.0) > MINVAL:
            inv = 1.0 / norm
            w, x, y, z = w * inv, x * inv, y * inv, z * inv
        r00 = w * w + x * x - y * y - z * z
        r11 = w * w - x * x + y * y - z * z
        r22 = w * w - x * x - y * y + z * z
        r01 = 2.0 * (x * y - w * z)
        r02 = 2.0 * (x * z + w * y)
        r10 = 2.0 * (x * y + w * z)
        r12 = 2.0 * (y * z - w * x)
        r20 = 2.0 * (x * z - w * y)
        r21 = 2.0 * (y * z + w * x)
        b0, b1, b2 = body_wrench[i, 0], body_wrench[i, 1], body_wrench[i, 2]
        e0, e1, e2 = extra[i, 0], extra[i, 1], extra[i, 2]
        v = qvel_adr[i]
        qfrc[v] = r00 * b0 + r01 * b1 + r02 * b2 + e0
        qfrc[v + 1] = r10 * b0 + r11 * b1 + r12 * b2 + e1
        qfrc[v + 2] = r20 * b0 + r21 * b1 + r22 * b2 + e2
        # the whole force and the extra torque in the body frame (Rᵀ of the world-frame extra)
        f0 = b0 + r00 * e0 + r10 * e1 + r20 * e2
        f1 = b1 + r01 * e0 + r11 * e1 + r21 * e2
        f2 = b2 + r02 * e0 + r12 * e1 + r22 * e2
        e3, e4, e5 = extra[i, 3], extra[i, 4], extra[i, 5]
        t0 = body_wrench[i, 3] + r00 * e3 + r10 * e4 + r20 * e5
        t1 = body_wrench[i, 4] + r01 * e3 + r11 * e4 + r21 * e5
        t2 = body_wrench[i, 5] + r02 * e3 + r12 * e4 + r22 * e5
        c0, c1, c2 = com[i, 0], com[i, 1], com[i, 2]
        qfrc[v + 3] = t0 + c1 * f2 - c2 * f1
        qfrc[v + 4] = t1 + c2 * f0 - c0 * f2
        qfrc[v + 5] = t2 + c0 * f1 - c1 * f0


class RotorForceBuffers(NamedTuple):
    """What a compiled loop needs to apply the rotor forces (:meth:`RotorForces.compiled_inputs`):
    :func:`body_wrench_into`'s ``out`` (``body_wrench``), ``params`` and ``wrench``, and
    :func:`generalized_forces_into`'s ``qfrc`` (MuJoCo's ``qfrc_applied``), ``com`` and ``extra``
    (``no_extra``, zeros)."""

    body_wrench: np.ndarray
    params: np.ndarray
    wrench: np.ndarray
    qfrc: np.ndarray
    com: np.ndarray
    no_extra: np.ndarray

    @classmethod
    def empty(cls) -> RotorForceBuffers:
        """Stand-ins of the same types, for a plant without rotor forces (never read)."""
        return cls(np.zeros((0, 6)), np.zeros((5, 0, 4)), np.zeros((0, 4, 6)), np.zeros(0), np.zeros((0, 3)), np.zeros((0, 6)))


class RotorForces:
    """Rotor actuators applied as the generalised forces ``qfrc_applied`` of each quadrotor's free joint.

    Per control command, :meth:`command` does what MuJoCo's actuation does with ``ctrl``
    (clip to ``ctrlrange``; zero every control if any is NaN or beyond ``mjMAXVAL``, the
    ``mjWARN_BADCTRL`` case; force ``gain · ctrl`` with the gain scaled by the fault's
    effectiveness; clip to ``forcerange``) and sums the four rotors into one body-frame wrench
    per quadrotor.  Per physics step, before ``mj_step``, :meth:`apply` turns it, with the
    orientation in ``qpos`` and any extra world-frame wrench (drag), into the free joints'
    generalised forces in ``qfrc_applied`` (:func:`generalized_forces_into`).  Both are one
    compiled call over the whole team.

    Parameters
    ----------
    actuators : the rotor actuators being replaced, ``(N, 4, …)``
    bodies : (N,) the body carrying each quadrotor's rotor sites: the body of its free joint
    wrench : (N, 4, 6) from :func:`rotor_wrench_map`
    model, data : the compiled team and the ``MjData`` written to

    Raises
    ------
    ValueError
        if a rotor body does not carry its quadrotor's free joint (its rotors would then move
        other degrees of freedom than the free joint's: fly such an airframe with its actuators).
    """

    def __init__(self, actuators: RotorActuators, bodies: np.ndarray, wrench: np.ndarray, model: mujoco.MjModel, data: mujoco.MjData):
        self.actuators = actuators
        self.bodies = np.ascontiguousarray(bodies, dtype=np.int64)
        self.n_quads = n = self.bodies.size
        joints = model.body_jntadr[self.bodies]
        free = (joints >= 0) & (model.body_jntnum[self.bodies] == 1)
        free &= model.jnt_type[np.maximum(joints, 0)] == mujoco.mjtJoint.mjJNT_FREE
        if not free.all():
            name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, int(self.bodies[np.argmin(free)]))
            raise ValueError(f"body {name!r}: rotor forces need the rotor sites on the body of the free joint (or fused to it)")
        self._qpos_adr = np.ascontiguousarray(model.jnt_qposadr[joints], dtype=np.int64)
        self._qvel_adr = np.ascontiguousarray(model.jnt_dofadr[joints], dtype=np.int64)
        self._com = np.ascontiguousarray(model.body_ipos[self.bodies], dtype=float)
        self._wrench = np.ascontiguousarray(wrench, dtype=float)
        a = actuators
        self._params = np.stack(  # the kernel's (5, N, 4): ctrl low, high, gain, force low, high
            [
                np.where(a.ctrllimited, a.ctrlrange[..., 0], -np.inf),
                np.where(a.ctrllimited, a.ctrlrange[..., 1], np.inf),
                a.gain,
                np.where(a.forcelimited, a.forcerange[..., 0], -np.inf),
                np.where(a.forcelimited, a.forcerange[..., 1], np.inf),
            ]
        ).astype(float)
        self._body_wrench = np.zeros((n, 6))
        self._no_extra = np.zeros((n, 6))
        self._extra = np.zeros((n, 6))
        self.bad_ctrl: int | None = None  # flat index (quad-major) of the first bad control, once seen
        self._qpos = data.qpos  # views of MjData's buffers, taken once
        self._qfrc = data.qfrc_applied

    def set_effectiveness(self, eff: np.ndarray) -> None:
        """Scale each rotor's gain by its effectiveness (N, 4), as a fault scales ``gainprm[0]``."""
        self._params[2] = self.actuators.gain * np.asarray(eff, dtype=float).reshape(self.actuators.gain.shape)

    def unlimit(self) -> None:
        """Stop clipping the controls to ``ctrlrange`` (``ctrllimited = 0``)."""
        self._params[0], self._params[1] = -np.inf, np.inf

    def reset(self) -> None:
        """Forget a bad control seen before (a plant reset)."""
        self.bad_ctrl = None

    def command(self, ctrl: np.ndarray) -> None:
        """Take the controls ``(N, 4)`` for the following physics steps."""
        ctrl = np.ascontiguousarray(ctrl, dtype=float).reshape(self.actuators.gain.shape)
        bad = body_wrench_into(self._body_wrench, ctrl, self._params, self._wrench)
        if bad >= 0 and self.bad_ctrl is None:
            self.bad_ctrl = int(bad)

    def apply(self, extra: tuple[np.ndarray, np.ndarray] | None = None) -> None:
        """Write the commanded wrench into ``qfrc_applied``, for the state in ``qpos`` (before ``mj_step``).

        ``extra`` is a world-frame ``(force, torque)`` pair, each ``(N, 3)``, about the same
        bodies' centres of mass, added to it.
        """
        if extra is None:
            plus = self._no_extra
        else:
            plus = self._extra
            plus[:, :3], plus[:, 3:] = extra
        generalized_forces_into(self._qfrc, self._qpos, self._qpos_adr, self._qvel_adr, self._com, self._body_wrench, plus)

    def compiled_inputs(self) -> RotorForceBuffers:
        """The buffers a compiled loop applies the forces with, each command and physics step, as
        :meth:`command` and :meth:`apply` (without an extra wrench) do."""
        return RotorForceBuffers(self._body_wrench, self._params, self._wrench, self._qfrc, self._com, self._no_extra)
