"""Rotor thrust and drag torque as ``xfrc_applied``: what the site actuators would apply, without them.

A rotor actuator (``<motor>``/``<general>`` on a site, ``ctrl`` = ω² or thrust) applies the
actuator force ``f = gain · clip(ctrl, ctrlrange)`` along its gear: the force ``f R_s g[:3]``
at the site and the torque ``f R_s g[3:]`` (the yaw drag torque), ``R_s`` the site's frame
(MuJoCo's site transmission).  MuJoCo turns that into generalised forces through a Jacobian
over all degrees of freedom per actuator, so a team of N costs ~N² per step
(docs/mujoco-notes.md).  Here the same wrench is written into ``xfrc_applied`` of the body
that carries the sites, which MuJoCo applies at the body's centre of mass in the world
frame: the force is unchanged and the torque gains the moment ``(p_s − c) × F`` of the
off-centre force.  Per quadrotor and rotor that is a constant body-frame wrench per unit of
actuator force (:func:`rotor_wrench_map`), so each physics step only rotates one summed
wrench per quadrotor by the body's current orientation (two small compiled kernels, numba).
The result equals the actuator path up to rounding (``tests/test_rotor_forces.py``).

Everything is read from compiled models once, when the plant is built; nothing is looked up
by name per step.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from quadsim.controllers.jit import compiled

#: MuJoCo's bound beyond which a control is "bad" (``mju_isBad``: NaN or |x| > mjMAXVAL).
MAXVAL = float(mujoco.mjMAXVAL)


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
def _body_wrench_into(out, ctrl, params, wrench):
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
def _world_wrench_into(xfrc, xmat, bodies, body_wrench, extra):
    """``xfrc[b] = [R f; R τ] + extra`` for each body ``b = bodies[i]``, ``R = xmat[b]`` (row-major 3×3).

    ``xfrc`` (nbody, 6) and ``xmat`` (nbody, 9) are MuJoCo's arrays; ``body_wrench`` and
    ``extra`` (a world-frame wrench, zeros for none) are (N, 6).
    """
    for i in range(bodies.shape[0]):
        b = bodies[i]
        for r in range(3):
            r0, r1, r2 = xmat[b, 3 * r], xmat[b, 3 * r + 1], xmat[b, 3 * r + 2]
            xfrc[b, r] = r0 * body_wrench[i, 0] + r1 * body_wrench[i, 1] + r2 * body_wrench[i, 2] + extra[i, r]
            xfrc[b, 3 + r] = r0 * body_wrench[i, 3] + r1 * body_wrench[i, 4] + r2 * body_wrench[i, 5] + extra[i, 3 + r]


class RotorForces:
    """Rotor actuators applied as ``data.xfrc_applied`` of each quadrotor's rotor body.

    Per control command, :meth:`command` does what MuJoCo's actuation does with ``ctrl``
    (clip to ``ctrlrange``; zero every control if any is NaN or beyond ``mjMAXVAL``, the
    ``mjWARN_BADCTRL`` case; force ``gain · ctrl`` with the gain scaled by the fault's
    effectiveness; clip to ``forcerange``) and sums the four rotors into one body-frame wrench
    per quadrotor.  Per physics step, after ``mj_step1`` has computed the kinematics,
    :meth:`apply` rotates it into the world frame with the bodies' current orientations and
    writes it, plus any extra world-frame wrench (drag), into ``xfrc_applied``; ``mj_step2``
    then applies it.  Both are one compiled call over the whole team.

    Parameters
    ----------
    actuators : the rotor actuators being replaced, ``(N, 4, …)``
    bodies : (N,) the body carrying each quadrotor's rotor sites
    wrench : (N, 4, 6) from :func:`rotor_wrench_map`
    data : the ``MjData`` written to
    """

    def __init__(self, actuators: RotorActuators, bodies: np.ndarray, wrench: np.ndarray, data: mujoco.MjData):
        self.actuators = actuators
        self.bodies = np.ascontiguousarray(bodies, dtype=np.int64)
        self.n_quads = n = self.bodies.size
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
        self._data = data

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
        bad = _body_wrench_into(self._body_wrench, ctrl, self._params, self._wrench)
        if bad >= 0 and self.bad_ctrl is None:
            self.bad_ctrl = int(bad)

    def apply(self, extra: tuple[np.ndarray, np.ndarray] | None = None) -> None:
        """Write the commanded wrench, in the world frame, into ``xfrc_applied`` (after ``mj_step1``).

        ``extra`` is a world-frame ``(force, torque)`` pair, each ``(N, 3)``, about the same
        bodies' centres of mass, added to it.
        """
        if extra is None:
            plus = self._no_extra
        else:
            plus = self._extra
            plus[:, :3], plus[:, 3:] = extra
        _world_wrench_into(self._data.xfrc_applied, self._data.xmat, self.bodies, self._body_wrench, plus)
