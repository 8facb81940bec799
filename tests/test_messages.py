"""Messages name what the user typed: the override behind a cross-field error, a shipped scenario by its
name; ``import quadsim.api`` prints nothing (no GLFW warning where there is no display)."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from quadsim.scenario import ScenarioError, load_scenario


def test_a_shorter_duration_blames_the_override():
    with pytest.raises(ScenarioError) as err:
        load_scenario("paper_triangle", ["duration=2"])
    assert str(err.value) == "paper_triangle with --set duration=2: faults.1.time: fault at 4.0 s is not before the end (2.0 s)"


def test_a_shipped_scenario_is_named_by_its_name():
    with pytest.raises(ScenarioError) as err:
        load_scenario("paper_triangle", ["rates.attitude=7"])
    assert str(err.value).startswith("paper_triangle with --set rates.attitude=7: ") and "site-packages" not in str(err.value)


def test_importing_the_api_prints_nothing():
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY", "MUJOCO_GL")}
    done = subprocess.run([sys.executable, "-c", "import quadsim.api"], env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0 and done.stderr == "" and done.stdout == ""


def test_a_mistyped_plugin_class_is_answered_with_the_closest(capsys):
    """``quadsim run`` (not only compare and envelope) names the module's closest class."""
    from quadsim.cli import main

    rc = main(["run", "paper_triangle", "--set", "controller.name=plugin_controllers:Hovr", "--quiet"])
    assert rc == 2
    assert "has no 'Hovr' (did you mean 'Hover'?)" in capsys.readouterr().err
