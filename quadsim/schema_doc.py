"""The scenario format as a Markdown table, generated from the schema (README, "Scenario format").

``python -m quadsim.schema_doc`` prints it; a test checks the README holds every field.
"""

from __future__ import annotations

import typing

from pydantic import BaseModel

from quadsim.scenario import Scenario


def _type_name(annotation) -> str:
    text = str(annotation).replace("typing.", "")
    for long, short in (("quadsim.scenario.", ""), ("<class '", ""), ("'>", "")):
        text = text.replace(long, short)
    return text


def _nested_model(annotation):
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    for arg in typing.get_args(annotation):
        found = _nested_model(arg)
        if found is not None:
            return found
    return None


def field_rows(model: type[BaseModel] = Scenario, prefix: str = "", defaults=None) -> list[tuple[str, str, str, str]]:
    """(path, type, default, description) for every leaf field, depth first.

    ``defaults`` is the default instance of ``model`` where its parent has one (so the
    defaults shown are the ones in force, e.g. per learning phase).
    """
    rows = []
    for name, info in model.model_fields.items():
        path = f"{prefix}{name}"
        nested = _nested_model(info.annotation)
        if defaults is not None:
            value, required = getattr(defaults, name), False
        else:
            value, required = info.default, info.is_required()
        if nested is not None and "list[" in str(info.annotation):  # a list of records
            rows.append((path, "list", "required" if required else repr(value), info.description or ""))
            rows.extend(field_rows(nested, path + "[].", None))
            continue
        if nested is not None:
            rows.extend(field_rows(nested, path + ".", None if required else value))
            continue
        rows.append((path, _type_name(info.annotation), "required" if required else repr(value), info.description or ""))
    return rows


def markdown_table() -> str:
    lines = ["| field | type | default | meaning (unit) |", "|---|---|---|---|"]
    def cell(text: str) -> str:
        return text.replace("|", "\\|")

    for path, typ, default, desc in field_rows():
        lines.append(f"| `{path}` | {cell(typ)} | `{cell(default)}` | {cell(desc)} |")
    return "\n".join(lines)


if __name__ == "__main__":
    print(markdown_table())
