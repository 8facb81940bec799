"""The points of a sweep: its axes expanded, every point's overrides, scenario and key.

Each point's key is the SHA-256 (first 16 hex digits) of its resolved scenario (JSON, sorted
keys), the code fingerprint (:func:`code_fingerprint`: the sources of the simulator, the
controllers, learning, the scenario schema, the metrics and the modules that make a point's
row), the bytes of its model files and, for a plug-in controller, the sources of its module
and of what it imports from its own package (:mod:`quadsim.experiments.plugin_code`): a row
made by other code, another airframe file or another version of the plug-in is never reused.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import itertools
import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from quadsim.experiments.plugin_code import plugin_sources
from quadsim.experiments.sweep_file import GridAxis, Sweep, ZipAxis
from quadsim.learning.key import digest, model_files
from quadsim.scenario import Scenario, ScenarioError, load_scenario

#: packages whose code a point's numbers come from: a change in any of them gives every point
#: a new key, so no row of other code is reused
CODE_PACKAGES = ("quadsim.sim", "quadsim.controllers", "quadsim.learning", "quadsim.scenario", "quadsim.output")
#: the modules besides this one that make a point's row (its flight and its columns): part of the fingerprint too
ROW_MODULES = ("quadsim.experiments.engine", "quadsim.experiments.rows", "quadsim.experiments.plugin_code")


@dataclass
class AxisInfo:
    """One expanded axis: its label, paths, and per position the settings and a label."""

    label: str
    paths: list[str]
    settings: list[tuple[tuple[str, Any], ...]]
    labels: list[str]
    #: the values as numbers when the axis is one numeric path (for curves), else None
    numeric: list[float] | None


@dataclass
class Point:
    """One point of a sweep: the overrides of the base scenario, and (once built) its scenario and key."""

    index: int
    axis_index: tuple[int, ...]
    values: dict[str, Any]
    overrides: list[str]
    origins: list[str] = field(default_factory=list)
    scenario: Scenario | None = None
    key: str = ""
    #: the code fingerprint the key was made with (:func:`code_fingerprint`)
    code: str = ""


def yaml_value(value: Any) -> str:
    """``value`` as one line of YAML that reads back equal (the right side of a ``--set``)."""
    text = yaml.safe_dump(value, default_flow_style=True, width=float("inf"), sort_keys=False).strip()
    return text[:-3].rstrip() if text.endswith("\n...") else text


def value_label(value: Any, width: int = 24) -> str:
    """A short label of a swept value for tables and figures."""
    text = f"{value:.4g}" if isinstance(value, float) else yaml_value(value)
    return text if len(text) <= width else text[: width - 1] + "…"


def _member_values(member, seed: int, where: tuple[int, ...], sort: bool) -> list[Any]:
    if isinstance(member, GridAxis):
        return list(member.values)
    rng = np.random.default_rng([seed, *where])
    samples = [float(x) for x in rng.uniform(member.uniform[0], member.uniform[1], member.n)]
    return sorted(samples) if sort else samples


def is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def expand_axes(sweep: Sweep) -> list[AxisInfo]:
    """Every axis with its values; a ``uniform`` axis drawn from ``(seed, axis position)``.

    A lone ``uniform`` axis is sorted (tables and figures read in order); zipped samples
    keep their draw order, so that zipped random members stay independent.
    """
    out = []
    for i, axis in enumerate(sweep.axes):
        members = axis.zip if isinstance(axis, ZipAxis) else [axis]
        columns = [_member_values(m, sweep.seed, (i, j), sort=len(members) == 1) for j, m in enumerate(members)]
        paths = [m.path for m in members]
        settings = [tuple(zip(paths, combo)) for combo in zip(*columns)]
        labels = [" / ".join(value_label(v) for v in combo) for combo in zip(*columns)]
        numeric = [float(v) for v in columns[0]] if len(members) == 1 and all(map(is_number, columns[0])) else None
        out.append(AxisInfo(" / ".join(paths), paths, settings, labels, numeric))
    return out


def expand_points(sweep: Sweep, axes: list[AxisInfo] | None = None) -> list[Point]:
    """The Cartesian product of the axes, first axis slowest: every point's values and overrides."""
    axes = expand_axes(sweep) if axes is None else axes
    fixed = list(sweep.set)
    points = []
    ranges = [range(len(a.settings)) for a in axes]
    for index, combo in enumerate(itertools.product(*ranges)):
        values: dict[str, Any] = {}
        overrides, origins = list(fixed), [f"set.{k}" for k in range(len(fixed))]
        for a, (axis, k) in enumerate(zip(axes, combo)):
            for path, value in axis.settings[k]:
                values[path] = value
                overrides.append(f"{path}={yaml_value(value)}")
                origins.append(f"axes.{a}")
        points.append(Point(index, tuple(combo), values, overrides, origins))
    return points


def scenario_key(scenario: Scenario) -> str:
    """SHA-256 (first 16 hex digits) of the resolved scenario, as JSON with sorted keys."""
    text = json.dumps(scenario.resolved(), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def code_sources() -> list[Path]:
    """The source files whose code makes a point's numbers and its row: every module of
    :data:`CODE_PACKAGES`, this one and :data:`ROW_MODULES`, sorted.

    The row modules are found by name (``importlib.util.find_spec``), not imported: they
    import this module.
    """
    files: set[Path] = {Path(__file__)}
    files.update(Path(importlib.util.find_spec(name).origin) for name in ROW_MODULES)
    for name in CODE_PACKAGES:
        for folder in importlib.import_module(name).__path__:
            files.update(Path(folder).rglob("*.py"))
    return sorted(files)


def code_fingerprint(read: Callable[[Path], bytes] = Path.read_bytes) -> str:
    """SHA-256 (first 16 hex digits) of :func:`code_sources` (names and contents).

    ``read`` reads a file's bytes (a test passes one that changes a file without touching the disk).
    """
    return digest(code_sources(), read)[:16]


def point_key(scenario: Scenario, code: str, read: Callable[[Path], bytes] = Path.read_bytes, plugin: list[Path] | None = None) -> str:
    """A point's key: SHA-256 (first 16 hex digits) of its resolved scenario, the code fingerprint
    (:func:`code_fingerprint`), the bytes of the model files it is composed from and, for a
    plug-in controller, of its sources (``plugin``; default
    :func:`~quadsim.experiments.plugin_code.plugin_sources` of its name)."""
    plugin = plugin_sources(scenario.controller.name) if plugin is None else plugin
    parts = {"scenario": scenario.resolved(), "code": code, "models": digest(model_files(scenario), read)}
    if plugin:
        parts["plugin"] = digest(plugin, read)
    text = json.dumps(parts, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _base_path(base: str, folder: Path) -> str | Path:
    candidate = folder / base
    return candidate if candidate.is_file() else base


def _culprit(field: str, point: Point) -> str | None:
    """The origin (``set.0``, ``axes.1``) of the last override that set ``field`` or a section around it."""
    for item, origin in zip(reversed(point.overrides), reversed(point.origins)):
        key = item.split("=", 1)[0].strip()
        if field and (field == key or field.startswith(key + ".") or key.startswith(field + ".")):
            return origin
    return None


def build_points(sweep: Sweep, source: str, folder: Path, axes: list[AxisInfo] | None = None, code: str | None = None) -> list[Point]:
    """Every point with its validated scenario, its key (:func:`point_key`) and the code fingerprint.

    ``code`` is the fingerprint to key the points with (default :func:`code_fingerprint`).

    Raises
    ------
    ScenarioError
        Naming the sweep file and ``base``, or the ``set`` entry or axis whose value makes
        a point's scenario invalid, with the point and the scenario's own message.
    """
    base = _base_path(sweep.base, folder)
    points = expand_points(sweep, axes)
    code = code_fingerprint() if code is None else code
    plugins: dict[str, list[Path]] = {}
    for p in points:
        try:
            p.scenario = load_scenario(base, p.overrides)
        except ScenarioError as exc:
            origin = _culprit(exc.field, p)
            if origin is None:
                raise ScenarioError(source, "base", str(exc)) from None
            what = ", ".join(f"{k}={value_label(v, 40)}" for k, v in p.values.items()) or "the fixed overrides"
            raise ScenarioError(source, origin, f"point {p.index} ({what}): {exc.field}: {exc.message}") from None
        name = p.scenario.controller.name
        if name not in plugins:
            plugins[name] = plugin_sources(name)
        p.key, p.code = point_key(p.scenario, code, plugin=plugins[name]), code
    return points
