"""Parameter sweeps: one base scenario, many overridden points, flown in parallel on Dask.

A sweep file (YAML) names a base scenario, fixed overrides and axes; every point of the
Cartesian product of the axes is the base scenario with its overrides, flown once::

    # effectiveness of quadrotor 1, rotor 1 against the controller
    base: paper_triangle              # a shipped scenario's name, or a path relative to this file
    seed: 0                           # the seed of every `uniform` axis
    retries: 2                        # a point that raises is tried this many more times
    set:                              # fixed overrides, as `--set key.path=value` (values are YAML)
      - duration=8
      - "faults=[{quad: 1, rotor: 1, effectiveness: 1.0, time: 4.0}]"
    axes:
      - {path: faults.1.effectiveness, values: [1.0, 0.5, 0.2]}        # a grid
      - {path: observer.gain, uniform: [40, 120], n: 4}                # a seeded random sample
      - zip:                                                           # zipped: one axis
          - {path: controller.name, values: [ftc, realloc]}
          - {path: controller.policy, values: [learned, learned]}

Any ``--set`` path works, and a value may be any YAML (a whole ``faults`` list).  Each
point's key is the SHA-256 (first 16 hex digits) of its resolved scenario (JSON, sorted
keys), the code fingerprint (:func:`code_fingerprint`: the sources of the simulator, the
controllers, learning, the scenario schema, the metrics and this module) and the bytes of
its model files: a row made by other code or another airframe file is never reused.
Outputs in ``OUT/``:

- ``points/<key>.json``: one row per point, written whole as soon as the point is done.
  A re-run skips every point whose file exists (a failed point is tried again), so an
  interrupted sweep resumes where it stopped.
- ``results.parquet``, ``results.csv``: every row (in the CSV, lists are JSON text).
- ``sweep.md``: counts, wall time, the best and worst points, a pivot of the worst
  post-fault RMS over the first two axes.
- ``figures/``: ``heatmap_worst_rms.png``, ``curves_worst_rms.png``, ``divergence.png``.
- ``sweep.yaml``: the sweep as read (base, set, axes and seed).

A row holds ``index`` (position in the sweep), ``key``, ``status`` (``ok``, ``diverged``
or ``failed``), one column per swept path (lists and mappings as JSON text), every field
of ``metrics.json`` (a per-quadrotor list ``x`` also as ``worst_x`` (the largest) and
``mean_x``; ``fault_feasibility`` and ``fault_detection`` summarised and as JSON text;
the simulation's own ``wall_time_s`` as ``sim_wall_time_s``), then ``code`` (the code
fingerprint), ``wall_time_s`` (the point, all tries), ``attempts`` and ``error`` (the
traceback's last line of a failed point).

Learned policies are resolved in the driver, once per learning configuration
(:func:`quadsim.learning.key.learning_key`, through the cache), before any point is
dispatched, and handed to the workers; no worker learns.

The engine, :func:`dispatch`, runs a task per point in this process or on Dask (an embedded
``LocalCluster`` or a running scheduler); ``compare`` and ``envelope`` fly their runs on it too.
"""

from __future__ import annotations

import csv
import hashlib
import io
import itertools
import json
import math
import os
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, Union

import numpy as np
import yaml
from pydantic import (
    BaseModel,
    ConfigDict,
    Discriminator,
    Field,
    StrictInt,
    StrictStr,
    Tag,
    ValidationError,
    field_validator,
    model_validator,
)

from quadsim.atomic import atomic_path, write_json, write_text, write_yaml
from quadsim.progress import Progress
from quadsim.scenario import Scenario, ScenarioError

if TYPE_CHECKING:
    from quadsim.assembly.policy_set import PolicySet
    from quadsim.learning.cache import CacheSettings

#: the metric the tables and figures rank points by
RANK_METRIC = "worst_rms_error_post_fault_m"
#: per-quadrotor metrics of metrics.json (a list, or None): also as worst_* and mean_* columns
PER_QUAD_METRICS = (
    "formation_error_at_fault_m",
    "rms_error_post_fault_m",
    "max_error_post_fault_m",
    "formation_error_at_4s_m",
    "formation_error_final_m",
    "observer_error_final",
    "rotor_command_clipped_fraction",
)
#: row columns that depend on the machine, not on the point (ignore them to compare two sweeps)
TIMING_COLUMNS = ("wall_time_s", "sim_wall_time_s", "real_time_factor")
DEFAULT_RETRIES = 2
PATH_PATTERN = r"^[A-Za-z0-9_]+(\.[A-Za-z0-9_]+)*$"
SHIPPED_SWEEPS = "sweeps"
#: packages whose code a point's numbers come from (with this module, which makes the rows):
#: a change in any of them gives every point a new key, so no row of other code is reused
CODE_PACKAGES = ("quadsim.sim", "quadsim.controllers", "quadsim.learning", "quadsim.scenario", "quadsim.output")


# --- the sweep file -------------------------------------------------------------------------


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class GridAxis(_Strict):
    """``{path: faults.1.effectiveness, values: [1.0, 0.5]}``: each value in turn."""

    path: StrictStr = Field(pattern=PATH_PATTERN, description="a `--set` path (`faults.1.effectiveness`)")
    values: list[Any] = Field(min_length=1, description="the values, any YAML (a number, a name, a whole list)")


class RandomAxis(_Strict):
    """``{path: ..., uniform: [lo, hi], n: 10}``: ``n`` samples uniform in [lo, hi), from the sweep's seed."""

    path: StrictStr = Field(pattern=PATH_PATTERN, description="a `--set` path")
    uniform: tuple[float, float] = Field(description="[lo, hi] with lo < hi")
    n: StrictInt = Field(ge=1, description="number of samples")

    @field_validator("uniform")
    @classmethod
    def _ordered(cls, v):
        lo, hi = v
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise ValueError(f"need finite lo < hi, got {list(v)}")
        return v


def _member_kind(v: Any) -> str | None:
    if isinstance(v, dict):
        if "zip" in v:
            return None  # zips do not nest
        return "<random>" if "uniform" in v or "n" in v else "<grid>" if "values" in v else None
    return "<random>" if isinstance(v, RandomAxis) else "<grid>" if isinstance(v, GridAxis) else None


def _axis_kind(v: Any) -> str | None:
    if isinstance(v, dict) and "zip" in v or isinstance(v, ZipAxis):
        return "<zip>"
    return _member_kind(v)


_AXIS_HELP = "an axis needs `values` (a grid), `uniform` and `n` (a random sample) or `zip` (a list of axes zipped together)"

ZipMember = Annotated[
    Union[Annotated[GridAxis, Tag("<grid>")], Annotated[RandomAxis, Tag("<random>")]],
    Discriminator(
        _member_kind,
        custom_error_type="axis_kind",
        custom_error_message="a zipped axis needs `values` or `uniform` and `n` (zips do not nest)",
    ),
]


class ZipAxis(_Strict):
    """``{zip: [{path: a, values: [...]}, {path: b, values: [...]}]}``: the i-th values together (equal lengths)."""

    zip: list[ZipMember] = Field(min_length=1, description="axes of equal length, advanced together")

    @model_validator(mode="after")
    def _equal_lengths(self):
        lengths = [_axis_length(m) for m in self.zip]
        if len(set(lengths)) > 1:
            raise ValueError(f"zipped axes need equal lengths, got {lengths}")
        return self


Axis = Annotated[
    Union[Annotated[GridAxis, Tag("<grid>")], Annotated[RandomAxis, Tag("<random>")], Annotated[ZipAxis, Tag("<zip>")]],
    Discriminator(_axis_kind, custom_error_type="axis_kind", custom_error_message=_AXIS_HELP),
]


class Sweep(_Strict):
    """A sweep file: a base scenario, fixed overrides and axes (their Cartesian product are the points)."""

    name: str | None = Field(None, pattern=r"^[A-Za-z0-9_][A-Za-z0-9_.-]*$", description="default: the file's stem")
    base: StrictStr = Field(min_length=1, description="a scenario file relative to the sweep file, or a shipped scenario")
    seed: StrictInt = Field(0, ge=0, description="seed of the `uniform` axes")
    retries: StrictInt = Field(DEFAULT_RETRIES, ge=0, description="tries after the first of a point that raises")
    set: list[StrictStr] = Field([], description="fixed `key.path=value` overrides, applied before the axes")
    axes: list[Axis] = Field([], description="the axes; no axes: one point")

    @model_validator(mode="after")
    def _checks(self):
        for i, item in enumerate(self.set):
            if "=" not in item:
                raise ValueError(f"set.{i}: an override must look like key.path=value, got {item!r}")
        paths = [p for axis in self.axes for p in _axis_paths(axis)]
        twice = sorted({p for p in paths if paths.count(p) > 1})
        if twice:
            raise ValueError(f"axes: a path swept by two axes: {', '.join(twice)}")
        return self


def _axis_paths(axis) -> list[str]:
    return [m.path for m in axis.zip] if isinstance(axis, ZipAxis) else [axis.path]


def _axis_length(axis) -> int:
    if isinstance(axis, ZipAxis):
        return _axis_length(axis.zip[0])
    return axis.n if isinstance(axis, RandomAxis) else len(axis.values)


_TAG_MODELS = {"<grid>": GridAxis, "<random>": RandomAxis, "<zip>": ZipAxis}


def _error_message(err: dict) -> tuple[str, str]:
    """(field, message) of one pydantic error, tags of the axis union left out of the field."""
    import difflib

    loc = [x for x in err["loc"] if not (isinstance(x, str) and x.startswith("<"))]
    field = ".".join(str(x) for x in loc)
    if err["type"] != "extra_forbidden":
        msg = err["msg"].removeprefix("Value error, ")
        return field, msg
    tags = [x for x in err["loc"] if isinstance(x, str) and x.startswith("<")]
    model = _TAG_MODELS[tags[-1]] if tags else Sweep
    key = str(err["loc"][-1])
    near = difflib.get_close_matches(key, list(model.model_fields), n=1, cutoff=0.6)
    return field, f"unknown field {key!r}" + (f" (did you mean {near[0]!r}?)" if near else "")


def parse_sweep(data: Any, source: str = "<sweep>") -> Sweep:
    """Validate a raw sweep dict.

    Parameters
    ----------
    data : the YAML mapping
    source : the file (or ``<sweep>``), for error messages

    Returns
    -------
    Sweep

    Raises
    ------
    ScenarioError
        Naming ``source``, the field (``axes.1.uniform``) and what is wrong; an unknown key
        first, with the nearest allowed name.
    """
    if not isinstance(data, dict):
        raise ScenarioError(source, "", "a sweep file must be a YAML mapping")
    try:
        return Sweep.model_validate(data)
    except ValidationError as exc:
        errors = sorted(exc.errors(), key=lambda e: e["type"] != "extra_forbidden")
        field, msg = _error_message(errors[0])
        if field == "" and ": " in msg:  # a check of the whole file names its own field first
            field, msg = msg.split(": ", 1)
        more = len(errors) - 1
        raise ScenarioError(source, field, msg + (f" (and {more} more problem{'s' * (more > 1)})" if more else "")) from None


def find_sweep(name_or_path: str | Path) -> Path:
    """A sweep file: an existing path, or the name of a shipped sweep (``paper_envelope``)."""
    from quadsim import resources

    path = Path(name_or_path)
    if path.is_file():
        return path
    text = str(name_or_path)
    stem = text[:-5] if text.endswith(".yaml") else text
    if "/" not in stem and "\\" not in stem:
        shipped = resources.scenarios_dir() / SHIPPED_SWEEPS / f"{stem}.yaml"
        if shipped.is_file():
            return shipped
    return path


def read_sweep(sweep: str | Path | dict) -> tuple[Sweep, str, Path]:
    """A sweep from a file (a path or a shipped sweep's name) or a dict: (sweep, source, folder).

    The folder is the one ``base`` is relative to: the file's, or the working folder for a dict.

    Raises
    ------
    ScenarioError
        For a file that cannot be read, is not YAML, or breaks the schema.
    """
    if isinstance(sweep, dict):
        parsed = parse_sweep(sweep)
        return parsed.model_copy(update={"name": parsed.name or "sweep"}), "<sweep>", Path.cwd()
    path = find_sweep(sweep)
    source = str(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ScenarioError(source, "", f"cannot read: {exc.strerror}") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ScenarioError(source, "", f"not valid YAML: {exc}") from None
    parsed = parse_sweep(data, source)
    if parsed.name is None:
        parsed = parsed.model_copy(update={"name": path.stem})
    return parsed, source, path.parent


# --- points ----------------------------------------------------------------------------------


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


def _is_number(v: Any) -> bool:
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
        numeric = [float(v) for v in columns[0]] if len(members) == 1 and all(map(_is_number, columns[0])) else None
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
    :data:`CODE_PACKAGES` and this one, sorted."""
    import importlib

    files: set[Path] = {Path(__file__)}
    for name in CODE_PACKAGES:
        for folder in importlib.import_module(name).__path__:
            files.update(Path(folder).rglob("*.py"))
    return sorted(files)


def code_fingerprint(read: Callable[[Path], bytes] = Path.read_bytes) -> str:
    """SHA-256 (first 16 hex digits) of :func:`code_sources` (names and contents).

    ``read`` reads a file's bytes (a test passes one that changes a file without touching the disk).
    """
    from quadsim.learning.key import digest

    return digest(code_sources(), read)[:16]


def point_key(scenario: Scenario, code: str, read: Callable[[Path], bytes] = Path.read_bytes) -> str:
    """A point's key: SHA-256 (first 16 hex digits) of its resolved scenario, the code fingerprint
    (:func:`code_fingerprint`) and the bytes of the model files it is composed from."""
    from quadsim.learning.key import digest, model_files

    text = json.dumps(
        {"scenario": scenario.resolved(), "code": code, "models": digest(model_files(scenario), read)},
        sort_keys=True,
        separators=(",", ":"),
    )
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
    from quadsim.scenario import load_scenario

    base = _base_path(sweep.base, folder)
    points = expand_points(sweep, axes)
    code = code_fingerprint() if code is None else code
    for p in points:
        try:
            p.scenario = load_scenario(base, p.overrides)
        except ScenarioError as exc:
            origin = _culprit(exc.field, p)
            if origin is None:
                raise ScenarioError(source, "base", str(exc)) from None
            what = ", ".join(f"{k}={value_label(v, 40)}" for k, v in p.values.items()) or "the fixed overrides"
            raise ScenarioError(source, origin, f"point {p.index} ({what}): {exc.field}: {exc.message}") from None
        p.key, p.code = point_key(p.scenario, code), code
    return points


# --- one point -------------------------------------------------------------------------------


def fly_point(scenario: Scenario, policies: PolicySet | None) -> dict[str, Any]:
    """The default point function: fly the scenario (no files written) and return its ``metrics.json``."""
    from quadsim.output.metrics import compute_metrics
    from quadsim.run import fly as execute

    return compute_metrics(scenario, execute(scenario, policies=policies))


def _json_text(value: Any) -> str | None:
    return None if value is None else json.dumps(value, sort_keys=True, default=str)


def _per_quad_summary(values: list | None) -> tuple[float | None, float | None]:
    """(largest, mean) of the quadrotors' values that are there; None if none is."""
    present = [float(v) for v in values or [] if v is not None]
    if not present:
        return None, None
    arr = np.array(present)
    return float(np.max(arr)), float(np.mean(arr))


def _number_list(v: Any) -> bool:
    return isinstance(v, list) and any(_is_number(x) for x in v) and all(x is None or _is_number(x) for x in v)


def flatten_metrics(metrics: dict[str, Any]) -> dict[str, Any]:
    """A ``metrics.json`` dict as flat row columns (see the module's docstring)."""
    row: dict[str, Any] = {}
    for k, v in metrics.items():
        if k == "wall_time_s":
            row["sim_wall_time_s"] = v
        elif k == "fault_feasibility":
            row["fault_all_attainable"] = all(f["attainable"] for f in v) if v else None
            row["fault_min_margin_fraction"] = min(f["margin_fraction"] for f in v) if v else None
            row[k] = _json_text(v)
        elif k == "fault_detection":
            faults = (v or {}).get("faults", [])
            delays = [f.get("detection_delay_s") for f in faults]
            row["detection_all_detected"] = None if v is None else all(f.get("detected") for f in faults)
            row["detection_worst_delay_s"] = max(delays) if delays and None not in delays else None
            row["detection_false_alarms"] = None if v is None else v.get("n_false_detections")
            row[k] = _json_text(v)
        elif k in PER_QUAD_METRICS or _number_list(v):
            row[f"worst_{k}"], row[f"mean_{k}"] = _per_quad_summary(v)
            row[k] = None if v is None else [None if x is None else float(x) for x in v]
        elif isinstance(v, (dict, list)):
            row[k] = _json_text(v)
        else:
            row[k] = v
    return row


def _swept_columns(values: dict[str, Any]) -> dict[str, Any]:
    """Swept values as table cells: scalars as they are, lists and mappings as JSON text."""
    return {k: (v if v is None or isinstance(v, (bool, int, float, str)) else _json_text(v)) for k, v in values.items()}


def _head(point: Point, status: str) -> dict[str, Any]:
    return {"index": point.index, "key": point.key, "status": status, **_swept_columns(point.values)}


def evaluate_point(
    payload: dict[str, Any],
    policies: PolicySet | None,
    point_fn: Callable[[Scenario, PolicySet | None], dict[str, Any]] | None = None,
    retries: int = DEFAULT_RETRIES,
) -> dict[str, Any]:
    """Fly one point (on a worker or in-process) and return its row; tries ``1 + retries`` times.

    Parameters
    ----------
    payload : ``{"point": Point}`` (the point with its scenario)
    policies : the point's policies, or None for the model's (resolved here)
    point_fn : ``(scenario, policies) -> metrics``; default :func:`fly_point`
    retries : how many more times a point that raises is tried

    Returns
    -------
    dict
        The row: status ``ok`` or ``diverged`` with the flattened metrics, or ``failed``
        with ``error`` (the exception's last traceback line, the full traceback in ``traceback``).
    """
    point: Point = payload["point"]
    fn = fly_point if point_fn is None else point_fn
    start = time.perf_counter()
    error = trace = None
    for attempt in range(1, retries + 2):
        try:
            metrics = fn(point.scenario, policies)
        except Exception as exc:  # noqa: BLE001 - any failure of a point is recorded, not raised
            error = f"{type(exc).__name__}: {exc}"
            trace = traceback.format_exc()
            continue
        row = _head(point, "diverged" if metrics.get("diverged") else "ok")
        row.update(flatten_metrics(metrics))
        row.update(_head(point, row["status"]))  # the point's own columns win over a metric of the same name
        row.update(code=point.code, wall_time_s=time.perf_counter() - start, attempts=attempt, error=None)
        return row
    row = _head(point, "failed")
    row.update(code=point.code, wall_time_s=time.perf_counter() - start, attempts=retries + 1, error=error, traceback=trace)
    return row


def _failed_row(point: Point, exc: BaseException) -> dict[str, Any]:
    """The row of a point whose task was lost (its worker kept dying, or Dask gave up)."""
    row = _head(point, "failed")
    row.update(code=point.code, wall_time_s=None, attempts=None, error=f"{type(exc).__name__}: {exc}", traceback=None)
    return row


def point_file(out_dir: Path, key: str) -> Path:
    """``OUT/points/<key>.json``."""
    return Path(out_dir) / "points" / f"{key}.json"


def _read_row(path: Path) -> dict[str, Any] | None:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


# --- policies ---------------------------------------------------------------------------------


def _learned(scenario: Scenario) -> bool:
    c = scenario.controller
    return not (c.name == "model_based" or c.policy == "model")


def policy_groups(
    points: list[Point], progress: bool = False, cache: CacheSettings | None = None
) -> tuple[dict[str, PolicySet], dict[int, str | None]]:
    """Resolve the learned policies once per learning configuration, in the driver.

    Returns
    -------
    (groups, by_point)
        ``groups``: learning key (with the policy file, if any) → PolicySet; ``by_point``:
        point index → its group, or None for the model's policies (cheap: each worker
        computes them).
    """
    from quadsim.learning.key import learning_key
    from quadsim.run import resolve_policies

    groups: dict[str, PolicySet] = {}
    by_point: dict[int, str | None] = {}
    for p in points:
        if not _learned(p.scenario):
            by_point[p.index] = None
            continue
        group = f"{learning_key(p.scenario)}:{p.scenario.controller.policy_path or ''}"
        if group not in groups:
            groups[group] = resolve_policies(p.scenario, progress=progress, cache=cache)
        by_point[p.index] = group
    return groups, by_point


# --- running ----------------------------------------------------------------------------------


def default_workers() -> int:
    """One worker per core this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def _ignore_sigint() -> None:
    """On a worker: leave Ctrl-C to the driver (it cancels the points and closes the cluster)."""
    import signal
    import threading

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)


def _start_client(workers: int | None, scheduler: str | None, n_pending: int):
    """A Dask client: on the scheduler at ``scheduler``, else on an embedded LocalCluster (also returned)."""
    import logging

    from dask.distributed import Client, LocalCluster

    if scheduler is not None:
        try:
            return Client(scheduler, timeout="20s"), None
        except (OSError, TimeoutError) as exc:
            raise ScenarioError("--scheduler", scheduler, f"cannot connect: {exc}") from None
    n = max(1, min(default_workers() if workers is None else workers, n_pending))
    env = {"MUJOCO_GL": os.environ.get("MUJOCO_GL", "disable")}
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None, silence_logs=logging.ERROR, env=env)
    client = Client(cluster)
    try:
        client.run(_ignore_sigint)
    except Exception:  # noqa: BLE001 - only a nicety
        pass
    return client, cluster


def call_point(
    payload: dict[str, Any], policies: PolicySet | None, point_fn: Callable[[Scenario, PolicySet | None], Any] | None = None
) -> Any:
    """A task that flies one point with ``point_fn`` (default :func:`fly_point`) and returns what it returns.

    Unlike :func:`evaluate_point` it neither retries nor records a failure: an exception reaches
    the driver (``compare`` and ``envelope`` stop on it, as a sequential loop would).
    """
    return (fly_point if point_fn is None else point_fn)(payload["point"].scenario, policies)


def dispatch(
    jobs: list[Point],
    task: Callable[[dict[str, Any], PolicySet | None], Any],
    record: Callable[[Point, Any], None],
    groups: dict[str, PolicySet] | None = None,
    by_point: dict[int, str | None] | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    *,
    retries: int = 0,
    lost: Callable[[Point, BaseException], Any] | None = None,
    clock: dict[str, float] | None = None,
    name: str = "sweep",
) -> None:
    """The sweep engine: run ``task({"point": p}, policies)`` for every job, in this process or on Dask.

    Parameters
    ----------
    jobs : the points, each with its scenario
    task : ``(payload, policies) -> result``, importable by the workers (:func:`evaluate_point`
        for a sweep's rows, :func:`call_point` for a point function's own result)
    record : ``(point, result)``, called in the driver as each point finishes (completion order on Dask)
    groups : policy sets by group name, resolved in the driver; each is sent to the workers once
    by_point : point index → its group, or None for a point that resolves its own (model) policies
    workers : worker processes of an embedded ``LocalCluster`` (one thread each); None: one per
        core (at most one per job); 0: in this process, no Dask
    scheduler : address of a running ``dask scheduler`` (``workers`` is then ignored)
    retries : Dask's retries of a task that raises
    lost : ``(point, exception) -> result`` for a task that raised or was lost (a worker kept
        dying); None: the exception is raised in the driver
    clock : gets ``ready`` (``time.perf_counter()`` once the cluster is up and the policies sent)
    name : the prefix of the Dask task keys

    Raises
    ------
    ScenarioError
        For an unreachable scheduler.
    """
    groups, by_point = groups or {}, by_point or {}
    clock = {} if clock is None else clock

    def policies_of(p: Point):
        group = by_point.get(p.index)
        return None if group is None else groups[group]

    if workers == 0 and scheduler is None:
        clock["ready"] = time.perf_counter()
        for p in jobs:
            record(p, task({"point": p}, policies_of(p)))
        return
    _dispatch_on_dask(jobs, task, record, groups, by_point, workers, scheduler, retries, lost, clock, name)


def _dispatch_on_dask(jobs, task, record, groups, by_point, workers, scheduler, retries, lost, clock, name) -> None:
    import logging
    import uuid

    from dask.distributed import as_completed

    # Dask's INFO lines reach the terminal through the root logger when another library set one up
    # (absl does): quiet them for the sweep (silence_logs only mutes Dask's own handler)
    dask_logger = logging.getLogger("distributed")
    level = dask_logger.level
    dask_logger.setLevel(logging.ERROR)
    try:
        client, cluster = _start_client(workers, scheduler, len(jobs))
    except BaseException:
        dask_logger.setLevel(level)
        raise
    futures: dict[Any, Point] = {}
    try:
        shared = {g: client.scatter(ps, broadcast=True) for g, ps in groups.items()}
        clock["ready"] = time.perf_counter()
        run = uuid.uuid4().hex[:8]
        for p in jobs:
            group = by_point.get(p.index)
            fut = client.submit(
                task,
                {"point": p},
                None if group is None else shared[group],
                key=f"{name}-{run}-{p.index}-{p.key}",
                pure=False,
                retries=retries,
            )
            futures[fut] = p
        for fut in as_completed(list(futures)):
            p = futures.pop(fut)
            try:
                result = fut.result()
            except Exception as exc:  # a lost task (KilledWorker, …) fails its point only, if `lost` says how
                if lost is None:
                    raise
                result = lost(p, exc)
            # let go of the result at once: a worker that dies later must not make Dask fly this point again
            fut.release()
            record(p, result)
    finally:
        try:
            client.cancel([f for f in futures if not f.done()])
            client.close()
            if cluster is not None:
                cluster.close()
        finally:
            dask_logger.setLevel(level)


def run_sweep(
    sweep_path_or_dict: str | Path | dict,
    out_dir: str | Path,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: bool = True,
    cache: CacheSettings | None = None,
    *,
    point_fn: Callable[[Scenario, PolicySet | None], dict[str, Any]] | None = None,
    figures: bool = True,
) -> dict[str, Any]:
    """Run a sweep: every point not yet on disk, then the tables, ``sweep.md`` and figures.

    Parameters
    ----------
    sweep_path_or_dict : a sweep file (a path, or a shipped sweep's name) or its dict
    out_dir : OUT; point rows go to ``OUT/points/<key>.json``
    workers : worker processes of an embedded Dask ``LocalCluster`` (one thread each);
        None: one per core; 0: in this process, no Dask (for debugging)
    scheduler : address of a running ``dask scheduler`` to use instead (``workers`` is then ignored)
    progress : a progress bar over the points (and learning's)
    cache : where learned policies are cached (default :class:`~quadsim.learning.cache.CacheSettings`)
    point_fn : ``(scenario, policies) -> metrics dict`` flown per point (default :func:`fly_point`);
        it must be importable by the workers
    figures : write the summary figures (``OUT/figures/``)

    Returns
    -------
    dict
        ``name``, ``out_dir``, ``points`` (how many), ``done`` (finished: ``ok`` + ``diverged``),
        ``ok``, ``diverged``, ``failed``, ``run_now`` (points flown by this call), ``reused``
        (found on disk), ``missing`` (not done when interrupted), ``interrupted``,
        ``wall_time_s`` (this call), ``startup_s`` (starting the Dask cluster), ``dispatch_s``
        (flying the points), ``points_per_second`` (``run_now / dispatch_s``), ``rows`` (as in
        the tables, point order), ``files``, ``summary`` (the one-line summary).

    Raises
    ------
    ScenarioError
        For a bad sweep file, base scenario or point (nothing is written), or an unreachable scheduler.
    """
    start = time.perf_counter()
    sweep, source, folder = read_sweep(sweep_path_or_dict)
    if workers is not None and workers < 0:
        raise ScenarioError(source, "--workers", f"must be ≥ 0 (0: in this process), got {workers}")
    axes = expand_axes(sweep)
    points = build_points(sweep, source, folder, axes)
    out_dir = Path(out_dir)
    unique: dict[str, Point] = {}
    for p in points:
        unique.setdefault(p.key, p)
    todo = []
    for key, p in unique.items():
        row = _read_row(point_file(out_dir, key)) if point_file(out_dir, key).is_file() else None
        if row is None or row.get("status") == "failed" or row.get("code") != p.code:
            todo.append(p)
    groups, by_point = policy_groups(todo, progress=progress, cache=cache)

    counter = {"run_now": 0}
    clock = {"start": time.perf_counter()}
    interrupted = False
    with Progress(len(todo), f"sweep {sweep.name}", "point", enabled=progress, leave=True) as bar:

        def record(p: Point, row: dict[str, Any]) -> None:
            write_json(point_file(out_dir, p.key), row)
            counter["run_now"] += 1
            bar.update()

        try:
            if todo:
                task = partial(evaluate_point, point_fn=point_fn, retries=sweep.retries)
                dispatch(
                    todo,
                    task,
                    record,
                    groups,
                    by_point,
                    workers,
                    scheduler,
                    retries=sweep.retries,
                    lost=_failed_row,
                    clock=clock,
                    name="sweep",
                )
        except KeyboardInterrupt:
            interrupted = True
    end = time.perf_counter()
    ready = clock.get("ready", clock["start"])
    timing = {"startup_s": ready - clock["start"], "dispatch_s": end - ready}

    rows = collect_rows(points, out_dir)
    summary = _summary(sweep, out_dir, points, rows, counter["run_now"], len(unique) - len(todo), interrupted, timing)
    summary["files"] = write_results(sweep, axes, points, rows, summary, out_dir, start, figures)
    summary["wall_time_s"] = time.perf_counter() - start
    summary["summary"] = summary_line(summary)
    return summary


def collect_rows(points: list[Point], out_dir: Path) -> list[dict[str, Any]]:
    """The rows of the points that are on disk, point order; index and swept values are the current sweep's."""
    rows = []
    for p in points:
        row = _read_row(point_file(out_dir, p.key))
        if row is None:
            continue
        row.pop("traceback", None)
        row.update(_head(p, row.get("status", "failed")))
        rows.append(row)
    return _uniform_columns(rows)


def _uniform_columns(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Rows whose every column holds one kind of value: a column that mixes JSON text with lists or
    mappings (a metric written as a list in one row, as JSON text in another) becomes JSON text throughout."""
    for col in _columns(rows):
        values = [r[col] for r in rows if r.get(col) is not None]
        if any(isinstance(v, str) for v in values) and any(isinstance(v, (list, dict)) for v in values):
            for r in rows:
                if isinstance(r.get(col), (list, dict)):
                    r[col] = _json_text(r[col])
    return rows


def _summary(sweep, out_dir, points, rows, run_now, reused, interrupted, timing) -> dict[str, Any]:
    count = {s: sum(r["status"] == s for r in rows) for s in ("ok", "diverged", "failed")}
    return {
        "name": sweep.name or "sweep",
        "out_dir": str(out_dir),
        "points": len(points),
        "done": count["ok"] + count["diverged"],
        **count,
        "run_now": run_now,
        "reused": reused,
        "missing": len(points) - len(rows),
        "interrupted": interrupted,
        "wall_time_s": None,
        **timing,
        "points_per_second": run_now / timing["dispatch_s"] if run_now and timing["dispatch_s"] > 0 else None,
        "rows": rows,
    }


def summary_line(s: dict[str, Any]) -> str:
    """``sweep NAME: 44/44 points done (2 diverged), 0 failed; 40 flown, 4 reused; 61.2 s, 0.71 points/s``."""
    pps = "-" if s["points_per_second"] is None else f"{s['points_per_second']:.3g}"
    text = (
        f"sweep {s['name']}: {s['done']}/{s['points']} points done ({s['diverged']} diverged), {s['failed']} failed; "
        f"{s['run_now']} flown, {s['reused']} reused; {s['wall_time_s']:.1f} s, {pps} points/s"
    )
    if s["interrupted"]:
        text += f"; INTERRUPTED with {s['missing']} not done (run it again to resume)"
    return text


# --- outputs -----------------------------------------------------------------------------------


def _columns(rows: list[dict[str, Any]]) -> list[str]:
    cols: dict[str, None] = {}
    for r in rows:
        cols.update(dict.fromkeys(r))
    tail = [c for c in ("wall_time_s", "attempts", "error") if c in cols]
    return [c for c in cols if c not in tail] + tail


def _arrow_column(values: list[Any]):
    import pyarrow as pa

    try:
        return pa.array(values)
    except (pa.ArrowInvalid, pa.ArrowTypeError, TypeError, OverflowError):
        return pa.array([v if v is None or isinstance(v, str) else _json_text(v) for v in values], type=pa.string())


def write_parquet(path: Path, rows: list[dict[str, Any]]) -> None:
    """The rows as a Parquet file (written whole or not at all)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    cols = _columns(rows)
    table = pa.table({c: _arrow_column([r.get(c) for r in rows]) for c in cols}) if cols else pa.table({})
    with atomic_path(path, suffix=".parquet") as tmp:
        pq.write_table(table, str(tmp))


def _csv_cell(v: Any) -> Any:
    if v is None:
        return ""
    if isinstance(v, (list, dict)):
        return _json_text(v)
    if isinstance(v, bool):
        return "true" if v else "false"
    return v


def write_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    """The rows as CSV (lists as JSON text, empty for None)."""
    buf = io.StringIO()
    cols = _columns(rows)
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for r in rows:
        w.writerow([_csv_cell(r.get(c)) for c in cols])
    write_text(path, buf.getvalue())


def _cell_of(rows_by_index: dict[int, dict], points: list[Point], a: int | None, b: int | None):
    """Points grouped by their positions on axes a and b (None: one group)."""
    cells: dict[tuple[int, int], list[dict]] = {}
    for p in points:
        row = rows_by_index.get(p.index)
        if row is None:
            continue
        i = p.axis_index[a] if a is not None else 0
        j = p.axis_index[b] if b is not None else 0
        cells.setdefault((i, j), []).append(row)
    return cells


def _worst(rows: list[dict]) -> tuple[str, float | None]:
    """A cell's verdict: ``div`` (any diverged), ``failed`` (any failed), ``value`` (the worst RMS), ``none``."""
    if any(r["status"] == "diverged" for r in rows):
        return "div", None
    values = [r.get(RANK_METRIC) for r in rows if r["status"] == "ok" and r.get(RANK_METRIC) is not None]
    if values:
        return "value", float(max(values))
    return ("failed" if any(r["status"] == "failed" for r in rows) else "none"), None


def _grid(axes: list[AxisInfo]) -> tuple[int | None, int | None, list[str], list[str], str, str]:
    a = 0 if len(axes) > 0 else None
    b = 1 if len(axes) > 1 else None
    ylabels = axes[0].labels if a is not None else ["all"]
    xlabels = axes[1].labels if b is not None else ["all"]
    return a, b, ylabels, xlabels, axes[0].label if a is not None else "", axes[1].label if b is not None else ""


def _fmt(v: float | None, spec: str = ".4g") -> str:
    return "-" if v is None else format(v, spec)


def pivot_lines(axes: list[AxisInfo], points: list[Point], rows: list[dict]) -> list[str]:
    """A Markdown table of the worst post-fault RMS over the first two axes (the worst over the other axes)."""
    a, b, ylabels, xlabels, ylab, xlab = _grid(axes)
    cells = _cell_of({r["index"]: r for r in rows}, points, a, b)
    head = f"{ylab or '-'} \\ {xlab or '-'}"
    lines = ["| " + head + " | " + " | ".join(xlabels) + " |", "|---" * (len(xlabels) + 1) + "|"]
    for i, yl in enumerate(ylabels):
        out = []
        for j in range(len(xlabels)):
            kind, value = _worst(cells.get((i, j), []))
            out.append({"div": "div", "failed": "failed", "none": "-", "value": _fmt(value)}[kind])
        lines.append(f"| {yl} | " + " | ".join(out) + " |")
    return lines


def _point_table(rows: list[dict], paths: list[str]) -> list[str]:
    lines = [
        "| index | " + " | ".join(paths) + " | status | worst post-fault RMS [m] | worst max error [m] | diverged at [s] |",
        "|---" * (len(paths) + 5) + "|",
    ]
    for r in rows:
        vals = " | ".join(value_label(r.get(p), 40) for p in paths)
        lines.append(
            f"| {r['index']} | {vals}{' | ' if paths else ''}{r['status']} | {_fmt(r.get(RANK_METRIC))} | "
            f"{_fmt(r.get('worst_max_error_post_fault_m'))} | {_fmt(r.get('diverged_at_s'), '.3f')} |"
        )
    return lines


def best_and_worst(rows: list[dict], n: int = 5) -> tuple[list[dict], list[dict]]:
    """The ``n`` best (smallest worst post-fault RMS, not diverged) and ``n`` worst points (diverged first, earliest first)."""
    ranked = sorted((r for r in rows if r["status"] == "ok" and r.get(RANK_METRIC) is not None), key=lambda r: r[RANK_METRIC])
    diverged = sorted((r for r in rows if r["status"] == "diverged"), key=lambda r: r.get("diverged_at_s") or 0.0)
    worst = (diverged + ranked[::-1])[:n]
    return ranked[:n], worst


def sweep_markdown(sweep: Sweep, axes: list[AxisInfo], points: list[Point], rows: list[dict], s: dict[str, Any], figures) -> str:
    """``sweep.md``: counts and speed, the best and worst points, the pivot, failures, figures."""
    paths = [p for a in axes for p in a.paths]
    pps = "-" if s["points_per_second"] is None else f"{s['points_per_second']:.3g}"
    lines = [
        f"# Sweep: {s['name']}",
        "",
        f"Base scenario `{sweep.base}`" + (f" with {', '.join(f'`{x}`' for x in sweep.set)}" if sweep.set else "") + ".",
        "Axes: " + ("; ".join(f"`{a.label}` ({len(a.settings)} values)" for a in axes) if axes else "none (one point)") + ".",
        "",
        "| points | done | ok | diverged | failed | not done | flown now | reused | wall time [s] | points/s |",
        "|---|---|---|---|---|---|---|---|---|---|",
        f"| {s['points']} | {s['done']} | {s['ok']} | {s['diverged']} | {s['failed']} | {s['missing']} | {s['run_now']} "
        f"| {s['reused']} | {s['wall_time_s']:.1f} | {pps} |",
        "",
    ]
    if s["interrupted"]:
        lines += ["**Interrupted**: run the same command again to fly the points not done.", ""]
    best, worst = best_and_worst(rows)
    lines += ["## Best points (smallest worst post-fault RMS)", ""]
    lines += _point_table(best, paths) if best else ["No finished point has a post-fault RMS."]
    lines += ["", "## Worst points (diverged first)", ""]
    lines += _point_table(worst, paths) if worst else ["No finished point."]
    lines += [
        "",
        "## Worst post-fault RMS [m] over the first two axes",
        "",
        "The largest per-quadrotor RMS over [t_s + 2 s, end]; per cell the worst over the other axes; "
        "`div`: a point of the cell diverged; `-`: no post-fault window.",
        "",
    ]
    lines += pivot_lines(axes, points, rows)
    failed = [r for r in rows if r["status"] == "failed"]
    if failed:
        lines += ["", "## Failed points", ""]
        lines += [f"- point {r['index']} (`{r['key']}`): {r.get('error')}" for r in failed]
    if figures:
        lines += ["", "## Figures", ""]
        lines += [f"![]({f})" for f in figures]
    return "\n".join(lines) + "\n"


def _matrix(axes, points, rows):
    a, b, ylabels, xlabels, ylab, xlab = _grid(axes)
    cells = _cell_of({r["index"]: r for r in rows}, points, a, b)
    return cells, ylabels, xlabels, ylab, xlab


def heatmap_figure(axes: list[AxisInfo], points: list[Point], rows: list[dict], path: Path) -> Path:
    """Worst post-fault RMS over the first two axes, log colour scale; × = diverged, ! = failed, blank = none."""
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm

    from quadsim.output.figures import save  # selects Agg

    cells, ylabels, xlabels, ylab, xlab = _matrix(axes, points, rows)
    data = np.full((len(ylabels), len(xlabels)), np.nan)
    marks = {}
    for (i, j), rs in cells.items():
        kind, value = _worst(rs)
        if kind == "value":
            data[i, j] = value
        else:
            marks[(i, j)] = {"div": "×", "failed": "!", "none": ""}[kind]
    positive = data[np.isfinite(data) & (data > 0)]
    fig, ax = plt.subplots(figsize=(max(4.5, 0.7 * len(xlabels) + 2.5), max(3.0, 0.45 * len(ylabels) + 1.5)))
    norm = LogNorm(vmin=positive.min(), vmax=max(positive.max(), positive.min() * 1.0001)) if positive.size else None
    masked = np.ma.masked_invalid(np.where(data > 0, data, np.nan))
    im = ax.imshow(masked, norm=norm, cmap="viridis", aspect="auto", origin="upper")
    for (i, j), m in marks.items():
        if m:
            ax.add_patch(plt.Rectangle((j - 0.5, i - 0.5), 1, 1, color="0.75" if m == "×" else "mistyrose"))
            ax.text(j, i, m, ha="center", va="center", color="tab:red", fontsize=13, fontweight="bold")
    if data.size <= 200 and norm is not None:
        for i, j in zip(*np.nonzero(np.isfinite(data) & (data > 0))):
            dark = norm(data[i, j]) < 0.6  # viridis: light text on the dark end
            ax.text(j, i, f"{data[i, j]:.2g}", ha="center", va="center", fontsize=7, color="white" if dark else "black")
    if norm is not None:
        fig.colorbar(im, ax=ax, label="worst post-fault RMS [m]")
    _label_grid(ax, xlabels, ylabels, xlab, ylab)
    ax.set_title("Worst post-fault RMS (×: diverged, !: failed)", fontsize=10)
    return save(fig, path)


def _label_grid(ax, xlabels: list[str], ylabels: list[str], xlab: str, ylab: str) -> None:
    """Ticks and axis names of a map over two axes (long value lists slanted)."""
    slant = len(xlabels) > 4
    ax.set_xticks(range(len(xlabels)), xlabels, rotation=45 if slant else 0, ha="right" if slant else "center")
    ax.set_yticks(range(len(ylabels)), ylabels)
    ax.set_xlabel(xlab)
    ax.set_ylabel(ylab)


def _group_axis(axes: list[AxisInfo]) -> int | None:
    """The axis whose values are the curves: a ``controller.name`` axis, else the second axis (up to 8 values)."""
    for k, a in enumerate(axes[1:], start=1):
        if "controller.name" in a.paths:
            return k
    return 1 if len(axes) > 1 and len(axes[1].settings) <= 8 else None


def curves_figure(axes: list[AxisInfo], points: list[Point], rows: list[dict], path: Path) -> Path:
    """Worst post-fault RMS against the first axis, one line per value of the group axis; × on top = diverged."""
    import matplotlib.pyplot as plt

    from quadsim.experiments.compare import CONTROLLER_COLOURS
    from quadsim.output.figures import save  # selects Agg

    fig, ax = plt.subplots(figsize=(7, 4.5))
    if not axes:
        ax.text(0.5, 0.5, "no axes: one point", ha="center", va="center", transform=ax.transAxes)
        return save(fig, path)
    g = _group_axis(axes)
    first = axes[0]
    xs = first.numeric if first.numeric is not None else list(range(len(first.settings)))
    cells = _cell_of({r["index"]: r for r in rows}, points, 0, g)
    n_groups = len(axes[g].settings) if g is not None else 1
    top = ax.get_xaxis_transform()
    plotted = False
    for j in range(n_groups):
        label = axes[g].labels[j] if g is not None else "worst over all points"
        colour = CONTROLLER_COLOURS.get(label) if g is not None and "controller.name" in axes[g].paths else None
        x_ok, y_ok, x_div = [], [], []
        for i, x in enumerate(xs):
            kind, value = _worst(cells.get((i, j), []))
            if kind == "value" and value > 0:
                x_ok.append(x)
                y_ok.append(value)
            elif kind == "div":
                x_div.append(x)
        (line,) = ax.plot(x_ok, y_ok, marker="o", ms=4, lw=1.2, color=colour, label=label)
        # stacked, so that two curves diverging at the same x both show
        ax.plot(x_div, np.full(len(x_div), 0.96 - 0.04 * j), "x", color=line.get_color(), ms=8, mew=2, transform=top)
        plotted = plotted or bool(y_ok)
    if plotted:
        ax.set_yscale("log")
    if first.numeric is None:
        ax.set_xticks(xs, first.labels, rotation=30, ha="right")
    ax.set_xlabel(first.label)
    ax.set_ylabel("worst post-fault RMS error [m]")
    ax.set_title("Worst post-fault RMS (× on top: diverged)" + (f"; lines: {axes[g].label}" if g is not None else ""), fontsize=10)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8, loc="best")
    return save(fig, path)


def divergence_figure(axes: list[AxisInfo], points: list[Point], rows: list[dict], path: Path) -> Path:
    """The fraction of diverged points per cell of the first two axes (text: diverged/finished and the
    earliest divergence time; ! = a point failed)."""
    import matplotlib.pyplot as plt

    from quadsim.output.figures import save  # selects Agg

    cells, ylabels, xlabels, ylab, xlab = _matrix(axes, points, rows)
    frac = np.full((len(ylabels), len(xlabels)), np.nan)
    fig, ax = plt.subplots(figsize=(max(4.5, 0.7 * len(xlabels) + 2.5), max(3.0, 0.45 * len(ylabels) + 1.5)))
    for (i, j), rs in cells.items():
        finished = [r for r in rs if r["status"] != "failed"]
        n_div = sum(r["status"] == "diverged" for r in finished)
        if finished:
            frac[i, j] = n_div / len(finished)
        text = f"{n_div}/{len(finished)}" + ("!" if len(finished) < len(rs) else "")
        times = [r["diverged_at_s"] for r in finished if r["status"] == "diverged" and r.get("diverged_at_s") is not None]
        if times:
            text += f"\nfrom {min(times):.3g} s"
        dark = finished and n_div / len(finished) > 0.5
        ax.text(j, i, text, ha="center", va="center", fontsize=7, color="white" if dark else "black")
    im = ax.imshow(np.ma.masked_invalid(frac), cmap="Reds", vmin=0.0, vmax=1.0, aspect="auto", origin="upper")
    fig.colorbar(im, ax=ax, label="fraction diverged")
    _label_grid(ax, xlabels, ylabels, xlab, ylab)
    ax.set_title("Diverged points (diverged/finished, earliest time; !: a point failed)", fontsize=10)
    return save(fig, path)


def write_results(
    sweep: Sweep,
    axes: list[AxisInfo],
    points: list[Point],
    rows: list[dict],
    s: dict,
    out_dir: Path,
    start: float,
    figures: bool = True,
) -> dict[str, str]:
    """Write ``results.parquet``, ``results.csv``, ``sweep.yaml``, the figures and ``sweep.md``; return their paths.

    ``start`` is when the sweep began (``time.perf_counter()``): ``sweep.md`` gives the wall time up to itself.
    """
    out_dir = Path(out_dir)
    files = {}
    write_parquet(out_dir / "results.parquet", rows)
    write_csv(out_dir / "results.csv", rows)
    write_yaml(out_dir / "sweep.yaml", sweep.model_dump(mode="json"))
    written = []
    if rows and figures:
        for name, fn in (("heatmap", heatmap_figure), ("curves", curves_figure), ("divergence", divergence_figure)):
            leaf = {"heatmap": "heatmap_worst_rms.png", "curves": "curves_worst_rms.png", "divergence": "divergence.png"}[name]
            fn(axes, points, rows, out_dir / "figures" / leaf)
            written.append(f"figures/{leaf}")
            files[name] = str(out_dir / "figures" / leaf)
    s = dict(s, wall_time_s=time.perf_counter() - start)
    write_text(out_dir / "sweep.md", sweep_markdown(sweep, axes, points, rows, s, written))
    files.update(
        parquet=str(out_dir / "results.parquet"),
        csv=str(out_dir / "results.csv"),
        markdown=str(out_dir / "sweep.md"),
        sweep=str(out_dir / "sweep.yaml"),
        points=str(out_dir / "points"),
    )
    return files
