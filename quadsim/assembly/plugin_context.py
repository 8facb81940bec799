"""A run's plug-in controller: its :class:`~quadsim.sim.plugins.ControllerContext`, and the instance built from it."""

from __future__ import annotations

import numpy as np

from quadsim.assembly.spec import RunSpec
from quadsim.errors import ScenarioError
from quadsim.sim.plugins import ControllerContext, airframe_parameters, load_class


def context_of(spec: RunSpec) -> ControllerContext:
    """What a flight computer of the run's team knows before take-off."""
    return ControllerContext(
        n_quads=spec.n_quads,
        attitude_period=spec.attitude_period,
        position_every=spec.position_every,
        adjacency=np.array(spec.adjacency),
        pin_gains=np.array(spec.pin_gains),
        offsets=np.array(spec.offsets),
        leader_dynamics=np.array(spec.leader_dynamics),
        observer_gain=spec.observer_gain,
        hover_command=float(spec.airframe.hover_command),
        rotor_range=spec.rotor_range,
        params=dict(spec.controller.params),
        airframe=airframe_parameters(spec.airframe),
        observer_initial_state="own_offset" if spec.observer_own_offset else "zero",
    )


def build_plugin(spec: RunSpec):
    """An instance of the run's plug-in controller, built from its context."""
    name = spec.controller_name
    cls = load_class(name, spec.name)
    try:
        controller = cls(context_of(spec))
    except Exception as exc:  # noqa: BLE001 - bad params are the user's input
        raise ScenarioError(spec.name, "controller.params", f"{name} could not be built: {type(exc).__name__}: {exc}") from None
    for method in ("reset", "step"):
        if not callable(getattr(controller, method, None)):
            raise ScenarioError(spec.name, "controller.name", f"{name} has no {method}() method (see docs/controllers.md)")
    return controller
