"""Physical parameters of an airframe, read once from its MJCF file.

These numbers belong to the *simulator side*: the paper plant is built from them, the
model-based baseline and the learning oracle use them.  The learner never sees them.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from quadsim.controllers.allocation import G_M  # noqa: F401  (eq. (4), re-exported for the plants)
from quadsim.sim import names


@dataclass(frozen=True)
class Airframe:
    """Rigid-body and rotor parameters of one quadrotor.

    Attributes
    ----------
    name : model name
    path : MJCF file it was read from
    mass : m [kg]
    inertia : principal moments (I_xx, I_yy, I_zz) [kg m²], the paper's J_Θ diagonal
    thrust_coeff : k_w [N per unit ω²]
    arm : k_t, distance from the centre to each rotor [m]
    yaw_coeff : l_τ [N m per unit ω²] (drag torque)
    gravity : g [m/s²]
    rotor_limit : largest ω² a rotor accepts, or None for no saturation
    rotor_min : smallest ω² a rotor accepts (the lower end of ``ctrlrange``), or None
    rotor_z : height of the rotors' sites above the body's origin [m]
    """

    name: str
    path: Path
    mass: float
    inertia: tuple[float, float, float]
    thrust_coeff: float
    arm: float
    yaw_coeff: float
    gravity: float
    rotor_limit: float | None
    rotor_min: float | None = None
    rotor_z: float = 0.0

    @property
    def rotor_range(self) -> tuple[float, float] | None:
        """``(low, high)`` every rotor command is clipped to, or None for an unlimited actuator."""
        if self.rotor_limit is None:
            return None
        return (0.0 if self.rotor_min is None else self.rotor_min), self.rotor_limit

    @property
    def command_range(self) -> tuple[float, float]:
        """``(low, high)`` a rotor command ω² can mean: :attr:`rotor_range`, or ``(0, ∞)`` for an unlimited
        actuator (ω² is a square: a rotor cannot push).  What the controller, a plug-in and the
        feasibility check work within."""
        bounds = self.rotor_range
        return (0.0, float("inf")) if bounds is None else (float(bounds[0]), float(bounds[1]))

    @property
    def clip_range(self) -> tuple[float, float]:
        """``(low, high)`` the plants clip every rotor command to: :attr:`rotor_range`, or ``(−∞, ∞)`` for an
        unlimited actuator, which applies what it is given.  What the learning flights record as applied
        and what the metrics count as clipped."""
        bounds = self.rotor_range
        return (-float("inf"), float("inf")) if bounds is None else (float(bounds[0]), float(bounds[1]))

    @property
    def b_p(self) -> float:
        """Position input gain b_p = k_w / m of eq. (6)."""
        return self.thrust_coeff / self.mass

    @property
    def b_tau(self) -> np.ndarray:
        """Attitude input gains b_τ = J⁻¹ diag(k_t k_w, k_t k_w, l_τ) of eq. (6), shape (3,)."""
        I = np.asarray(self.inertia)
        return np.array([self.arm * self.thrust_coeff, self.arm * self.thrust_coeff, self.yaw_coeff]) / I

    @property
    def hover_command(self) -> float:
        """Σ ω² that holds hover, m g / k_w."""
        return self.mass * self.gravity / self.thrust_coeff

    @classmethod
    def from_mjcf(cls, path: str | Path) -> "Airframe":
        """Read an airframe file (the quadrotor alone, body ``quad``, actuators ``thrust1..4``).

        Raises
        ------
        ValueError
            If the rotor layout is not the one of docs/decisions.md E1 or the rotors differ.
        """
        path = Path(path)
        model = mujoco.MjModel.from_xml_path(str(path))
        body = model.body(names.AIRFRAME_BODY)
        mass = float(model.body_subtreemass[body.id])
        inertia = tuple(float(x) for x in model.body_inertia[body.id])
        ids = [model.actuator(names.thrust_actuator(k)).id for k in range(4)]
        gains = model.actuator_gainprm[ids, 0]
        gears = model.actuator_gear[ids]
        if not np.allclose(gains, gains[0]):
            raise ValueError(f"{path}: rotors with different thrust gains {gains}")
        sites = np.array([model.site_pos[model.site(names.rotor_site(k)).id] for k in range(4)])
        expected_dirs = np.array([[-1, 0], [0, 1], [1, 0], [0, -1]], dtype=float)
        arms = np.linalg.norm(sites[:, :2], axis=1)
        if not np.allclose(sites[:, :2] / arms[:, None], expected_dirs, atol=1e-9) or not np.allclose(arms, arms[0]):
            raise ValueError(f"{path}: rotor sites are not in the layout of docs/decisions.md E1: {sites[:, :2]}")
        yaw = gears[:, 5] * gains
        if not (np.allclose(yaw, yaw[0] * np.array([1, -1, 1, -1])) and yaw[0] > 0):
            raise ValueError(f"{path}: yaw gears must be +c, -c, +c, -c with c > 0, got {gears[:, 5]}")
        limited = bool(model.actuator_ctrllimited[ids[0]])
        return cls(
            name=model.names[: model.names.index(b"\0")].decode() if model.nnames else path.stem,
            path=path,
            mass=mass,
            inertia=inertia,
            thrust_coeff=float(gains[0]),
            arm=float(arms[0]),
            yaw_coeff=float(yaw[0]),
            gravity=float(-model.opt.gravity[2]),
            rotor_limit=float(model.actuator_ctrlrange[ids[0], 1]) if limited else None,
            rotor_min=float(model.actuator_ctrlrange[ids[0], 0]) if limited else None,
            rotor_z=float(sites[0, 2]),
        )
