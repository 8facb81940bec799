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
from quadsim.sim.mixer import rotor_layout


@dataclass(frozen=True)
class Airframe:
    """Rigid-body and rotor parameters of one quadrotor.

    Attributes
    ----------
    name : model name
    path : MJCF file it was read from
    mass : m [kg]
    inertia : the moments (I_xx, I_yy, I_zz) about the body axes [kg m²], the paper's J_Θ diagonal
        (the diagonal of :attr:`inertia_tensor`; the paper's model leaves the products out)
    thrust_coeff : k_w [N per unit ω²]
    arm : k_t, distance from the centre of mass to the rotor axes [m] (:mod:`quadsim.sim.mixer`)
    yaw_coeff : l_τ [N m per unit ω²] (drag torque)
    gravity : g [m/s²]
    rotor_limit : largest ω² a rotor accepts, or None for no saturation
    mixer_rows : the rows of the mixer ``G`` of eq. (4) (:attr:`mixer`)
    rotor_positions : the four rotor sites about the centre of mass, body axes [m]
    inertia_rows : the rows of :attr:`inertia_tensor`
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
    mixer_rows: tuple[tuple[float, ...], ...]
    rotor_positions: tuple[tuple[float, ...], ...]
    inertia_rows: tuple[tuple[float, ...], ...]
    rotor_min: float | None = None
    rotor_z: float = 0.0

    @property
    def mixer(self) -> np.ndarray:
        """The mixer ``G`` (4, 4) of eq. (4), rows roll, pitch, yaw, collective: the paper's ``G_M`` for the
        "+" layout of docs/decisions.md E1, the X frame's for models/f450 (:mod:`quadsim.sim.mixer`)."""
        return np.array(self.mixer_rows, dtype=float)

    @property
    def inertia_tensor(self) -> np.ndarray:
        """The inertia tensor about the centre of mass in the body axes (3, 3) [kg m²], products included."""
        return np.array(self.inertia_rows, dtype=float)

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
        """Attitude input gains b_τ = J⁻¹ diag(k_t k_w, k_t k_w, l_τ) of eq. (6), shape (3,): the gains on the
        virtual inputs ``u_τ = G ω̄²`` of :attr:`mixer`, whatever the layout."""
        I = np.asarray(self.inertia)
        return np.array([self.arm * self.thrust_coeff, self.arm * self.thrust_coeff, self.yaw_coeff]) / I

    @property
    def hover_command(self) -> float:
        """Σ ω² that holds hover, m g / k_w."""
        return self.mass * self.gravity / self.thrust_coeff

    @classmethod
    def from_mjcf(cls, path: str | Path) -> "Airframe":
        """Read an airframe file (the quadrotor alone, body ``quad``, actuators ``thrust1..4``).

        Any four-rotor layout whose thrusts are along body z: the mixer comes from the rotor sites
        and the gears (:func:`quadsim.sim.mixer.rotor_layout`).

        Raises
        ------
        ValueError
            If the rotors differ in thrust or drag torque, do not push along body z, or cannot give
            the four inputs independently.
        """
        path = Path(path)
        model = mujoco.MjModel.from_xml_path(str(path))
        body = model.body(names.AIRFRAME_BODY)
        mass = float(model.body_subtreemass[body.id])
        ids = [model.actuator(names.thrust_actuator(k)).id for k in range(4)]
        layout = rotor_layout(model, ids, str(path))
        # MuJoCo keeps the principal moments and axes (it diagonalises a full inertia): back to the body axes
        axes = np.zeros(9)
        mujoco.mju_quat2Mat(axes, model.body_iquat[body.id])
        axes = axes.reshape(3, 3)
        tensor = axes @ np.diag(model.body_inertia[body.id]) @ axes.T
        sites = np.array([model.site_pos[model.site(names.rotor_site(k)).id] for k in range(4)])
        limited = bool(model.actuator_ctrllimited[ids[0]])
        return cls(
            name=model.names[: model.names.index(b"\0")].decode() if model.nnames else path.stem,
            path=path,
            mass=mass,
            inertia=tuple(float(x) for x in np.diag(tensor)),
            thrust_coeff=layout.thrust_coeff,
            arm=layout.arm,
            yaw_coeff=layout.yaw_coeff,
            gravity=float(-model.opt.gravity[2]),
            rotor_limit=float(model.actuator_ctrlrange[ids[0], 1]) if limited else None,
            mixer_rows=_rows(layout.mixer),
            rotor_positions=_rows(layout.positions),
            inertia_rows=_rows(tensor),
            rotor_min=float(model.actuator_ctrlrange[ids[0], 0]) if limited else None,
            rotor_z=float(sites[0, 2]),
        )


def _rows(a: np.ndarray) -> tuple[tuple[float, ...], ...]:
    return tuple(tuple(float(x) for x in row) for row in np.asarray(a, dtype=float))
