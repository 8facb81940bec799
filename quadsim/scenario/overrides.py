"""Raw scenario dicts: sections merged onto their defaults, and ``--set key.path=value`` overrides."""

from __future__ import annotations

from typing import Any

import yaml
from pydantic import BaseModel

from quadsim.errors import ScenarioError


def merge_defaults(model: type[BaseModel], data: Any) -> Any:
    """``data`` with every section that has a default model filled in from that default.

    A file that writes ``controller: {position: {alpha: 0.05}}`` keeps the default ``Q``
    and ``R`` of ``controller.position``, as ``--set controller.position.alpha=0.05``
    does.  Only sections whose default is a model are merged; lists (``faults``) and
    scalars are taken as written.  Unknown keys are kept, so validation still names them.
    """
    if not isinstance(data, dict):
        return data
    merged = dict(data)
    for name, field in model.model_fields.items():
        default = field.default
        sub = _model_type(field.annotation)
        if sub is None or name not in merged or not isinstance(merged[name], dict):
            continue
        base = default.model_dump(mode="json") if isinstance(default, BaseModel) else {}
        merged[name] = merge_defaults(sub, _deep_merge(base, merged[name]))
    return merged


def _model_type(annotation: Any) -> type[BaseModel] | None:
    return annotation if isinstance(annotation, type) and issubclass(annotation, BaseModel) else None


def _deep_merge(base: dict, top: dict) -> dict:
    out = dict(base)
    for k, v in top.items():
        out[k] = _deep_merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def apply_overrides(data: dict, overrides: list[str], source: str) -> dict:
    """Apply ``key.path=value`` overrides (value parsed as YAML) to a raw scenario dict."""
    for item in overrides:
        if "=" not in item:
            raise ScenarioError(source, item, "an override must look like key.path=value")
        path, raw = item.split("=", 1)
        try:
            value = yaml.safe_load(raw)
        except yaml.YAMLError as exc:
            raise ScenarioError(source, path, f"value is not valid YAML: {exc}") from None
        keys = path.strip().split(".")
        node: Any = data
        for depth, key in enumerate(keys[:-1]):
            node = _child(node, key, ".".join(keys[: depth + 1]), source, create=True)
        last = keys[-1]
        if isinstance(node, list):
            idx = _index(last, node, path, source)
            node[idx] = value
        elif isinstance(node, dict):
            node[last] = value
        else:
            raise ScenarioError(source, path, "cannot set a field inside a scalar")
    return data


def _index(key: str, node: list, path: str, source: str) -> int:
    """The 0-based position of a 1-based list index typed in a path (``faults.1`` is the first fault)."""
    if not key.isdigit() or not 1 <= int(key) <= len(node):
        raise ScenarioError(source, path, f"'{key}' is not an index of a list of {len(node)} (indices count from 1)")
    return int(key) - 1


def _child(node: Any, key: str, path: str, source: str, create: bool) -> Any:
    if isinstance(node, list):
        return node[_index(key, node, path, source)]
    if isinstance(node, dict):
        if key not in node or node[key] is None:
            if not create:
                raise ScenarioError(source, path, "no such field")
            node[key] = {}
        return node[key]
    raise ScenarioError(source, path, "cannot descend into a scalar")
