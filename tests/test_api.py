"""Bring your own controller, and the Python API.

The example plug-in (``examples/pd_controller.py``) flies the paper scenario through ``run``,
``compare`` (beside a built-in, labelled by its name), ``envelope`` and ``validate``; a plug-in
that returns the wrong shape or NaN stops the run (exit 3) with a reason naming it; the notebook-style
example runs a scenario from a dict and plots an error with the API alone.
"""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

import numpy as np
import pytest

import quadsim.api as qs
from quadsim.cli import main
from quadsim.experiments.compare import compare
from quadsim.experiments.envelope import envelope
from quadsim.experiments.validate import validate
from quadsim.scenario import ScenarioError

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))  # `examples` importable, as from the repository's root
PD = "examples.pd_controller:PDFormation"
SHORT = ["duration=6", "faults=[{quad: 1, rotor: 1, effectiveness: 0.8, time: 3.0}]"]


def test_the_example_controller_flies_the_paper_scenario(tmp_path):
    """`quadsim run` with the plug-in: exit 0, bounded, and the outputs carry its name."""
    out = tmp_path / "run"
    overrides = [arg for s in [f"controller.name={PD}", *SHORT] for arg in ("--set", s)]
    assert main(["run", "paper_triangle", "--out", str(out), "--quiet", *overrides]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["controller"] == PD and m["policy"] == "plug-in" and not m["diverged"]
    # a PD loop with no integral action holds the healthy formation to millimetres
    assert max(m["formation_error_at_fault_m"]) < 0.05


def test_the_example_controller_in_compare_envelope_and_validate(tmp_path):
    scenario = qs.load("paper_triangle", set=SHORT)
    report = compare(scenario, ["nominal", PD], ["mujoco"], tmp_path / "cmp")
    assert [r["controller"] for r in report["runs"]] == ["nominal", PD]
    assert (tmp_path / "cmp" / "runs" / "mujoco_examples.pd_controller-PDFormation" / "log.npz").is_file()  # no ':' in a folder name
    assert any(line.startswith(f"- mujoco: {PD}:") for line in (tmp_path / "cmp" / "comparison.md").read_text().splitlines())
    env = envelope(scenario, [PD], ["mujoco"], levels=[1.0, 0.8], out_dir=tmp_path / "env")
    assert [r["controller"] for r in env["runs"]] == [PD, PD]
    val = validate(qs.load(scenario, set=[f"controller.name={PD}", "duration=4"]), tmp_path / "val")
    assert [r["name"] for r in val["rungs"]] == ["paper", "mujoco"] and val["controller"] == PD  # one flight per rung


class WrongShape:
    def __init__(self, context):
        self.n = context.n_quads

    def reset(self):
        pass

    def step(self, t, meas, leader_state):
        return np.zeros((self.n, 3))


class GoesNaN(WrongShape):
    def step(self, t, meas, leader_state):
        out = np.full((self.n, 4), 2.45)
        if t > 0.5:
            out[1, 2] = np.nan
        return out


def test_a_controller_that_returns_the_wrong_shape_is_stopped_by_name(load_paper):
    run = qs.run(load_paper("duration=1", "faults=[]"), controller=WrongShape)
    assert run.result.stop_kind == "controller_error" and run.log["t"].size == 1
    assert re.search(r"WrongShape.*shape \(3, 3\), expected \(3, 4\)", run.metrics["divergence_reason"])


def test_a_controller_that_returns_nan_is_stopped_by_name(load_paper):
    run = qs.run(load_paper("duration=1", "faults=[]"), controller=GoesNaN)
    assert run.metrics["stop_kind"] == "controller_error" and run.metrics["diverged_quad"] == 2
    assert re.search(r"GoesNaN.*t = 0\.50\d s.*quadrotor 2", run.metrics["divergence_reason"])


def test_unknown_plugins_and_bad_params_are_bad_input(load_paper):
    with pytest.raises(ScenarioError, match="cannot import 'no_such_module'"):
        load_paper("controller.name=no_such_module:Thing")
    with pytest.raises(ScenarioError, match="has no 'Nope'"):
        load_paper("controller.name=examples.pd_controller:Nope")
    with pytest.raises(ScenarioError, match=r"controller\.params\.kp"):
        load_paper(f"controller.name={PD}", "controller.params={kp: -1}")
    with pytest.raises(ScenarioError, match="did you mean 'realloc'"):
        load_paper("controller.name=relloc")
    with pytest.raises(ScenarioError, match="takes no params"):
        load_paper("controller.params={kp: 1}")


def test_the_notebook_example_runs_from_a_dict_and_plots(tmp_path):
    sys.path.insert(0, str(REPO / "examples"))
    import notebook

    out = notebook.main(tmp_path / "nb", duration=6.0)
    assert (out / "quad2_error.png").stat().st_size > 0
    assert (out / "run" / "log.npz").is_file()
    run = qs.run(qs.load(notebook.square_scenario(duration=6.0)))
    assert run.formation_error().shape == (run.log["t"].size, 4)
    assert not run.diverged and max(run.metrics["rms_error_post_fault_m"]) < 0.05


def test_load_takes_a_dict_a_name_and_overrides():
    s = qs.load("paper_triangle", set=["controller.name=realloc"])
    assert s.controller.name == "realloc"
    d = qs.load(s.resolved(), set=["duration=2", "faults=[]"])
    assert d.duration == 2.0 and d.n_quads == 3
    with pytest.raises(ScenarioError):
        qs.load({"name": "x"})
