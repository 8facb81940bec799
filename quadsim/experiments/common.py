"""What compare and envelope share: controller and plant names, variants of a scenario, policies
per plant, the worst-RMS measure and its pass rule, and JSON and table formatting of infinities
(the sweep's tables format numbers alike).

JSON has no infinity.  In ``comparison.json`` and ``envelope.json`` an infinite value is
written as the string ``"inf"`` (a diverged run's worst RMS; the improvement over a
diverged ``nominal``); ``null`` means undefined (no post-fault window, or both runs
diverged).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, get_args

import numpy as np

from quadsim.assembly.policy_set import PolicySet
from quadsim.run import resolve_policies
from quadsim.scenario import ControllerName, PlantName, Scenario, ScenarioError, parse_scenario
from quadsim.sim.plugins import PLUGIN_PATTERN, load_class

if TYPE_CHECKING:
    from quadsim.learning.cache import CacheSettings

CONTROLLERS: tuple[str, ...] = get_args(ControllerName)
PLANTS: tuple[str, ...] = get_args(PlantName)
#: controllers flying the learned (or the scenario's) policies, resolved once per plant
POLICY_CONTROLLERS = ("ftc", "ftc_practical", "nominal", "realloc", "ftc_realloc")
#: a controller holds the formation when every quadrotor's post-fault RMS error is at most this [m]
#: (compare and envelope alike; ``--threshold``)
DEFAULT_THRESHOLD_M = 0.2
INF_NOTE = 'JSON has no infinity: "inf" is an infinite value (a diverged run), null an undefined one'


def check_names(scenario: Scenario, controllers: list[str], plants: list[str]) -> tuple[list[str], list[str]]:
    """Validate controller and plant names; return them without repeats, in order.

    Raises
    ------
    ScenarioError
        Naming ``--controllers`` or ``--plants`` and the allowed names.
    """
    for name in controllers:  # a plug-in must be found before anything flies
        if name not in CONTROLLERS and PLUGIN_PATTERN.match(name):
            load_class(name, "--controllers")
    for field, names, allowed in (("--controllers", controllers, CONTROLLERS), ("--plants", plants, PLANTS)):
        if not names:
            raise ScenarioError(scenario.name, field, f"give at least one of {', '.join(allowed)}")
        unknown = [x for x in names if x not in allowed and not (field == "--controllers" and PLUGIN_PATTERN.match(x))]
        if unknown:
            raise ScenarioError(scenario.name, field, f"unknown {', '.join(map(repr, unknown))}; choose from {', '.join(allowed)}")
    return list(dict.fromkeys(controllers)), list(dict.fromkeys(plants))


def variant(scenario: Scenario, plant: str, controller: str, faults: list[dict] | None = None) -> Scenario:
    """The scenario on another plant with another controller (and optionally other faults), re-validated."""
    data = scenario.resolved()
    data["plant"] = plant
    if controller != data["controller"]["name"]:
        data["controller"]["params"] = {}  # the scenario's params belong to its own (plug-in) controller
    data["controller"]["name"] = controller
    if faults is not None:
        data["faults"] = faults
    return parse_scenario(data, scenario.name, base_dir=scenario.base_dir)


def plant_policies(
    scenario: Scenario, plant: str, controllers: list[str], progress: bool, cache: CacheSettings | None = None
) -> dict[str, PolicySet | None]:
    """Policies per controller on ``plant``: resolved (learned) once for ftc, ftc_practical and nominal.

    ``model_based`` maps to None: :func:`quadsim.run.fly` resolves its model policies.
    """
    learners = [c for c in controllers if c in POLICY_CONTROLLERS]
    shared = resolve_policies(variant(scenario, plant, learners[0]), progress=progress, cache=cache) if learners else None
    return {c: shared if c in POLICY_CONTROLLERS else None for c in controllers}


def first_fault_time(scenario: Scenario) -> float | None:
    """The earliest fault time [s], or None for a healthy scenario."""
    return min((f.time for f in scenario.faults), default=None)


def largest(values: list[float] | None) -> float | None:
    """The largest of per-quadrotor values (NaN if any is NaN); None for None."""
    return None if values is None else float(np.max(values))


def worst_rms(metrics: dict[str, Any]) -> float | None:
    """Largest per-quadrotor post-fault RMS error [m]; ``inf`` if the run diverged, None without a window."""
    return math.inf if metrics["diverged"] else largest(metrics["rms_error_post_fault_m"])


def json_ready(obj: Any) -> Any:
    """``obj`` with every infinite float replaced by the string ``"inf"`` (or ``"-inf"``)."""
    if isinstance(obj, dict):
        return {k: json_ready(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_ready(v) for v in obj]
    if isinstance(obj, float) and math.isinf(obj):
        return "inf" if obj > 0 else "-inf"
    return obj


def fmt(value: float | None, spec: str = ".4g") -> str:
    """A number for a table: ``-`` for None, ``inf`` for infinity, ``nan`` for NaN."""
    return "-" if value is None else format(value, spec)


def passes(worst: float | None, threshold: float) -> bool | None:
    """The one pass rule of compare and envelope: bounded, with worst post-fault RMS ≤ ``threshold``.

    None where there is no post-fault window (nothing to judge).
    """
    return None if worst is None else bool(worst <= threshold)


def check_workers(scenario: Scenario, workers: int | None) -> None:
    """``--workers`` is None (one per core) or ≥ 0 (0: in this process).

    Raises
    ------
    ScenarioError
        Naming ``--workers``.
    """
    if workers is not None and workers < 0:
        raise ScenarioError(scenario.name, "--workers", f"must be ≥ 0 (0: in this process), got {workers}")
