"""Checks that span several fields: sizes, indices, graph, rates, airframe, fault times."""

from __future__ import annotations

import difflib
import math
from typing import Any

import numpy as np
from pydantic import ValidationError

from quadsim.errors import ScenarioError
from quadsim.scenario.network_section import check_network
from quadsim.scenario.offsets import resolve_offsets
from quadsim.scenario.schema import BUILTIN_CONTROLLERS, Scenario
from quadsim.sim.graph import CommunicationGraph, GraphError
from quadsim.sim.plants.base import PITCH_LIMIT
from quadsim.sim.plugins import load_class


class CrossFieldError(ScenarioError):
    """A check that reads several fields: ``field`` is where the problem shows, ``related`` the others it read.

    An override of a related field is named as the cause (:func:`quadsim.scenario.load.load_scenario`).
    """

    def __init__(self, source: str, field: str, message: str, related: tuple[str, ...]):
        super().__init__(source, field, message)
        self.related = related


def _matrix(value: Any, shape: tuple[int, ...], source: str, field: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ScenarioError(source, field, f"expected a numeric array of shape {shape}") from None
    if arr.shape != shape:
        raise ScenarioError(source, field, f"expected shape {shape}, got {arr.shape}")
    if not np.isfinite(arr).all():
        raise ScenarioError(source, field, "must be finite")
    return arr


def check_scenario(s: Scenario, source: str) -> None:
    """Checks that span several fields: sizes, indices, graph, rates, fault times.

    The airframe read here stays with the scenario (:meth:`Scenario.read_airframe`).
    """
    n = s.n_quads
    if n < 1:
        raise ScenarioError(source, "team.initial_positions", "the team needs at least one quadrotor")
    for field in ("initial_velocities", "initial_euler"):
        val = getattr(s.team, field)
        if val is not None:
            _matrix(val, (n, 3), source, f"team.{field}")
    if s.team.initial_euler is not None and (np.abs(np.asarray(s.team.initial_euler)[:, 1]) >= PITCH_LIMIT).any():
        raise ScenarioError(source, "team.initial_euler", "|pitch| must be below 89° (the ZYX chart is singular at 90°)")
    _matrix(s.team.initial_positions, (n, 3), source, "team.initial_positions")
    if s.leader.dynamics is not None:
        _matrix(s.leader.dynamics, (6, 6), source, "leader.dynamics")
    _matrix(s.leader.initial_state, (6,), source, "leader.initial_state")
    W = _matrix(s.graph.adjacency, (n, n), source, "graph.adjacency")
    pins = _matrix(s.graph.pin_gains, (n,), source, "graph.pin_gains")
    try:
        CommunicationGraph(W, pins)
    except GraphError as exc:
        raise ScenarioError(source, exc.field, str(exc)) from None
    resolve_offsets(s.formation.offsets, s.formation.pair_offsets, n, source)
    if not s.airframe_path.is_file():
        raise ScenarioError(source, "airframe", f"no such file: {s.airframe_path}")
    try:
        s.read_airframe()
    except (ValueError, KeyError) as exc:
        raise ScenarioError(source, "airframe", f"not a quadsim airframe ({exc})") from None
    if abs(s.duration * s.rates.attitude - round(s.duration * s.rates.attitude)) > 1e-9:
        raise CrossFieldError(source, "duration", "must be a whole number of attitude periods (rates.attitude)", ("rates.attitude",))
    try:
        s.steps_per_attitude()
    except ValueError as exc:
        raise ScenarioError(source, "rates.attitude", f"{exc} (physics.timestep)") from None
    try:
        s.attitude_per_position()
    except ValueError as exc:
        raise ScenarioError(source, "rates.position", f"{exc} (the attitude period)") from None
    if s.duration * s.rates.attitude < 2:
        raise ScenarioError(source, "duration", "shorter than two attitude periods")
    check_controller_name(s, source)
    check_network(s.network, W, pins, s.duration, source)
    if s.plant == "paper" and s.physics.effects.any():
        raise ScenarioError(source, "physics.effects", "fidelity effects exist on the MuJoCo plant only (set plant: mujoco)")
    check_sensors(s, source)
    for k, f in enumerate(s.faults):
        if f.quad > n:
            raise CrossFieldError(source, f"faults.{k + 1}.quad", f"quadrotor {f.quad} does not exist (N = {n})", ("team",))
        if f.time >= s.duration:
            message = f"fault at {f.time} s is not before the end ({s.duration} s)"
            raise CrossFieldError(source, f"faults.{k + 1}.time", message, ("duration",))
        steps = f.time / s.physics.timestep
        if not math.isclose(steps, round(steps), abs_tol=1e-6):
            raise ScenarioError(source, f"faults.{k + 1}.time", "must be a whole number of physics steps")


def check_controller_name(s: Scenario, source: str) -> None:
    """A built-in controller, or a plug-in that can be found (a near built-in name is suggested)."""
    name = s.controller.name
    if name in BUILTIN_CONTROLLERS:
        if s.controller.params:
            raise ScenarioError(source, "controller.params", f"the built-in controller {name!r} takes no params (plug-ins do)")
        return
    if ":" not in name:
        near = difflib.get_close_matches(name, BUILTIN_CONTROLLERS, n=1, cutoff=0.6)
        if near:
            raise ScenarioError(source, "controller.name", f"unknown controller {name!r} (did you mean {near[0]!r}?)")
    cls = load_class(name, source)
    schema = getattr(cls, "Params", None)
    if schema is not None and hasattr(schema, "model_validate"):
        try:
            schema.model_validate(s.controller.params)
        except ValidationError as exc:
            err = exc.errors()[0]
            where = ".".join(str(x) for x in err["loc"])
            raise ScenarioError(source, f"controller.params.{where}" if where else "controller.params", err["msg"]) from None


def check_sensors(s, source: str) -> None:
    """``physics.effects.sensors``: not with ``noise``; fixes at a whole fraction of the attitude rate, latencies whole periods."""
    fx = s.physics.effects
    if not fx.sensors.enabled:
        return
    if fx.noisy():
        raise ScenarioError(source, "physics.effects.sensors", "the sensor suite replaces the noise effect: turn one off")
    fix = fx.sensors.position_fix
    ratio = s.rates.attitude / fix.rate
    if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
        raise ScenarioError(
            source,
            "physics.effects.sensors.position_fix.rate",
            f"{fix.rate:g} Hz: the attitude rate {s.rates.attitude:g} Hz must be a whole multiple of it",
        )
    periods = fix.latency * s.rates.attitude
    if abs(periods - round(periods)) > 1e-6:
        raise ScenarioError(
            source, "physics.effects.sensors.position_fix.latency", f"{fix.latency:g} s is not a whole number of attitude periods"
        )
