"""What compare and envelope share: controller and plant names, variants of a scenario, policies
per plant, flying the runs on the sweep engine, the worst-RMS measure, and JSON and table
formatting of infinities.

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
from quadsim.progress import Progress
from quadsim.run import resolve_policies
from quadsim.scenario import ControllerName, PlantName, Scenario, ScenarioError, parse_scenario

if TYPE_CHECKING:
    from collections.abc import Callable

    from quadsim.experiments.sweep import Point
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
    from quadsim.sim.plugins import PLUGIN_PATTERN, load_class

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

    ``model_based`` maps to None: :func:`quadsim.sim.run.execute` resolves its model policies.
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


def run_point(index: int, scenario: Scenario, values: dict[str, Any] | None = None) -> Point:
    """One run of an experiment as a point of the sweep engine (``values`` label it)."""
    from quadsim.experiments.sweep import Point, scenario_key

    return Point(index, (), dict(values or {}), [], scenario=scenario, key=scenario_key(scenario))


def fly_runs(
    points: list[Point],
    point_fn: Callable[[Scenario, PolicySet | None], Any],
    policies: list[PolicySet | None],
    workers: int | None = 0,
    scheduler: str | None = None,
    progress: bool = False,
    name: str = "runs",
) -> list[Any]:
    """Fly every point on the sweep engine (:func:`quadsim.experiments.sweep.dispatch`); return
    ``point_fn(scenario, policies)`` of each, in point order.

    Parameters
    ----------
    points : the runs, indexed 0 … n-1 (:func:`run_point`)
    point_fn : what flies one run, importable by the workers
    policies : per point, its policies (resolved in the driver) or None (the run resolves its own);
        each distinct policy set is sent to the workers once
    workers : worker processes of an embedded Dask cluster; None: one per core; 0: in this process
    scheduler : address of a running ``dask scheduler`` instead
    progress : a progress bar over the runs
    name : the bar's label

    Raises
    ------
    Exception
        The first exception a run raises (the runs still in flight are cancelled).
    """
    from functools import partial

    from quadsim.experiments.sweep import call_point, dispatch

    groups: dict[str, PolicySet] = {}
    by_point: dict[int, str | None] = {}
    for p, ps in zip(points, policies):
        if ps is None:
            by_point[p.index] = None
            continue
        group = next((g for g, known in groups.items() if known is ps), f"policies-{len(groups)}")
        groups[group] = ps
        by_point[p.index] = group
    results: list[Any] = [None] * len(points)
    with Progress(len(points), name, "run", enabled=progress, leave=True) as bar:

        def record(p: Point, result: Any) -> None:
            results[p.index] = result
            bar.update()

        dispatch(points, partial(call_point, point_fn=point_fn), record, groups, by_point, workers, scheduler, name=name)
    return results
