"""Reading scenarios: from a file (a path, or the name of a shipped scenario) or a dict."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml
from pydantic import ValidationError

from quadsim import resources
from quadsim.errors import ScenarioError
from quadsim.scenario.checks import check_scenario
from quadsim.scenario.overrides import apply_overrides, merge_defaults
from quadsim.scenario.schema import Scenario, allowed_keys


def find_scenario(name_or_path: str | Path) -> Path:
    """A scenario file: an existing path, or the name of a shipped scenario (``paper_triangle``)."""
    path = Path(name_or_path)
    if path.is_file():
        return path
    shipped = resources.shipped_scenario(str(name_or_path))
    return shipped if shipped is not None else path


def _format_loc(loc: tuple) -> str:
    """A field's path as a user types it in ``--set``: list positions 1-based (``faults.1.quad``)."""
    return ".".join(str(x + 1) if isinstance(x, int) else str(x) for x in loc)


def _unknown_key_message(err: dict) -> str:
    """ "unknown field", with the nearest allowed name when there is one."""
    import difflib

    key = str(err["loc"][-1])
    allowed = allowed_keys(err["loc"][:-1])
    near = difflib.get_close_matches(key, allowed, n=1, cutoff=0.6)
    return f"unknown field {key!r}" + (f" (did you mean {near[0]!r}?)" if near else "")


def parse_scenario(data: Any, source: str = "<scenario>", base_dir: str | Path | None = None) -> Scenario:
    """Validate a raw dict into a :class:`Scenario`; raise :class:`ScenarioError`.

    Sections are merged onto their defaults first (:func:`merge_defaults`).  ``base_dir``
    is the folder a relative airframe path is resolved against first (the scenario
    file's folder); shipped models are the fallback.
    """
    if not isinstance(data, dict):
        raise ScenarioError(source, "", "a scenario file must be a YAML mapping")
    data = merge_defaults(Scenario, data)
    try:
        scenario = Scenario.model_validate(data)
    except ValidationError as exc:
        errors = exc.errors()
        # an unknown key usually explains the rest (a misspelt required field): lead with it
        errors.sort(key=lambda e: e["type"] != "extra_forbidden")
        err = errors[0]
        field = _format_loc(err["loc"])
        msg = _unknown_key_message(err) if err["type"] == "extra_forbidden" else err["msg"]
        more = len(errors) - 1
        raise ScenarioError(source, field, msg + (f" (and {more} more problem{'s' * (more > 1)})" if more else "")) from None
    scenario.set_base_dir(base_dir)
    check_scenario(scenario, source)
    return scenario


def load_scenario(path: str | Path, overrides: list[str] | None = None) -> Scenario:
    """Read, override and validate a scenario file (a path, or a shipped scenario's name).

    Each ``key.path=value`` override keeps the sibling defaults.  An error caused by an
    override names the option, not the file.
    """
    given = str(path)
    path = find_scenario(path)
    # a shipped scenario is named as the user named it, not by where the package put it
    source = given if not Path(given).is_file() and path == resources.shipped_scenario(given) else str(path)
    try:
        text = path.read_text()
    except OSError as exc:
        hint = f" (shipped scenarios: {', '.join(resources.shipped_scenario_names())})" if not path.suffix else ""
        raise ScenarioError(source, "", f"cannot read: {exc.strerror}{hint}") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ScenarioError(source, "", f"not valid YAML: {exc}") from None
    if overrides and isinstance(data, dict):
        data = apply_overrides(merge_defaults(Scenario, data), overrides, source)
    try:
        return parse_scenario(data, source, base_dir=path.parent)
    except ScenarioError as exc:
        fields = (exc.field, *getattr(exc, "related", ()))
        culprit = next((c for c in (_override_for(f, overrides or []) for f in fields) if c is not None), None)
        if culprit is None:
            raise
        raise ScenarioError(f"{source} with --set {culprit}", exc.field, exc.message) from None


def _override_for(field: str, overrides: list[str]) -> str | None:
    """The last override that set ``field`` or a section above or below it."""
    for item in reversed(overrides):
        key = item.split("=", 1)[0].strip()
        if field and (field == key or field.startswith(key + ".") or key.startswith(field + ".")):
            return item
    return None
