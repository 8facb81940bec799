"""Documentation tables generated from the code: the scenario schema and the log arrays.

``python -m quadsim.scenario.doc --write docs/scenario.md docs/outputs.md`` refreshes
the blocks between the ``<!-- schema-table:… -->`` and ``<!-- log-table:… -->``
markers; a test checks the docs are up to date.
"""

from __future__ import annotations

import re

from pydantic import BaseModel

from quadsim.atomic import write_text
from quadsim.scenario.schema import Scenario, nested_model
from quadsim.sim.log import LOG_FIELDS

_BOUND = re.compile(r"Annotated\[(\w+), FieldInfo\([^\]]*metadata=\[(Gt|Ge|Lt|Le)\(\w+=([^)]+)\)\]\)\]")
_SYMBOL = {"Gt": ">", "Ge": "≥", "Lt": "<", "Le": "≤"}


def _type_name(annotation) -> str:
    text = _BOUND.sub(lambda m: f"{m.group(1)} {_SYMBOL[m.group(2)]} {m.group(3)}", str(annotation))
    text = text.replace("typing.", "")
    for long, short in (("quadsim.scenario.schema.", ""), ("quadsim.scenario.", ""), ("<class '", ""), ("'>", "")):
        text = text.replace(long, short)
    return text


def field_rows(model: type[BaseModel] = Scenario, prefix: str = "", defaults=None) -> list[tuple[str, str, str, str]]:
    """(path, type, default, description) for every leaf field, depth first.

    ``defaults`` is the default instance of ``model`` where its parent has one (so the
    defaults shown are the ones in force, e.g. per learning phase).
    """
    rows = []
    for name, info in model.model_fields.items():
        path = f"{prefix}{name}"
        nested = nested_model(info.annotation)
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


def log_table() -> str:
    lines = ["| array | shape | unit | meaning |", "|---|---|---|---|"]
    for name, (shape, unit, meaning) in LOG_FIELDS.items():
        lines.append(f"| `{name}` | {shape} | {unit} | {meaning} |")
    return "\n".join(lines)


BLOCKS = {"schema-table": markdown_table, "log-table": log_table}


def refresh(text: str) -> str:
    """``text`` with every generated block replaced by its current content."""
    found = 0
    for name, make in BLOCKS.items():
        begin, end = f"<!-- {name}:begin -->", f"<!-- {name}:end -->"
        head, sep, rest = text.partition(begin)
        if not sep:
            continue
        found += 1
        _, sep2, tail = rest.partition(end)
        if not sep2:
            raise ValueError(f"README has no {end} marker")
        text = f"{head}{begin}\n{make()}\n{end}{tail}"
    if not found:
        raise ValueError("no generated-table marker (<!-- schema-table:begin --> or <!-- log-table:begin -->)")
    return text


def main(argv: list[str] | None = None) -> None:
    import argparse
    from pathlib import Path

    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--write", metavar="FILE", nargs="+", help="refresh the generated blocks of these files in place")
    args = ap.parse_args(argv)
    if args.write:
        for name in args.write:
            path = Path(name)
            write_text(path, refresh(path.read_text()))
    else:
        print(markdown_table())
        print()
        print(log_table())


if __name__ == "__main__":
    main()
