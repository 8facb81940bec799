"""The house: packaging, package data, the policy cache key, import side effects, defaults merging.

The wheel itself is built, installed into a fresh venv and flown from an empty folder by
``.ci/wheel_check`` (run by ``.ci/run``); these tests check what can be checked in-process.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from quadsim import resources
from quadsim.cli import main
from quadsim.learning import key as learning_key_module
from quadsim.learning.cache import CacheSettings, cache_dir
from quadsim.learning.key import learning_key, learning_sources
from quadsim.scenario import ScenarioError, load_scenario, parse_scenario

tomllib = pytest.importorskip("tomllib")  # Python ≥ 3.11

REPO = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((REPO / "pyproject.toml").read_text())


# --- packaging --------------------------------------------------------------------------


def _package_dirs() -> dict[str, Path]:
    """Every package the source tree holds, by import name, and where it lives."""
    mapped = PYPROJECT["tool"]["setuptools"]["package-dir"]
    roots = {"quadsim": REPO / "quadsim", **{name: REPO / folder for name, folder in mapped.items()}}
    found = {}
    for root_name, root in roots.items():
        for init in root.rglob("__init__.py"):
            rel = init.parent.relative_to(root)
            found[".".join([root_name, *rel.parts])] = init.parent
    return found


def test_every_package_is_listed_for_the_wheel():
    """pyproject lists packages by hand (three live outside quadsim/): none may be forgotten."""
    listed = set(PYPROJECT["tool"]["setuptools"]["packages"])
    assert set(_package_dirs()) == listed


def test_one_top_level_import_name():
    """Everything installs under `quadsim`: no generic top-level name such as `controllers`."""
    assert {name.split(".")[0] for name in PYPROJECT["tool"]["setuptools"]["packages"]} == {"quadsim"}
    import quadsim.controllers.irl as irl

    assert Path(irl.__file__).resolve().parent == REPO / "controllers"


def test_licence_matches_pyproject():
    assert PYPROJECT["project"]["license"] == "MIT"
    assert (REPO / "LICENSE").read_text().startswith("MIT License")


def test_package_data_is_found_through_importlib_resources():
    assert (resources.models_dir() / "paper_quad" / "paper_quad.xml").is_file()
    assert resources.arena_path().is_file()
    assert "paper_triangle" in resources.shipped_scenario_names()
    data = PYPROJECT["tool"]["setuptools"]["package-data"]
    # every shipped model and scenario file matches a package-data pattern (else the wheel lacks it)
    for pkg, folder in (("quadsim.models", REPO / "models"), ("quadsim.scenarios", REPO / "scenarios")):
        files = [p for p in folder.rglob("*") if p.is_file() and p.suffix in (".xml", ".yaml", ".md")]
        for f in files:
            rel = f.relative_to(folder)
            assert any(rel.match(pattern) for pattern in data[pkg]), (pkg, rel)


# --- scenarios by name, airframe paths ------------------------------------------------------


def test_shipped_scenario_by_name_from_any_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    s = load_scenario("paper_triangle", ["controller.policy=model"])
    assert s.airframe_path == resources.models_dir() / "paper_quad" / "paper_quad.xml"
    assert s.resolved()["airframe"] == "models/paper_quad/paper_quad.xml"


def test_unknown_scenario_name_lists_the_shipped_ones(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ScenarioError, match="shipped scenarios: .*paper_triangle"):
        load_scenario("no_such_scenario")


def test_relative_airframe_resolves_against_the_scenario_folder_first(tmp_path, paper_raw, write_scenario, monkeypatch):
    """A user's airframe beside their scenario file wins; the run folder is elsewhere."""
    src = resources.models_dir() / "paper_quad" / "paper_quad.xml"
    (tmp_path / "my_quad.xml").write_text(src.read_text())
    paper_raw["airframe"] = "my_quad.xml"
    path = write_scenario(paper_raw)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    s = load_scenario(path)
    assert s.airframe_path == (tmp_path / "my_quad.xml").resolve()
    # the resolved form names it absolutely, so it loads again from any folder
    again = parse_scenario(s.resolved(), "resolved")
    assert again.airframe_path == s.airframe_path


def test_sections_merge_with_their_defaults(paper_raw, write_scenario):
    """`controller: {position: {alpha: 0.05}}` keeps the default Q and R, as --set does."""
    paper_raw["controller"] = {"position": {"alpha": 0.05}}
    s = load_scenario(write_scenario(paper_raw))
    defaults = load_scenario(REPO / "scenarios" / "paper_triangle.yaml", ["controller.position.alpha=0.05"])
    assert s.controller.position.alpha == 0.05
    assert s.controller.position.Q == defaults.controller.position.Q == (10.0, 10.0, 10.0)
    assert s.controller.position.R == (1.0, 1.0, 1.0)
    assert s.controller.attitude == defaults.controller.attitude


def test_a_misspelt_field_is_named_with_a_suggestion(paper_raw, write_scenario):
    paper_raw["team"]["initial_positons"] = paper_raw["team"].pop("initial_positions")
    with pytest.raises(ScenarioError) as exc:
        load_scenario(write_scenario(paper_raw))
    msg = str(exc.value)
    assert msg.split(": ", 1)[1].startswith("team.initial_positons: unknown field 'initial_positons'"), msg
    assert "did you mean 'initial_positions'" in msg


def test_a_bad_override_names_the_option(tmp_path):
    with pytest.raises(ScenarioError) as exc:
        load_scenario("paper_triangle", ["controller.position.alpha=banana"])
    assert "--set controller.position.alpha=banana" in str(exc.value)


# --- the policy cache -------------------------------------------------------------------------


def test_every_learning_source_file_changes_the_key(load_paper):
    """Edit nothing on disk: a `read` that alters one file's bytes must give a new key, for each
    source of data collection, simulation and the learner, and for the model files."""
    scenario = load_paper(learning=True)
    base = learning_key(scenario)
    sources = learning_sources()
    names = {p.relative_to(REPO).as_posix() for p in sources}
    assert {"controllers/irl.py", "controllers/bases.py", "quadsim/learning/flights.py", "quadsim/sim/plants/mujoco_plant.py"} <= names
    targets = sources + learning_key_module.model_files(scenario)
    assert resources.arena_path() in targets
    for target in targets:

        def read(path, target=target):
            data = path.read_bytes()
            return data + b"\n# edited" if path == target else data

        assert learning_key(scenario, read=read) != base, target
    assert learning_key(scenario) == base  # and the real files were not touched


def test_cache_folder_is_the_users_unless_told(monkeypatch, tmp_path):
    monkeypatch.delenv("QUADSIM_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache_dir() == tmp_path / "xdg" / "quadsim" / "policies"
    monkeypatch.setenv("QUADSIM_CACHE_DIR", str(tmp_path / "env"))
    assert cache_dir() == tmp_path / "env"
    assert cache_dir(tmp_path / "flag") == tmp_path / "flag"
    assert not str(CacheSettings().directory).startswith(str(REPO / "quadsim"))


def test_no_cache_writes_no_cache_entry(tmp_path, monkeypatch):
    """`--no-cache` learns afresh and leaves the cache folder untouched."""
    from quadsim.learning import cache as cache_module

    calls = []

    def fake_learn(scenario, progress=False):
        calls.append(scenario.name)
        raise RuntimeError("stop here: learning was called")

    monkeypatch.setattr(cache_module, "learn", fake_learn)
    folder = tmp_path / "cache"
    scenario = load_scenario("paper_triangle")
    with pytest.raises(RuntimeError, match="learning was called"):
        cache_module.learned_policies(scenario, cache=CacheSettings(folder, use=False))
    assert calls and not folder.exists()


# --- no surprises at import; the command line ---------------------------------------------------


def test_importing_quadsim_sets_nothing():
    """No MUJOCO_GL, no GL backend, no submodule: `import quadsim` in a clean process."""
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    code = (
        "import os, sys, quadsim, quadsim.run, quadsim.learning.cache, quadsim.experiments.compare\n"
        "print(os.environ.get('MUJOCO_GL'), os.environ.get('PYOPENGL_PLATFORM'))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["None", "None"]
    bare = subprocess.run(
        [sys.executable, "-c", "import sys, quadsim; print(sorted(m for m in sys.modules if m.startswith('quadsim')))"],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert bare.stdout.strip() == "['quadsim']", bare.stdout + bare.stderr


def test_version_and_scenarios_commands(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    import quadsim

    assert capsys.readouterr().out.strip() == f"quadsim {quadsim.__version__}"
    assert main(["scenarios"]) == 0
    assert "paper_triangle" in capsys.readouterr().out


def test_every_option_has_help_text():
    from quadsim.cli import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    for name, sp in sub.choices.items():
        for action in sp._actions:
            assert action.help, (name, action.dest)
