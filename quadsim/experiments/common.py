"""What compare, envelope and validate share: controller and plant names (with a "did you mean"),
variants of a scenario, policies per plant, the worst-RMS measure, its threshold and pass rule,
how a run stopped, run folder names, and JSON and table formatting of infinities (the sweep's
tables format numbers alike).

JSON has no infinity.  In ``comparison.json`` and ``envelope.json`` an infinite value is
written as the string ``"inf"`` (a diverged run's worst RMS; the improvement over a
diverged ``nominal``); ``null`` means undefined (no post-fault window, or both runs
diverged).
"""

from __future__ import annotations

import difflib
import math
import re
from typing import TYPE_CHECKING, Any, get_args

import numpy as np
import yaml

from quadsim.assembly.policy_set import PolicySet
from quadsim.learning.flights import LearningError
from quadsim.run import resolve_policies
from quadsim.scenario import ControllerName, PlantName, Scenario, ScenarioError, parse_scenario
from quadsim.sim.plugins import PLUGIN_PATTERN, load_class

if TYPE_CHECKING:
    from quadsim.learning.cache import CacheSettings

CONTROLLERS: tuple[str, ...] = get_args(ControllerName)
PLANTS: tuple[str, ...] = get_args(PlantName)
#: controllers flying the learned (or the scenario's) policies, resolved once per plant
POLICY_CONTROLLERS = ("ftc", "ftc_practical", "nominal", "realloc", "ftc_realloc")
#: a controller holds the formation when every quadrotor's post-fault RMS error is at most this [m]:
#: the default of ``--threshold`` of compare, envelope and validate (:func:`threshold_of`)
DEFAULT_THRESHOLD_M = 0.2
#: how a run that stopped early stopped (``metrics.json``'s ``stop_kind``) → the word tables and verdicts use
STOP_WORDS = {
    "diverged": "diverged",
    "crashed": "crashed",
    "flipped": "flipped",
    "lost": "lost",
    "controller_error": "controller error",
}
#: characters a run folder's name keeps; any other (``:`` of a plug-in name, ``/``, spaces) becomes ``-``
_UNSAFE = re.compile(r"[^A-Za-z0-9._+-]")
INF_NOTE = 'JSON has no infinity: "inf" is an infinite value (a diverged run), null an undefined one'


def did_you_mean(name: str, choices) -> str:
    """`` (did you mean 'x'?)`` for the closest of ``choices`` (:func:`difflib.get_close_matches`), else ``""``."""
    near = difflib.get_close_matches(name, list(choices), n=1, cutoff=0.6)
    return f" (did you mean {near[0]!r}?)" if near else ""


def check_names(scenario: Scenario, controllers: list[str], plants: list[str]) -> tuple[list[str], list[str]]:
    """Validate controller and plant names; return them without repeats, in order.

    A plug-in (``module:Class``) must be found before anything flies; a mistyped name is
    answered with the closest built-in name, plant or class of the module.

    Raises
    ------
    ScenarioError
        Naming ``--controllers`` or ``--plants`` and the allowed names.
    """
    for name in controllers:
        if name not in CONTROLLERS and PLUGIN_PATTERN.match(name):
            load_class(name, "--controllers")  # a missing class is named with the module's closest
    for field, names, allowed in (("--controllers", controllers, CONTROLLERS), ("--plants", plants, PLANTS)):
        if not names:
            raise ScenarioError(scenario.name, field, f"give at least one of {', '.join(allowed)}")
        unknown = [x for x in names if x not in allowed and not (field == "--controllers" and PLUGIN_PATTERN.match(x))]
        if unknown:
            hint = did_you_mean(unknown[0], allowed)
            what = f"unknown {', '.join(map(repr, unknown))}{hint}; choose from {', '.join(allowed)}"
            if field == "--controllers":
                what += ", or a plug-in 'module:Class'"
            raise ScenarioError(scenario.name, field, what)
    return list(dict.fromkeys(controllers)), list(dict.fromkeys(plants))


def run_name(plant: str, controller: str) -> str:
    """The run folder's name ``<plant>_<controller>``, safe for a file system, scp and make.

    Every character but letters, digits and ``. _ + -`` becomes ``-``: the plug-in
    ``mypkg.cascade:Cascade`` flies in ``mujoco_mypkg.cascade-Cascade``.
    """
    return _UNSAFE.sub("-", f"{plant}_{controller}")


def threshold_of(scenario: Scenario, threshold: float | None) -> float:
    """The threshold a run is judged by [m]: ``--threshold`` if given, else the scenario's
    ``validation.max_rms_m`` if it sets one, else :data:`DEFAULT_THRESHOLD_M`.

    Raises
    ------
    ScenarioError
        Naming ``--threshold`` when it is not > 0.
    """
    if threshold is None:
        threshold = getattr(scenario.validation, "max_rms_m", None)
    threshold = DEFAULT_THRESHOLD_M if threshold is None else float(threshold)
    if not threshold > 0.0:
        raise ScenarioError(scenario.name, "--threshold", f"must be > 0 m, got {threshold}")
    return threshold


def stop_kind(metrics: dict[str, Any] | None) -> str | None:
    """How a run stopped early (a key of :data:`STOP_WORDS`), None for a run that flew to the end.

    A ``metrics.json`` without ``stop_kind`` (written before the key existed) stopped by
    diverging if it diverged.
    """
    if not metrics or not metrics.get("diverged"):
        return None
    return metrics.get("stop_kind") or "diverged"


def stop_word(metrics: dict[str, Any] | None) -> str | None:
    """The word for how a run stopped (``crashed``, ``controller error``, …), None if it did not."""
    kind = stop_kind(metrics)
    return None if kind is None else STOP_WORDS.get(kind, kind.replace("_", " "))


def stopped_text(metrics: dict[str, Any], quad_word: str = "quad") -> str:
    """``crashed at 3.20 s (quad 2: <reason>)``: when, which quadrotor and why a run stopped."""
    who = f"{quad_word} {metrics['diverged_quad']}" if metrics.get("diverged_quad") else "the team"
    reason = metrics.get("divergence_reason")
    return f"{stop_word(metrics)} at {metrics['diverged_at_s']:.2f} s ({who}" + (f": {reason})" if reason else ")")


def table(header: list[str], rows: list[list[str]], right: set[int] | frozenset[int] = frozenset()) -> list[str]:
    """A plain-text table whose columns are as wide as their widest cell (header, rule, rows).

    ``right`` holds the indices of the right-aligned (numeric) columns.
    """
    widths = [max(len(str(c)) for c in col) for col in zip(header, *rows)]

    def line(cells):
        return " ".join(f"{c:>{w}}" if k in right else f"{c:<{w}}" for k, (c, w) in enumerate(zip(cells, widths))).rstrip()

    head = line(header)
    return [head, "-" * len(head), *[line(r) for r in rows]]


def variant(
    scenario: Scenario, plant: str, controller: str, faults: list[dict] | None = None, params: dict[str, Any] | None = None
) -> Scenario:
    """The scenario on another plant with another controller (and optionally other faults and
    the controller's params), re-validated.

    Without ``params`` the scenario's own ``controller.params`` stay with its own controller
    (a plug-in's); another controller flies with none.
    """
    data = scenario.resolved()
    data["plant"] = plant
    if controller != data["controller"]["name"]:
        data["controller"]["params"] = {}  # the scenario's params belong to its own (plug-in) controller
    data["controller"]["name"] = controller
    if params is not None:
        data["controller"]["params"] = params
    if faults is not None:
        data["faults"] = faults
    try:
        return parse_scenario(data, scenario.name, base_dir=scenario.base_dir)
    except ScenarioError as exc:
        if params is None or not exc.field.startswith("controller.params"):
            raise
        raise ScenarioError(scenario.name, "--params", f"{controller}: {exc.field}: {exc.message}") from None


def _nested(path: str, value: Any) -> dict[str, Any]:
    out: dict[str, Any] = {}
    here = out
    *parents, leaf = path.split(".")
    for key in parents:
        here = here.setdefault(key, {})
    here[leaf] = value
    return out


def _merged(base: dict[str, Any], extra: dict[str, Any]) -> dict[str, Any]:
    """``base`` with ``extra`` laid over it, mapping by mapping."""
    out = dict(base)
    for k, v in extra.items():
        out[k] = _merged(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def parse_params(items: list[str], controllers: list[str], source: str) -> dict[str, dict[str, Any]]:
    """``--params NAME.key=value`` items as params per controller (the value is YAML, as for ``--set``).

    ``NAME`` is a controller as given in ``--controllers`` (a plug-in's ``module:Class``
    included); ``key`` may be a dotted path into nested params.

    Raises
    ------
    ScenarioError
        Naming ``--params``: an item without ``=``, a ``NAME`` not among ``controllers``
        (with the closest), no key, or a value that is not YAML.
    """
    out: dict[str, dict[str, Any]] = {}
    for item in items:
        left, sep, text = item.partition("=")
        left = left.strip()
        if not sep:
            raise ScenarioError(source, "--params", f"{item!r} is not NAME.key=value")
        name = next((c for c in sorted(controllers, key=len, reverse=True) if left.startswith(c + ".")), None)
        if name is None:
            guess = left.rsplit(".", 1)[0] if "." in left else left
            raise ScenarioError(
                source, "--params", f"{left!r} names no controller of --controllers{did_you_mean(guess, controllers)}: give NAME.key=value"
            )
        key = left[len(name) + 1 :]
        if not key or any(not k for k in key.split(".")):
            raise ScenarioError(source, "--params", f"{item!r}: no key after {name!r}")
        try:
            value = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise ScenarioError(source, "--params", f"{item!r}: the value is not YAML ({exc})") from None
        out[name] = _merged(out.get(name, {}), _nested(key, value))
    return out


def check_params(scenario: Scenario, controllers: list[str], params: dict[str, dict[str, Any]] | None) -> dict[str, dict[str, Any]]:
    """Per controller, the params it flies with when given any: over the scenario's own params
    for the scenario's own controller.

    Raises
    ------
    ScenarioError
        Naming ``--params``: params for a controller not in ``controllers``, or for a
        built-in one (only plug-ins take params).
    """
    out = {}
    for name, values in (params or {}).items():
        if name not in controllers:
            raise ScenarioError(scenario.name, "--params", f"{name!r} is not among --controllers{did_you_mean(name, controllers)}")
        if name in CONTROLLERS:
            raise ScenarioError(scenario.name, "--params", f"the built-in controller {name!r} takes no params (only plug-ins do)")
        own = scenario.controller.params if name == scenario.controller.name else {}
        out[name] = _merged(dict(own), dict(values))
    return out


def failure_text(exc: BaseException) -> str:
    """An exception as one line for a table: quadsim's own errors by their message, others with their type."""
    return str(exc) if isinstance(exc, ScenarioError) else f"{type(exc).__name__}: {exc}"


def plant_policies(
    scenario: Scenario, plant: str, controllers: list[str], progress: bool, cache: CacheSettings | None = None
) -> tuple[dict[str, PolicySet | None], dict[str, str]]:
    """Policies per controller on ``plant``: resolved (learned) once for the controllers that fly them.

    ``model_based`` and plug-ins map to None: :func:`quadsim.run.fly` resolves their
    own.  A learning that fails its self-checks fails every controller that needs it.

    Returns
    -------
    (policies, failed)
        ``failed``: controller → why its policies could not be learned (the
        :class:`~quadsim.learning.flights.LearningError`'s message).
    """
    learners = [c for c in controllers if c in POLICY_CONTROLLERS]
    shared = None
    if learners:
        try:
            shared = resolve_policies(variant(scenario, plant, learners[0]), progress=progress, cache=cache)
        except LearningError as exc:
            return {c: None for c in controllers}, {c: exc.message for c in learners}
    return {c: shared if c in POLICY_CONTROLLERS else None for c in controllers}, {}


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
