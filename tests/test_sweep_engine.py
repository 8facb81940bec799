"""`compare` and `envelope` on the sweep engine: the same numbers in this process, on two Dask
workers (through the command line's ``--workers 2``) and from a plain sequential loop
(each run flown with ``execute`` and measured with ``compute_metrics``, one after
another).  Every run is a 3 s paper-scenario flight with the model's policies (nothing is
learned), one fault at 0.5 s, so the post-fault RMS window [2.5 s, 3 s] holds samples.
Timing fields (``wall_time_s``, ``real_time_factor``) are left out of every comparison.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from quadsim.cli import main
from quadsim.experiments.common import plant_policies, variant
from quadsim.experiments.compare import compare
from quadsim.experiments.envelope import envelope
from quadsim.experiments.rows import TIMING_COLUMNS
from quadsim.output.metrics import chattering, compute_metrics, control_effort
from quadsim.run import fly
from quadsim.scenario import ScenarioError, load_scenario

REPO = Path(__file__).resolve().parent.parent
PAPER = str(REPO / "scenarios" / "paper_triangle.yaml")
SET = ["duration=3", "controller.policy=model", "faults=[{quad: 1, rotor: 1, effectiveness: 0.7, time: 0.5}]"]
LEVELS = [1.0, 0.3]
ENV_CONTROLLERS = ["ftc", "nominal"]
CMP_CONTROLLERS = ["nominal", "ftc"]


def scenario():
    return load_scenario(PAPER, SET)


def cli_set() -> list[str]:
    return [arg for item in SET for arg in ("--set", item)]


def same_log(a, b) -> None:
    """Two logs hold the same arrays, exactly (NaN where NaN: a signal the controller does not have)."""
    assert sorted(a) == sorted(b)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k, strict=True)


def untimed(metrics: dict) -> dict:
    return {k: v for k, v in metrics.items() if k not in TIMING_COLUMNS}


def sequential_metrics(s, controller: str, faults: list[dict] | None = None):
    """One run flown in this process and measured, one after another: (metrics, log)."""
    run = variant(s, "mujoco", controller, faults)
    policies, _ = plant_policies(s, "mujoco", [controller], progress=False)
    policies = policies[controller]
    result = fly(run, policies=policies)
    return compute_metrics(run, result), result.log


# --- envelope ------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def envelopes(tmp_path_factory):
    """The reduced envelope in this process (the API) and on two Dask workers (the command line)."""
    root = tmp_path_factory.mktemp("envelope")
    in_process = envelope(scenario(), ENV_CONTROLLERS, ["mujoco"], levels=LEVELS, out_dir=root / "w0", workers=0)
    args = ["envelope", PAPER, *cli_set(), "--controllers", ",".join(ENV_CONTROLLERS), "--plants", "mujoco"]
    code = main([*args, "--levels", ",".join(map(str, LEVELS)), "--out", str(root / "w2"), "--workers", "2", "--quiet"])
    return in_process, root, code


def test_envelope_on_the_engine_equals_the_sequential_loop(envelopes):
    report, _, _ = envelopes
    s = scenario()
    assert [(r["controller"], r["effectiveness"]) for r in report["runs"]] == [(c, x) for c in ENV_CONTROLLERS for x in LEVELS]
    for r in report["runs"]:
        fault = {"quad": 1, "rotor": 1, "effectiveness": r["effectiveness"], "time": 0.5}
        m, _ = sequential_metrics(s, r["controller"], [fault])
        worst = math.inf if m["diverged"] else max(m["rms_error_post_fault_m"])
        assert r["worst_rms_m"] == worst and r["worst_max_error_m"] == max(m["max_error_post_fault_m"])
        assert (r["diverged"], r["diverged_at_s"]) == (m["diverged"], m["diverged_at_s"])
        assert r["passed"] == (not m["diverged"] and worst <= 0.2)
    # the levels really differ: the 0.3 fault costs more than none
    by = {(r["controller"], r["effectiveness"]): r["worst_rms_m"] for r in report["runs"]}
    assert all(by[(c, 0.3)] > by[(c, 1.0)] > 0 for c in ENV_CONTROLLERS)


def test_envelope_on_two_dask_workers_writes_the_same_file(envelopes):
    report, root, code = envelopes
    assert code == 0
    # envelope.json holds no timing: byte for byte the same as in this process
    assert (root / "w2" / "envelope.json").read_text() == (root / "w0" / "envelope.json").read_text()
    assert json.loads((root / "w2" / "envelope.json").read_text())["runs"][0]["worst_rms_m"] == report["runs"][0]["worst_rms_m"]
    assert (root / "w2" / "envelope.png").stat().st_size > 1000


# --- compare -------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def compares(tmp_path_factory):
    """The reduced compare in this process (the API) and on two Dask workers (the command line)."""
    root = tmp_path_factory.mktemp("compare")
    in_process = compare(scenario(), CMP_CONTROLLERS, ["mujoco"], root / "w0", workers=0)
    args = ["compare", PAPER, *cli_set(), "--controllers", ",".join(CMP_CONTROLLERS), "--plants", "mujoco"]
    code = main([*args, "--out", str(root / "w2"), "--workers", "2", "--quiet"])
    return in_process, root, code


def test_compare_on_the_engine_equals_the_sequential_loop(compares):
    report, root, _ = compares
    s = scenario()
    assert [(r["plant"], r["controller"]) for r in report["runs"]] == [("mujoco", c) for c in CMP_CONTROLLERS]
    for run in report["runs"]:
        m, log = sequential_metrics(s, run["controller"])
        assert untimed(run["metrics"]) == untimed(m)
        assert run["control_effort"] == control_effort(log)
        assert run["chattering"] == chattering(log, since=0.5)
        same_log(dict(np.load(root / "w0" / run["run_dir"] / "log.npz")), log)
    rms = {r["controller"]: r["metrics"]["rms_error_post_fault_m"] for r in report["runs"]}
    assert rms["ftc"] != rms["nominal"]  # two controllers really flew


def test_compare_on_two_dask_workers_writes_the_same_outputs(compares):
    report, root, code = compares
    w0, w2 = root / "w0", root / "w2"
    assert code == 0
    assert (w2 / "comparison.md").read_text() == (w0 / "comparison.md").read_text()  # every table and verdict
    a, b = json.loads((w0 / "comparison.json").read_text()), json.loads((w2 / "comparison.json").read_text())
    assert b["verdicts"] == a["verdicts"] and b["figures"] == a["figures"] == report["figures"]
    assert [untimed(r.pop("metrics")) for r in b["runs"]] == [untimed(r.pop("metrics")) for r in a["runs"]]
    assert b["runs"] == a["runs"]  # control effort, chattering, run folders
    for run in report["runs"]:
        same_log(dict(np.load(w0 / run["run_dir"] / "log.npz")), dict(np.load(w2 / run["run_dir"] / "log.npz")))
        assert untimed(json.loads((w2 / run["run_dir"] / "metrics.json").read_text())) == untimed(run["metrics"])
        assert (w2 / run["run_dir"] / "figures").is_dir()
    for name in report["figures"]:
        assert (w2 / name).stat().st_size > 1000, name


def test_a_negative_worker_count_writes_nothing(tmp_path):
    with pytest.raises(ScenarioError) as exc:
        compare(scenario(), ["nominal"], ["mujoco"], tmp_path / "cmp", workers=-1)
    assert exc.value.field == "--workers" and not (tmp_path / "cmp").exists()
    with pytest.raises(ScenarioError) as exc:
        envelope(scenario(), ["nominal"], ["mujoco"], levels=[1.0], out_dir=tmp_path / "env", workers=-1)
    assert exc.value.field == "--workers" and not (tmp_path / "env").exists()


def bad_input_point(scenario, policies):
    """A point function that raises quadsim's own error (on a worker)."""
    raise ScenarioError(scenario.name, "controller.params.kp", "must be > 0")


def test_an_error_raised_on_a_worker_reaches_the_driver_as_its_own_message(capfd):
    from quadsim.experiments.engine import fly_runs, run_point

    points = [run_point(0, scenario())]
    with pytest.raises(ScenarioError) as exc:
        fly_runs(points, bad_input_point, [None], workers=1)
    assert (exc.value.field, exc.value.message) == ("controller.params.kp", "must be > 0")
    err = capfd.readouterr().err
    assert "Compute Failed" not in err and "Traceback" not in err
