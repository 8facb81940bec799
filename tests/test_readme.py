"""The documentation stays true: generated tables are current, every command, field and controller
is documented, the README stays short, links resolve, and nothing cites a file outside the repository."""

import re
import subprocess
from pathlib import Path

from quadsim.cli import build_parser
from quadsim.scenario.doc import field_rows, refresh
from quadsim.scenario.schema import ControllerName

REPO = Path(__file__).resolve().parent.parent
README = (REPO / "README.md").read_text()
DOCS = REPO / "docs"
GENERATED = [DOCS / "scenario.md", DOCS / "outputs.md"]
#: private team notes that never ship: nothing in the repository may point at them
OUTSIDE = tuple(f"{stem}.md" for stem in ("PAPER", "MUJOCO", "DESIGN"))  # spelt out nowhere, not even here


def test_generated_tables_are_current():
    for page in GENERATED:
        text = page.read_text()
        assert refresh(text) == text, f"run: python -m quadsim.scenario.doc --write {' '.join(map(str, GENERATED))}"


def test_every_scenario_field_is_documented():
    scenario_doc = (DOCS / "scenario.md").read_text()
    missing = [path for path, *_ in field_rows() if f"`{path}`" not in scenario_doc]
    assert not missing


def test_every_command_and_controller_is_documented():
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    for command in sub.choices:
        assert f"quadsim {command}" in README, command
    for name in ControllerName.__args__:
        assert f"`{name}`" in README, name


def test_readme_is_short_and_has_the_two_commands():
    assert len(README.splitlines()) <= 250
    assert "make demo" in README and "make test" in README


def _tracked_text_files():
    out = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard"], cwd=REPO, capture_output=True, text=True)
    for name in out.stdout.split():
        path = REPO / name
        if path.suffix in (".py", ".md", ".yaml", ".xml", ".toml", ".txt", "") and path.is_file():
            yield path


def test_nothing_cites_a_file_outside_the_repository():
    offenders = []
    for path in _tracked_text_files():
        text = path.read_text(errors="replace")
        offenders += [f"{path.relative_to(REPO)}: {name}" for name in OUTSIDE if name in text]
    assert not offenders, offenders


def test_every_doc_link_resolves():
    link = re.compile(r"\]\(([^)#\s]+)(?:#[^)]*)?\)")
    broken = []
    for page in [REPO / "README.md", *DOCS.glob("*.md"), *REPO.glob("models/*/README.md")]:
        for target in link.findall(page.read_text()):
            if "://" in target or target.startswith("mailto:"):
                continue
            if not (page.parent / target).exists():
                broken.append(f"{page.relative_to(REPO)} → {target}")
    assert not broken, broken
