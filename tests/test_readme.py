"""The README stays true: generated tables are current, every command and controller is documented."""

from pathlib import Path

from quadsim.cli import build_parser
from quadsim.schema_doc import field_rows, refresh

README = (Path(__file__).resolve().parent.parent / "README.md").read_text()


def test_generated_tables_are_current():
    assert refresh(README) == README, "run: python -m quadsim.schema_doc --write README.md"


def test_every_scenario_field_is_documented():
    missing = [path for path, *_ in field_rows() if f"`{path}`" not in README]
    assert not missing


def test_every_command_and_controller_is_documented():
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    for command in sub.choices:
        assert f"quadsim {command}" in README
    for name in ("ftc", "ftc_practical", "nominal", "model_based"):
        assert f"`{name}`" in README


def test_the_two_commands_and_benchmarks_are_there():
    assert "make demo" in README and "make test" in README
    assert "## Benchmarks" in README and "real time" in README
