"""Bring your own controller: ``controller.name: "package.module:ClassName"`` (or an entry point).

Here: the context a plug-in is built from, finding its class, and the check of what any
controller returns; :mod:`quadsim.assembly.plugin_context` builds one for a run.

A plug-in is any class with the :class:`~quadsim.sim.controller.Controller` shape —
``reset()``, ``step(t, meas, leader_state) -> (N, 4)`` rotor commands, and optionally a
``signals`` dict — built as ``ClassName(context)`` from a :class:`ControllerContext`: what a
flight computer of the team knows before take-off.  During flight it sees only what a flight
computer sees: the team's measurements and the leader's state (to be used by the pinned
quadrotors only; see ``context.pin_gains``).  docs/controllers.md walks through an example.

Names are resolved in this order: a built-in controller; an entry point of the
``quadsim.controllers`` group; ``module:Class`` importable from ``sys.path`` (the working
folder included, so ``examples.pd_controller:PDFormation`` works from a checkout).
"""

from __future__ import annotations

import difflib
import importlib
import math
import os
import re
import sys
from dataclasses import dataclass, field
from importlib.metadata import entry_points
from typing import Any

import numpy as np

from quadsim.errors import ScenarioError
from quadsim.sim.airframe import Airframe

ENTRY_POINT_GROUP = "quadsim.controllers"
PLUGIN_PATTERN = re.compile(r"^[A-Za-z_][\w.]*:[A-Za-z_]\w*$")


#: The command units of the shipped airframes (their MJCF ``model`` names; models/*/README.md).
COMMAND_UNITS = {"paper_quad": "omega^2", "f450": "N"}


def _frozen(values) -> np.ndarray:
    arr = np.array(values, dtype=float)
    arr.flags.writeable = False
    return arr


@dataclass(frozen=True)
class AirframeParameters:
    """The nominal parameters a flight computer is configured with (PX4's airframe file), read from the MJCF.

    Built-in controllers are model-free and never read these, except the mixer, which a flight
    computer is configured with (eq. (4)); a plug-in may read them all.  The rotor layout is the
    airframe's own (body frame: x forward, y left, z up): the paper's "+" layout of
    docs/decisions.md E1 (rotor 1 on −x, 2 on +y, 3 on +x, 4 on −y), or the F450's X (PX4's quad X,
    models/f450/README.md).

    Attributes
    ----------
    name : the airframe's model name
    mass : m [kg]
    inertia : (3,) moments (I_xx, I_yy, I_zz) about the body axes [kg m²]
    inertia_tensor : (3, 3) the inertia tensor about the centre of mass, body axes, products included [kg m²]
    gravity : g [m/s²]
    arm : distance from the centre of mass to the rotor axes [m] (:mod:`quadsim.sim.mixer`)
    rotor_positions : (4, 3) rotor centres about the centre of mass, body frame [m]
    spin_directions : (4,) each rotor's spin about the body z axis, +1 counter-clockwise seen from
        above, −1 clockwise (its drag torque on the body is the opposite way)
    mixer : (4, 4) the layout's allocation matrix G of eq. (4), dimensionless: rows
        ``[u_φ, u_θ, u_ψ, u_z]`` = G · commands (the paper's G_M for the "+" layout; its
        normalisation in :mod:`quadsim.sim.mixer`)
    allocation : (4, 4) commands → ``[τ_x, τ_y, τ_z] [N m], thrust [N]`` in the body frame:
        ``diag(k l, k l, l_τ, k) · G`` with ``k`` = :attr:`thrust_coeff`, ``l`` = :attr:`arm`,
        ``l_τ`` = :attr:`drag_torque_coeff`
    thrust_coeff : a rotor's thrust per command unit [N / command unit]
    drag_torque_coeff : a rotor's drag torque on the body per command unit [N m / command unit]
    command_units : what one command unit is (:data:`COMMAND_UNITS`): ``"omega^2"`` (the squared rotor
        speed in the paper's units, k_w = 1 N per unit: the paper airframe), ``"N"`` (the rotor's thrust
        c_T ω²: the F450), ``"ctrl"`` for an airframe of your own (its actuator's ``ctrl``, thrust =
        :attr:`thrust_coeff` · ctrl)
    rotor_range : (low, high) of one rotor's command [command units]
    hover_command_per_rotor : the command of each rotor in hover, m g / (4 k) [command units]
    """

    name: str
    mass: float
    inertia: np.ndarray
    inertia_tensor: np.ndarray
    gravity: float
    arm: float
    rotor_positions: np.ndarray
    spin_directions: np.ndarray
    mixer: np.ndarray
    allocation: np.ndarray
    thrust_coeff: float
    drag_torque_coeff: float
    command_units: str
    rotor_range: tuple[float, float]
    hover_command_per_rotor: float


def airframe_parameters(airframe: Airframe) -> AirframeParameters:
    """The :class:`AirframeParameters` of an airframe read from its MJCF."""
    k, arm, G = airframe.thrust_coeff, airframe.arm, airframe.mixer
    return AirframeParameters(
        name=airframe.name,
        mass=float(airframe.mass),
        inertia=_frozen(airframe.inertia),
        inertia_tensor=_frozen(airframe.inertia_tensor),
        gravity=float(airframe.gravity),
        arm=float(arm),
        rotor_positions=_frozen(airframe.rotor_positions),
        spin_directions=_frozen(-np.sign(G[2])),  # a rotor's drag torque on the body is against its spin
        mixer=_frozen(G),
        allocation=_frozen(np.diag([k * arm, k * arm, airframe.yaw_coeff, k]) @ G),
        thrust_coeff=float(k),
        drag_torque_coeff=float(airframe.yaw_coeff),
        command_units=COMMAND_UNITS.get(airframe.name, "ctrl"),
        rotor_range=airframe.command_range,
        hover_command_per_rotor=float(airframe.hover_command) / 4.0,
    )


@dataclass(frozen=True)
class ControllerContext:
    """What a plug-in controller is built from (no plant state, no truth about faults).

    Attributes
    ----------
    n_quads : N
    attitude_period : the period of ``step`` [s]
    position_every : attitude steps per position-loop step (the scenario's rates)
    adjacency, pin_gains : the communication graph (who hears whom, who hears the leader)
    offsets : (N, 3) formation offsets δ_i [m]
    leader_dynamics : A_p0 (6, 6) of the leader (the observer (9) needs it)
    observer_gain : γ of the scenario's observer
    observer_initial_state : ``observer.initial_state`` of the scenario: ``"zero"`` (ς_i(0) = 0) or
        ``"own_offset"`` (ς_i(0) = δ̄_i = [δ_i; 0])
    hover_command : the sum over the four rotors of the hover command, m g / k [command units]
        (each rotor's is ``airframe.hover_command_per_rotor``, a quarter of it)
    rotor_range : (low, high) command range of each rotor [command units]
    params : ``controller.params`` of the scenario, as written
    airframe : the airframe's nominal parameters (:class:`AirframeParameters`)
    """

    n_quads: int
    attitude_period: float
    position_every: int
    adjacency: np.ndarray
    pin_gains: np.ndarray
    offsets: np.ndarray
    leader_dynamics: np.ndarray
    observer_gain: float
    hover_command: float
    rotor_range: tuple[float, float]
    params: dict[str, Any] = field(default_factory=dict)
    airframe: AirframeParameters | None = None
    observer_initial_state: str = "zero"


def load_class(name: str, source: str = "controller.name") -> type:
    """The class a plug-in name points at.

    Raises
    ------
    ScenarioError
        When the module or class cannot be found (the message says which).
    """
    eps = {ep.name: ep for ep in entry_points(group=ENTRY_POINT_GROUP)}
    if name in eps:
        try:
            return eps[name].load()
        except Exception as exc:  # noqa: BLE001 - a broken plug-in is the user's input
            raise ScenarioError(source, "controller.name", f"entry point {name!r} cannot be loaded: {exc}") from None
    if not PLUGIN_PATTERN.match(name):
        raise ScenarioError(source, "controller.name", f"{name!r} is neither a built-in controller nor 'module:Class'")
    module_name, class_name = name.split(":")
    if os.getcwd() not in sys.path:  # as `python -m` would: the working folder's modules are importable
        sys.path.append(os.getcwd())
    try:
        module = importlib.import_module(module_name)
    except Exception as exc:  # noqa: BLE001
        raise ScenarioError(source, "controller.name", f"cannot import {module_name!r}: {exc}") from None
    cls = getattr(module, class_name, None)
    if cls is None:
        classes = [k for k, v in vars(module).items() if isinstance(v, type) and not k.startswith("_")]
        near = difflib.get_close_matches(class_name, classes, n=1, cutoff=0.6)
        hint = f" (did you mean {near[0]!r}?)" if near else ""
        raise ScenarioError(source, "controller.name", f"module {module_name!r} has no {class_name!r}{hint}")
    return cls


class ControllerError(ValueError):
    """A controller returned something that is not a command for every rotor (``quad``: the 0-based quadrotor, or -1).

    The loop ends the run with it (``stop_kind`` "controller_error"), its log written up to that step.
    """

    def __init__(self, name: str, message: str, quad: int = -1):
        self.name, self.message, self.quad = name, message, quad
        super().__init__(f"{name}: step: {message}")


def failure_of(name: str, exc: BaseException, t: float) -> str:
    """The reason a run stops when its controller's step fails: what it returned, or the exception and where it rose."""
    if isinstance(exc, ControllerError):
        return f"controller {name} failed: {exc.message}"
    where = ""
    tb = exc.__traceback__
    while tb is not None and tb.tb_next is not None:
        tb = tb.tb_next
    if tb is not None:
        where = f" ({tb.tb_frame.f_code.co_filename}, line {tb.tb_lineno}, in {tb.tb_frame.f_code.co_name})"
    return f"controller {name} failed: at t = {t:.3f} s its step raised {type(exc).__name__}: {exc}{where}"


def checked_commands(name: str, commands: Any, n: int, t: float, finite: bool = True) -> np.ndarray:
    """The controller's output as an (N, 4) float array, or a :class:`ControllerError` naming it.

    ``finite=False`` leaves the test for NaN and infinity to the caller (the loop has the log
    sample's compiled copy do it, then calls this again to raise).
    """
    if type(commands) is np.ndarray and commands.dtype == np.float64 and commands.shape == (n, 4):
        if not finite or math.isfinite(commands.sum()):  # every entry finite (one reduction); else the exact test below
            return commands
    try:
        arr = np.asarray(commands, dtype=float)
    except (TypeError, ValueError):
        raise ControllerError(name, f"at t = {t:.3f} s returned {type(commands).__name__}, not rotor commands") from None
    if arr.shape != (n, 4):
        raise ControllerError(name, f"at t = {t:.3f} s returned shape {arr.shape}, expected ({n}, 4): one ω² per rotor")
    if finite and not np.isfinite(arr).all():
        i = int(np.argmax(~np.isfinite(arr).all(axis=1)))
        raise ControllerError(name, f"at t = {t:.3f} s returned a non-finite command for quadrotor {i + 1}", quad=i)
    return arr
