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

ENTRY_POINT_GROUP = "quadsim.controllers"
PLUGIN_PATTERN = re.compile(r"^[A-Za-z_][\w.]*:[A-Za-z_]\w*$")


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
    hover_command : collective Σω² of hover, from the airframe's datasheet numbers
    rotor_range : (low, high) command range of each rotor
    params : ``controller.params`` of the scenario, as written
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
        raise ScenarioError(source, "controller.name", f"module {module_name!r} has no {class_name!r}")
    return cls


class ControllerError(ScenarioError):
    """A controller returned something that is not a command for every rotor."""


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
        raise ControllerError(name, "step", f"at t = {t:.3f} s returned {type(commands).__name__}, not rotor commands") from None
    if arr.shape != (n, 4):
        raise ControllerError(name, "step", f"at t = {t:.3f} s returned shape {arr.shape}, expected ({n}, 4): one ω² per rotor")
    if finite and not np.isfinite(arr).all():
        i = int(np.argmax(~np.isfinite(arr).all(axis=1)))
        raise ControllerError(name, "step", f"at t = {t:.3f} s returned a non-finite command for quadrotor {i + 1}")
    return arr
