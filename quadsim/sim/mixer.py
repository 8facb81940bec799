"""The airframe's mixer: the matrix ``G`` of eq. (4) for any four-rotor layout, read from its MJCF.

Per unit of command, rotor ``k``'s site actuator applies the body-frame wrench that
:func:`quadsim.sim.plants.rotor_forces.rotor_wrench_map` gives (MuJoCo's site transmission):
the force ``f_k = g_k R_k gear_k[:3]`` and the torque ``τ_k = g_k R_k gear_k[3:] + r_k × f_k``
about the centre of mass, ``r_k`` the site about it, ``g_k`` the actuator's gain, ``R_k`` the
site's frame.  The mixer is that wrench made dimensionless as the paper's ``G_m`` is:

    [τ_x, τ_y, τ_z, f_z]ᵀ = diag(k l, k l, l_τ, k) · G · command

with ``k`` the thrust per unit command (``g |gear[:3]|``, the same on every rotor), ``l`` the
**arm**: the distance of the rotor axes from the centre of mass in the body xy plane (their
common value, or their mean for unequal arms), and ``l_τ`` the drag torque per unit command
(``g |gear[5]|``, likewise).  A rotor at ``(x, y)`` pushing along body +z with drag torque
``d`` (the gear's sign) has the column ``(y / l, −x / l, d / l_τ, 1)``:

* the "+" layout of docs/decisions.md E1 (rotors on −x, +y, +x, −y; drag +, −, +, −) gives the
  paper's ``G_m`` exactly (``tests/test_mixer.py``);
* an X layout (arms at ±45° from the nose, models/f450) gives ±1/√2 in the roll and pitch rows:
  the same arm, a lever of ``l / √2`` about each axis.

``b_τ = J⁻¹ diag(k l, k l, l_τ)`` of eq. (6) is then the gain on the virtual inputs ``u_τ = G ω̄²``
whatever the layout.  The thrust must be along body +z (eq. (5) puts it there) and ``G`` must be
invertible (four independent inputs).
"""

from __future__ import annotations

from typing import NamedTuple

import mujoco
import numpy as np

from quadsim.sim.plants.rotor_forces import rotor_arms, rotor_wrench_map

#: largest ``|f_xy| / |f|`` of a rotor's thrust accepted as "along body z"
THRUST_AXIS_TOL = 1e-9
#: largest condition number of ``G`` accepted
MAX_CONDITION = 1e8


class RotorLayout(NamedTuple):
    """The rotors of one airframe as the mixer sees them (rotor order 1..4).

    Attributes
    ----------
    positions : (4, 3) rotor sites about the centre of mass, body axes [m]
    wrench : (4, 6) force [:3] [N] and torque about the centre of mass [3:] [N m], body axes,
        per unit of command
    drag_torque : (4,) the yaw drag torque per unit of command, signed [N m]
    thrust_coeff : k [N per unit of command]
    arm : l [m]
    yaw_coeff : l_τ [N m per unit of command]
    mixer : (4, 4) G, rows roll, pitch, yaw, collective
    """

    positions: np.ndarray
    wrench: np.ndarray
    drag_torque: np.ndarray
    thrust_coeff: float
    arm: float
    yaw_coeff: float
    mixer: np.ndarray


def _common(values: np.ndarray) -> float:
    """The value every entry has (exactly), or the mean of unequal ones."""
    return float(values[0]) if np.all(values == values[0]) else float(np.mean(values))


def rotor_layout(model: mujoco.MjModel, actuator_ids, where: str = "airframe") -> RotorLayout:
    """The :class:`RotorLayout` (and mixer ``G``) of the four site actuators ``actuator_ids`` of one body.

    Parameters
    ----------
    model : a compiled model
    actuator_ids : (4,) the rotor actuators, rotor order 1..4
    where : the airframe's name for the error messages

    Raises
    ------
    ValueError
        If an actuator is not on a site, the thrusts differ or are not along body +z, the drag
        torques differ in size, or ``G`` is singular (the rotors cannot give roll, pitch, yaw and
        collective independently).
    """
    ids = np.asarray(actuator_ids, dtype=int).reshape(4)
    if np.any(model.actuator_trntype[ids] != mujoco.mjtTrn.mjTRN_SITE):
        raise ValueError(f"{where}: every rotor actuator must act on a site")
    sites = model.actuator_trnid[ids, 0][None, :]
    gain = model.actuator_gainprm[ids, 0]
    gear = model.actuator_gear[ids][None]
    _, arm_vectors = rotor_arms(model, sites)
    _, wrench = rotor_wrench_map(model, sites, gear)
    positions, wrench = arm_vectors[0], wrench[0] * gain[:, None]
    thrust = np.linalg.norm(wrench[:, :3], axis=1)
    if not np.all(thrust > 0) or np.any(np.linalg.norm(wrench[:, :2], axis=1) > THRUST_AXIS_TOL * thrust) or np.any(wrench[:, 2] <= 0):
        raise ValueError(f"{where}: every rotor must push along body +z (eq. (5)), got forces {wrench[:, :3].tolist()}")
    if not np.allclose(thrust, thrust[0], rtol=1e-9):
        raise ValueError(f"{where}: rotors with different thrust gains {thrust.tolist()}")
    # the drag torque is the torque less the moment of the force (zero for a thrust along z)
    drag = wrench[:, 5] - (positions[:, 0] * wrench[:, 1] - positions[:, 1] * wrench[:, 0])
    if not np.allclose(np.abs(drag), np.abs(drag[0]), rtol=1e-9) or drag[0] == 0:
        raise ValueError(f"{where}: the rotors' drag torques must be equal in size and not zero, got {drag.tolist()}")
    k, l_tau = _common(thrust), _common(np.abs(drag))
    arm = _common(np.hypot(positions[:, 0], positions[:, 1]))
    physical = np.stack([wrench[:, 3], wrench[:, 4], wrench[:, 5], wrench[:, 2]])  # (4 outputs, 4 rotors)
    G = physical / np.array([k * arm, k * arm, l_tau, k])[:, None] + 0.0  # + 0.0: no negative zeros
    if not np.isfinite(np.linalg.cond(G)) or np.linalg.cond(G) > MAX_CONDITION:
        raise ValueError(f"{where}: the rotor layout cannot give roll, pitch, yaw and collective independently (G = {G.tolist()})")
    return RotorLayout(positions.copy(), wrench, drag, k, arm, l_tau, G)
