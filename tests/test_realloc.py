"""Re-allocation in the loop: feasibility by hand, detection bookkeeping, and the closed loop.

The estimator, detector and allocation are tested on their own in ``test_effectiveness.py``
and ``test_fault_allocation.py``; here they fly.  The closed-loop tests use the model's
policies and input map (``controller.policy=model``) so that no learning runs; the
learned versions on both plants are locked in ``test_results.py``.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pytest

from quadsim import resources
from quadsim.assembly.spec import fault_feasibility, run_spec
from quadsim.output.detection import detection_metrics
from quadsim.output.metrics import compute_metrics
from quadsim.run import fly
from quadsim.sim.airframe import Airframe
from quadsim.sim.feasibility import lowest_attainable_effectiveness

PAPER_AIRFRAME = resources.models_dir() / "paper_quad" / "paper_quad.xml"
#: hover per rotor on the paper airframe: Σω² = m g / k_w = 9.81 shared by four rotors
HOVER = 9.81 / 4


def _airframe_with_limit(tmp_path, high: float):
    """The paper airframe with another upper command limit (a thrust-to-weight of 4·high/9.81)."""
    tree = ET.parse(PAPER_AIRFRAME)
    for motor in tree.iter("motor"):
        motor.set("ctrlrange", f"0 {high}")
    path = tmp_path / "limited_quad.xml"
    tree.write(path)
    return path


# --- feasibility, against hand arithmetic ---------------------------------------------------


def test_paper_airframe_keeps_its_margin_under_the_papers_faults(load_paper):
    """ω² = G_m⁻¹-rows: each rotor's torque row has ℓ1 norm 1/2 + 1/4 = 3/4 (eq. (4)).  Healthy, each
    rotor hovers at 9.81/4 = 2.4525 with slack 2.4525 to 0, so the margin is 2.4525 / 0.75 = 3.27.
    Rotor 1 at ρ = 0.1 hovers at 24.525 (slack 24.525) with ℓ1 7.5: also 3.27.  Nothing changes."""
    entries = fault_feasibility(load_paper())
    assert [e["attainable"] for e in entries] == [True, True, True]
    for e in entries:
        assert e["margin"] == pytest.approx(HOVER / 0.75, rel=1e-12)
        assert e["healthy_margin"] == pytest.approx(HOVER / 0.75, rel=1e-12)


def test_a_thrust_to_weight_of_two_cannot_hover_on_a_tenth_of_a_rotor(tmp_path, load_paper):
    """Upper limit 2·2.4525 = 4.905 (T/W = 2).  ρ = 0.1: rotor 1 would need 24.525 > 4.905, not
    attainable.  ρ = 0.6: rotor 1 at 4.0875, slack min(0.8175, 4.0875) over ℓ1 0.75/0.6 = 1.25 gives
    0.654; the healthy rotors give 2.4525/0.75 = 3.27; margin 0.654.  Boundary: 2.4525/ρ ≤ 4.905, ρ ≥ 0.5."""
    path = _airframe_with_limit(tmp_path, 2 * HOVER)
    faults = "faults=[{quad: 1, rotor: 1, effectiveness: 0.1, time: 4.0}, {quad: 2, rotor: 1, effectiveness: 0.6, time: 4.0}]"
    entries = fault_feasibility(load_paper(f"airframe={path}", faults))
    assert entries[0]["attainable"] is False and entries[0]["margin"] < 0
    assert entries[1]["attainable"] is True
    assert entries[1]["margin"] == pytest.approx((2 * HOVER - HOVER / 0.6) / (0.75 / 0.6), rel=1e-12)
    assert entries[1]["limiting_rotor"] == 1
    assert lowest_attainable_effectiveness(Airframe.from_mjcf(path), 1) == pytest.approx(0.5, abs=1e-5)


def test_faults_on_one_quadrotor_add_up(tmp_path, load_paper):
    """The second fault's entry sees the first one too (rotors 1 and 3 at 0.6 on the T/W = 2 airframe:
    both at 4.0875, margin 0.654; rotor 1 alone gives the same number, so check the effectiveness list)."""
    path = _airframe_with_limit(tmp_path, 2 * HOVER)
    faults = "faults=[{quad: 1, rotor: 1, effectiveness: 0.6, time: 4.0}, {quad: 1, rotor: 3, effectiveness: 0.6, time: 6.0}]"
    entries = fault_feasibility(load_paper(f"airframe={path}", faults))
    assert entries[0]["quad_effectiveness"] == [0.6, 1.0, 1.0, 1.0]
    assert entries[1]["quad_effectiveness"] == [0.6, 1.0, 0.6, 1.0]


# --- detection bookkeeping on a synthetic log ---------------------------------------------------


def test_detection_metrics_from_a_synthetic_log(load_paper):
    """A log written by hand: rotor (1, 1) faulty at 4 s, flagged from 4.1 s; a false flag on (2, 3)."""
    scenario = load_paper("faults=[{quad: 1, rotor: 1, effectiveness: 0.3, time: 4.0}]")
    t = np.arange(0, 8.0001, 0.005)
    n = scenario.n_quads
    truth = np.ones((t.size, n, 4))
    truth[t >= 4.0 - 1e-9, 0, 0] = 0.3
    est = np.ones_like(truth)
    est[t >= 4.05 - 1e-9, 0, 0] = 0.32
    flags = np.zeros_like(truth)
    flags[t >= 4.1 - 1e-9, 0, 0] = 1.0
    flags[(t >= 1.0 - 1e-9) & (t < 1.2), 1, 2] = 1.0
    det = detection_metrics(
        {"t": t, "effectiveness": truth, "effectiveness_estimate": est, "fault_detected": flags}, run_spec(scenario).faults
    )
    (f,) = det["faults"]
    assert f["detected"] and f["detection_delay_s"] == pytest.approx(0.1, abs=1e-9)
    assert f["tracking_delay_s"] == pytest.approx(0.05, abs=1e-9)
    assert f["estimate_error_2s"] == pytest.approx(0.02, abs=1e-12)
    assert det["false_detections"] == [{"quad": 2, "rotor": 3, "time_s": pytest.approx(1.0)}]
    nan_log = {"t": t, "effectiveness": truth, "effectiveness_estimate": np.full_like(est, np.nan), "fault_detected": flags}
    assert detection_metrics(nan_log, run_spec(scenario).faults) is None


# --- the closed loop ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def papers_faults_realloc(load_paper):
    scenario = load_paper("controller.name=realloc")
    result = fly(scenario)
    return scenario, result, compute_metrics(scenario, result)


def test_realloc_holds_the_papers_faults(papers_faults_realloc):
    """ρ = 0.1, 0.3, 0.1 at 4 s (model policies and map, MuJoCo): every quadrotor within 5 cm RMS
    (measured ≈ 2 mm), every faulty rotor named within 0.5 s (measured 70–75 ms), its estimate within
    0.05 of the truth 2 s later (measured < 1e-4), and no flag on a healthy rotor or before the fault."""
    _, _, m = papers_faults_realloc
    assert not m["diverged"]
    assert max(m["rms_error_post_fault_m"]) <= 0.05, m["rms_error_post_fault_m"]
    det = m["fault_detection"]
    for f in det["faults"]:
        assert f["detected"] and f["detection_delay_s"] <= 0.5, f
        assert f["estimate_error_2s"] <= 0.05, f
    assert det["n_false_detections"] == 0, det["false_detections"]


def test_realloc_logs_its_estimate_and_flags(papers_faults_realloc):
    scenario, result, _ = papers_faults_realloc
    log = result.log
    n = scenario.n_quads
    assert log["effectiveness_estimate"].shape == (log["t"].size, n, 4)
    assert np.isfinite(log["effectiveness_estimate"]).all()
    assert set(np.unique(log["fault_detected"])) <= {0.0, 1.0}
    before = log["t"] < 4.0
    assert not log["fault_detected"][before].any()
    # the estimate never sees the truth: before the fault it is 1 within its noise, after it the fault
    assert np.abs(log["effectiveness_estimate"][log["t"] > 10.0] - log["effectiveness"][log["t"] > 10.0]).max() < 0.02


def test_other_controllers_have_no_detection_metrics(load_paper):
    scenario = load_paper("controller.name=model_based", "duration=1", "faults=[]")
    m = compute_metrics(scenario, fly(scenario))
    assert m["fault_detection"] is None
