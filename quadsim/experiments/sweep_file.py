"""The sweep file: its schema (pydantic), reading it, and finding a shipped one.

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

Any ``--set`` path works, and a value may be any YAML (a whole ``faults`` list).
"""

from __future__ import annotations

import difflib
import math
from pathlib import Path
from typing import Annotated, Any, Union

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

from quadsim import resources
from quadsim.scenario import ScenarioError

DEFAULT_RETRIES = 2
PATH_PATTERN = r"^[A-Za-z0-9_]+(\.[A-Za-z0-9_]+)*$"
SHIPPED_SWEEPS = "sweeps"


class StrictModel(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class GridAxis(StrictModel):
    """``{path: faults.1.effectiveness, values: [1.0, 0.5]}``: each value in turn."""

    path: StrictStr = Field(pattern=PATH_PATTERN, description="a `--set` path (`faults.1.effectiveness`)")
    values: list[Any] = Field(min_length=1, description="the values, any YAML (a number, a name, a whole list)")


class RandomAxis(StrictModel):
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


class ZipAxis(StrictModel):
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


class Sweep(StrictModel):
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
