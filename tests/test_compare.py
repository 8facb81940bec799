"""`quadsim compare` and `quadsim envelope`: bookkeeping, outputs, and the numbers in them."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from quadsim.experiments.common import json_ready
from quadsim.experiments.compare import compare, comparison_table, improvement
from quadsim.experiments.envelope import envelope, envelope_level, envelope_table, sweep_fault_time
from quadsim.scenario import ScenarioError, load_scenario
from quadsim.sim.airframe import Airframe

SCENARIO = "scenarios/paper_triangle.yaml"
SHORT = ["duration=5", "controller.policy=model"]
FAULT = "faults=[{quad: 1, rotor: 1, effectiveness: 0.7, time: 2.0}]"
#: one pinned quadrotor hovering on a leader at rest: nothing moves unless a fault makes it
HOVER = SHORT + [
    "leader.initial_state=[0, 0, 0, 0, 0, 0]",
    "team.initial_positions=[[0, 0, 0]]",
    "graph.adjacency=[[0]]",
    "graph.pin_gains=[1]",
    "formation={offsets: [[0, 0, 0]]}",
]


def short(*overrides: str):
    return load_scenario(SCENARIO, [*SHORT, FAULT, *overrides])


@pytest.fixture(scope="module")
def triangle(tmp_path_factory):
    out = tmp_path_factory.mktemp("compare")
    report = compare(short(), ["model_based", "nominal", "ftc"], ["mujoco"], out)
    return report, out


def _load(out):
    return json.loads((out / "comparison.json").read_text())


def _log(triangle, controller):
    return np.load(triangle[1] / "runs" / f"mujoco_{controller}" / "log.npz")


def test_compare_writes_every_output(triangle):
    report, out = triangle
    for name in ("comparison.json", "comparison.md", "figures/errors_mujoco.png", "figures/estimators_mujoco.png"):
        assert (out / name).stat().st_size > 0, name
    for c in ("model_based", "nominal", "ftc"):
        for name in ("scenario.yaml", "team.xml", "log.npz", "metrics.json"):
            assert (out / "runs" / f"mujoco_{c}" / name).is_file()
    data = _load(out)
    assert data["scenario"] == "paper_triangle" and data["fault_time_s"] == 2.0 and data["threshold_m"] == 0.2
    assert [(r["plant"], r["controller"]) for r in data["runs"]] == [
        ("mujoco", "model_based"),
        ("mujoco", "nominal"),
        ("mujoco", "ftc"),
    ]
    md = (out / "comparison.md").read_text()
    assert "| plant | controller | diverged | quad 1 | quad 2 | quad 3 |" in md  # one column per quadrotor
    assert md.count("| mujoco | ftc |") == 5 and "mujoco: ftc" in md  # one row per metric table
    table = comparison_table(report)
    assert "model_based" in table and "mujoco: ftc" in table


def test_run_metrics_equal_their_run_directory(triangle):
    _, out = triangle
    for run in _load(out)["runs"]:
        on_disk = json.loads((out / run["run_dir"] / "metrics.json").read_text())
        assert run["metrics"] == on_disk
        assert on_disk["controller"] == run["controller"] and on_disk["plant"] == "mujoco"


def test_variants_really_change_the_controller(triangle):
    # with controller.policy = model, nominal flies exactly model_based's policies; ftc adds compensation
    report, _ = triangle
    rms = {r["controller"]: r["metrics"]["rms_error_post_fault_m"] for r in report["runs"]}
    assert rms["nominal"] == rms["model_based"]
    assert rms["ftc"] != rms["nominal"]
    u_hat = {c: _log(triangle, c)["u_hat_position"] for c in ("nominal", "ftc")}
    assert np.all(u_hat["nominal"] == 0.0) and np.all(u_hat["ftc"][1:] > 0.0)


def test_control_effort_and_chattering_from_the_log(triangle):
    report, _ = triangle
    for run in report["runs"]:
        log = _log(triangle, run["controller"])
        t, cmd = log["t"], log["rotor_cmd"]
        # ∫‖ω̄²‖ dt, each command held over the interval that follows it
        effort = [sum(np.sqrt(np.sum(cmd[k, i] ** 2)) * (t[k + 1] - t[k]) for k in range(len(t) - 1)) for i in range(3)]
        assert run["control_effort"] == pytest.approx(effort, rel=1e-12)
        after = t >= 2.0 - 1e-9
        tv = np.abs(np.diff(cmd[after], axis=0)).sum(axis=(0, 2)) / (t[after][-1] - t[after][0])
        assert run["chattering"] == pytest.approx(tv.tolist(), rel=1e-12)


def test_verdict_numbers(triangle):
    report, out = triangle
    worst = {r["controller"]: max(r["metrics"]["rms_error_post_fault_m"]) for r in report["runs"]}
    assert [v["controller"] for v in report["verdicts"]] == ["model_based", "nominal", "ftc"]  # one per run
    v = report["verdicts"][2]
    assert v["controller"] == "ftc" and v["plant"] == "mujoco"
    assert v["worst_rms_m"] == worst["ftc"]
    assert v["improvement_over_nominal"] == pytest.approx(worst["nominal"] / worst["ftc"])
    assert v["holds_formation"] == (worst["ftc"] <= 0.2)
    assert "improvement_over_nominal" not in report["verdicts"][1]  # nominal is the reference
    # the sentence leads with the comparison
    line = [x for x in comparison_table(report).splitlines() if x.startswith("mujoco: ftc")][0]
    assert "better than nominal" in line or "worse than nominal" in line
    assert _load(out)["verdicts"] == report["verdicts"]  # all finite: JSON equals memory


def test_infinity_bookkeeping():
    assert improvement(0.4, 0.1) == pytest.approx(4.0)
    assert improvement(math.inf, 0.1) == math.inf  # nominal diverged, this one did not
    assert improvement(0.4, math.inf) == 0.0
    assert improvement(math.inf, math.inf) is None
    assert improvement(None, 0.1) is None
    assert json_ready({"runs": [{"worst_rms_m": math.inf, "x": 1.5}], "y": None}) == {
        "runs": [{"worst_rms_m": "inf", "x": 1.5}],
        "y": None,
    }


def test_chattering_healthy_hover_is_small(tmp_path):
    healthy = compare(load_scenario(SCENARIO, [*HOVER, "faults=[]"]), ["ftc"], ["mujoco"], tmp_path / "h")
    faulted = compare(load_scenario(SCENARIO, [*HOVER, FAULT]), ["ftc"], ["mujoco"], tmp_path / "f")
    (h,), (f,) = healthy["runs"], faulted["runs"]
    assert healthy["fault_time_s"] is None and faulted["fault_time_s"] == 2.0
    assert h["chattering"][0] < 1e-3 * f["chattering"][0]
    assert f["chattering"][0] > 1.0  # ω² units per second
    # constant hover commands: effort = ‖(mg/k_w)/4 · 1₄‖ · T = (mg/k_w)/2 · T
    hover = Airframe.from_mjcf(load_scenario(SCENARIO, [*HOVER, "faults=[]"]).airframe_path).hover_command
    assert h["control_effort"][0] == pytest.approx(hover / 2 * 5.0, rel=1e-6)
    (v,) = healthy["verdicts"]
    assert v["worst_rms_m"] is None and v["holds_formation"] is None


@pytest.mark.parametrize(
    ("controllers", "plants", "field"),
    [(["nominal", "pid"], ["mujoco"], "--controllers"), (["nominal"], ["gazebo"], "--plants")],
)
def test_unknown_name_writes_nothing(tmp_path, controllers, plants, field):
    out = tmp_path / "cmp"
    with pytest.raises(ScenarioError) as exc:
        compare(short(), controllers, plants, out)
    assert exc.value.field == field
    allowed = ("ftc", "ftc_practical", "nominal", "model_based") if field == "--controllers" else ("mujoco", "paper")
    assert all(name in str(exc.value) for name in allowed)
    assert not out.exists()


def test_envelope_sweep(tmp_path):
    report = envelope(short(), ["ftc"], ["mujoco"], levels=[0.2, 1.0, 0.5], threshold=0.2, out_dir=tmp_path)
    data = json.loads((tmp_path / "envelope.json").read_text())
    assert (tmp_path / "envelope.png").stat().st_size > 0
    assert data["levels"] == [1.0, 0.5, 0.2] and data["fault_time_s"] == 2.0
    recs = {r["effectiveness"]: r for r in report["runs"]}
    assert not recs[1.0]["diverged"] and recs[1.0]["worst_rms_m"] < 0.2
    assert recs[1.0]["worst_max_error_m"] >= recs[1.0]["worst_rms_m"]
    # monotone bookkeeping: the smallest level of the passing prefix, from the healthiest down
    expected = None
    for level in data["levels"]:
        if not recs[level]["passed"]:
            break
        expected = level
    assert report["envelopes"] == [{"plant": "mujoco", "controller": "ftc", "envelope": expected}]
    assert data["envelopes"] == report["envelopes"]
    for r, j in zip(report["runs"], data["runs"]):
        assert r["passed"] == (not r["diverged"] and r["worst_rms_m"] < 0.2)
        assert j["worst_rms_m"] == ("inf" if r["diverged"] else r["worst_rms_m"])
    assert "envelope" in envelope_table(report)


def test_envelope_level_needs_a_contiguous_prefix():
    def recs(passed):
        return [{"effectiveness": e, "passed": p} for e, p in passed]

    assert envelope_level(recs([(0.5, True), (1.0, True), (0.1, False)])) == 0.5
    assert envelope_level(recs([(1.0, True), (0.5, False), (0.1, True)])) == 1.0
    assert envelope_level(recs([(1.0, False), (0.5, True)])) is None


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"quad": 4}, "--quad"),
        ({"rotor": 5}, "--rotor"),
        ({"levels": [0.5, 0.0]}, "--levels"),
        ({"levels": [1.5]}, "--levels"),
        ({"threshold": 0.0}, "--threshold"),
    ],
)
def test_envelope_rejects_bad_sweeps(tmp_path, kwargs, field):
    with pytest.raises(ScenarioError) as exc:
        envelope(short(), ["ftc"], ["mujoco"], out_dir=tmp_path / "env", **kwargs)
    assert exc.value.field == field
    assert not (tmp_path / "env").exists()


def test_sweep_fault_time():
    assert sweep_fault_time(short()) == 2.0
    assert sweep_fault_time(load_scenario(SCENARIO, ["faults=[]"])) == 4.0
    assert sweep_fault_time(load_scenario(SCENARIO, ["faults=[]", "duration=5"])) == pytest.approx(2.5)
    with pytest.raises(ScenarioError) as exc:
        sweep_fault_time(load_scenario(SCENARIO, ["faults=[]", "duration=3"]))
    assert exc.value.field == "duration"
