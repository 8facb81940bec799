"""The headline results of docs/results.md, locked.

Each claim of the results page is asserted here on a fresh run (seed 0, policies learned
on each plant), so a change that moves a headline number fails a test rather than going
unnoticed.  The tolerances are stated per test: divergence times within a few tenths of
a second (the moment a vehicle passes the pitch singularity depends on the last
milliseconds of the transient), RMS levels within the spread between the two plants
plus a margin, envelope levels exactly (they are discrete and each boundary has a
margin of at least 25 % of the threshold in the measured table).

These tests fly about a hundred seconds of simulation on the paper plant, so they are
marked ``slow``; they are part of ``make test``.
"""

from __future__ import annotations

import math

import pytest

from quadsim.experiments.compare import compare
from quadsim.experiments.envelope import envelope
from quadsim.scenario import load_scenario

pytestmark = pytest.mark.slow

PLANTS = ("mujoco", "paper")
CONTROLLERS = ("ftc", "ftc_practical", "nominal", "model_based", "realloc", "ftc_realloc")


@pytest.fixture(scope="module")
def paper_faults(tmp_path_factory):
    """metrics per (plant, controller) of the compare under the paper's faults (0.1, 0.3, 0.1 at 4 s)."""
    scenario = load_scenario("paper_triangle")
    out = tmp_path_factory.mktemp("compare")
    # two Dask workers (the sweep engine gives the numbers of the sequential loop exactly, test_sweep_engine.py)
    report = compare(scenario, list(CONTROLLERS), list(PLANTS), out, workers=2)
    return {(r["plant"], r["controller"]): r["metrics"] for r in report["runs"]}


def worst(values):
    return max(values)


# --- who diverges under the paper's faults, and when ---------------------------------------


@pytest.mark.parametrize("plant", PLANTS)
def test_the_papers_laws_diverge_first(paper_faults, plant):
    """`ftc` (the laws as printed) loses quadrotor 1 about 0.3 s after the fault (measured 4.30 s on
    MuJoCo, 4.28 s on the paper plant); the plain policies last longer."""
    ftc = paper_faults[(plant, "ftc")]
    assert ftc["diverged"] and ftc["diverged_quad"] == 1
    assert 4.1 <= ftc["diverged_at_s"] <= 4.6, ftc["diverged_at_s"]
    for plain in ("nominal", "model_based"):
        m = paper_faults[(plant, plain)]
        assert m["diverged"], plain
        assert m["diverged_at_s"] > ftc["diverged_at_s"] + 0.2, (plain, m["diverged_at_s"])


@pytest.mark.parametrize("plant", PLANTS)
def test_plain_policies_diverge_within_a_second(paper_faults, plant):
    """`nominal` and `model_based` diverge 0.8–1.0 s after the fault (measured 4.99 s MuJoCo, 4.77 s paper)."""
    for plain in ("nominal", "model_based"):
        m = paper_faults[(plant, plain)]
        assert 4.5 <= m["diverged_at_s"] <= 5.3, (plain, m["diverged_at_s"])


@pytest.mark.parametrize("plant", PLANTS)
def test_practical_variant_stays_bounded_at_metres(paper_faults, plant):
    """`ftc_practical` keeps every quadrotor flying for the whole 20 s, but at metres: worst post-fault
    RMS 2.03 m (MuJoCo) / 2.07 m (paper), quadrotor 2 (ρ = 0.3) at 0.15 m.  Bounds: ±25 % and 0.3 m."""
    m = paper_faults[(plant, "ftc_practical")]
    assert not m["diverged"] and m["simulated_s"] == pytest.approx(m["duration_s"])
    rms = m["rms_error_post_fault_m"]
    assert 1.5 <= worst(rms) <= 2.6, rms
    assert rms[1] <= 0.3, rms


def test_both_plants_agree_on_the_practical_variant(paper_faults):
    """The two plants agree within a few percent (measured 2 % on the worst quadrotor); bound 10 %."""
    a = paper_faults[("mujoco", "ftc_practical")]["rms_error_post_fault_m"]
    b = paper_faults[("paper", "ftc_practical")]["rms_error_post_fault_m"]
    for x, y in zip(a, b):
        assert abs(x - y) <= 0.10 * max(x, y) + 0.005, (a, b)


def test_no_controller_without_reallocation_holds_the_papers_faults(paper_faults):
    """The paper's claim does not hold for its own laws: nothing without re-allocation gets below 1 m worst RMS."""
    for (plant, controller), m in paper_faults.items():
        if controller in ("realloc", "ftc_realloc"):
            continue
        rms = m["rms_error_post_fault_m"]
        assert m["diverged"] or worst(rms) > 1.0, (plant, controller, rms)


# --- re-allocation holds them ----------------------------------------------------------------


@pytest.mark.parametrize("plant", PLANTS)
def test_realloc_holds_the_papers_faults(paper_faults, plant):
    """`realloc` with learned policies and the learned input map: every quadrotor within 5 cm RMS
    (measured 1.6–3.9 mm; the goal is 2 cm), every faulty rotor named within 0.5 s (measured 70–75 ms),
    its estimate within 0.05 of the truth 2 s after the fault (measured < 1e-3), no false detection."""
    m = paper_faults[(plant, "realloc")]
    assert not m["diverged"]
    assert max(m["rms_error_post_fault_m"]) <= 0.05, m["rms_error_post_fault_m"]
    det = m["fault_detection"]
    assert len(det["faults"]) == 3
    for f in det["faults"]:
        assert f["detected"] and f["detection_delay_s"] <= 0.5, f
        assert f["estimate_error_2s"] <= 0.05, f
    assert det["n_false_detections"] == 0, det["false_detections"]


def test_realloc_is_a_hundred_times_better_than_the_practical_variant(paper_faults):
    """2.0 m (ftc_practical) against ≈ 2 mm (realloc): the gap the additive estimate could not close."""
    for plant in PLANTS:
        practical = worst(paper_faults[(plant, "ftc_practical")]["rms_error_post_fault_m"])
        realloc = worst(paper_faults[(plant, "realloc")]["rms_error_post_fault_m"])
        assert practical / realloc >= 100.0, (plant, practical, realloc)


def test_compensation_on_top_of_realloc_does_not_help(paper_faults):
    """`ftc_realloc` stays bounded but is worse than `realloc` on both plants (measured 6.9–9.4 mm on
    MuJoCo and 5.1–7.4 mm on the paper plant, against 1.4–3.9 mm)."""
    for plant in PLANTS:
        both = paper_faults[(plant, "ftc_realloc")]
        assert not both["diverged"]
        assert worst(both["rms_error_post_fault_m"]) > worst(paper_faults[(plant, "realloc")]["rms_error_post_fault_m"])


# --- the envelope of one rotor (quadrotor 1, rotor 1) --------------------------------------


#: the levels on each side of each boundary, ρ = 0.5 for the ratio, and the deepest two (the full
#: sweep, `quadsim envelope`, is measured in docs/results.md; the suite keeps to what the claims need)
MUJOCO_LEVELS = {"nominal": [0.9, 0.8, 0.5, 0.1, 0.05], "ftc": [0.7, 0.6, 0.1, 0.05], "ftc_practical": [0.5, 0.3, 0.2, 0.1, 0.05]}


@pytest.fixture(scope="module")
def mujoco_envelope(tmp_path_factory):
    """The envelope on MuJoCo at the levels that decide each claim, as `quadsim envelope` flies them."""
    scenario = load_scenario("paper_triangle")
    runs, envelopes, feasibility = [], [], None
    for controller, levels in MUJOCO_LEVELS.items():
        rep = envelope(scenario, [controller], ["mujoco"], levels=levels, out_dir=tmp_path_factory.mktemp(controller))
        runs += rep["runs"]
        envelopes += rep["envelopes"]
        feasibility = rep["feasibility"]
    return {"runs": runs, "envelopes": envelopes, "feasibility": feasibility}


def _levels(report, plant):
    return {e["controller"]: e["envelope"] for e in report["envelopes"] if e["plant"] == plant}


def _rms(report, plant, controller, level):
    (r,) = [r for r in report["runs"] if (r["plant"], r["controller"], r["effectiveness"]) == (plant, controller, level)]
    return r["worst_rms_m"]


def test_envelope_levels_on_mujoco(mujoco_envelope):
    """Within 0.2 m worst RMS down to: `nominal` 0.9, `ftc` 0.7, `ftc_practical` 0.3 (docs/results.md):
    each passes at its level and fails at the next one swept."""
    assert _levels(mujoco_envelope, "mujoco") == {"nominal": 0.9, "ftc": 0.7, "ftc_practical": 0.3}


def test_practical_variant_is_far_better_than_nominal_at_half_effectiveness(mujoco_envelope):
    """At ρ = 0.5: 4.7 cm against 1.20 m, 25× (bound: ≤ 5 cm and ≥ 15×)."""
    practical = _rms(mujoco_envelope, "mujoco", "ftc_practical", 0.5)
    nominal = _rms(mujoco_envelope, "mujoco", "nominal", 0.5)
    assert practical <= 0.05 and nominal / practical >= 15.0, (practical, nominal)


def test_every_controller_diverges_at_the_deepest_level(mujoco_envelope):
    """At ρ = 0.05 every controller of the sweep diverges; at 0.1 only `ftc_practical` survives."""
    assert all(math.isinf(_rms(mujoco_envelope, "mujoco", c, 0.05)) for c in ("nominal", "ftc", "ftc_practical"))
    assert math.isinf(_rms(mujoco_envelope, "mujoco", "nominal", 0.1))
    assert math.isinf(_rms(mujoco_envelope, "mujoco", "ftc", 0.1))
    assert math.isfinite(_rms(mujoco_envelope, "mujoco", "ftc_practical", 0.1))


#: the paper plant is ~10× slower: only the levels on each side of each boundary, and ρ = 0.5
PAPER_LEVELS = {"nominal": [0.9, 0.8], "ftc": [0.7, 0.6], "ftc_practical": [0.3, 0.2]}


@pytest.fixture(scope="module")
def paper_envelope(tmp_path_factory):
    scenario = load_scenario("paper_triangle")
    runs = []
    for controller, levels in PAPER_LEVELS.items():
        rep = envelope(scenario, [controller], ["paper"], levels=levels, out_dir=tmp_path_factory.mktemp(controller))
        runs += rep["runs"]
    return {"runs": runs}


def test_envelope_boundaries_on_the_paper_plant(paper_envelope):
    """The same boundaries on the paper plant: each passes at its envelope level and fails one below."""
    for controller, levels in PAPER_LEVELS.items():
        passed = {r["effectiveness"]: r["passed"] for r in paper_envelope["runs"] if r["controller"] == controller}
        boundary = {"nominal": (0.9, 0.8), "ftc": (0.7, 0.6), "ftc_practical": (0.3, 0.2)}[controller]
        assert passed[boundary[0]] and not passed[boundary[1]], (controller, passed)


def test_plants_agree_on_the_envelope(mujoco_envelope, paper_envelope):
    """Where both plants stay bounded, the worst RMS agrees within 10 % (+2 mm for the healthy levels:
    measured 0.3 mm vs 2.5 mm for `nominal` at ρ = 1, the paper plant's first-order attitude term)."""
    for r in paper_envelope["runs"]:
        other = _rms(mujoco_envelope, "mujoco", r["controller"], r["effectiveness"])
        if math.isfinite(other) and math.isfinite(r["worst_rms_m"]):
            assert abs(other - r["worst_rms_m"]) <= 0.10 * max(other, r["worst_rms_m"]) + 0.003, (r, other)


#: `realloc` in the envelope: the deepest levels (the shallower ones are easier: measured monotone)
REALLOC_LEVELS = {"mujoco": [0.5, 0.1], "paper": [0.1]}


@pytest.fixture(scope="module")
def realloc_envelope(tmp_path_factory):
    scenario = load_scenario("paper_triangle")
    runs = []
    for plant, levels in REALLOC_LEVELS.items():
        runs += envelope(scenario, ["realloc"], [plant], levels=levels, out_dir=tmp_path_factory.mktemp(f"realloc_{plant}"))["runs"]
    return runs


def test_realloc_holds_within_five_centimetres_down_to_a_tenth(realloc_envelope):
    """Quadrotor 1, rotor 1: within 5 cm down to ρ = 0.1 on both plants (measured ≈ 2 mm at every level)."""
    for r in realloc_envelope:
        assert not r["diverged"] and r["worst_rms_m"] <= 0.05, r


def test_the_envelope_knows_where_hover_is_impossible(mujoco_envelope):
    """On the paper airframe (ω² ≤ 1000) hover with attitude control stays attainable down to
    ρ = 9.81/4 / 1000 = 0.00245 for one rotor: the feasibility boundary of the envelope figure."""
    bound = mujoco_envelope["feasibility"]["lowest_attainable_effectiveness"]
    assert bound == pytest.approx(9.81 / 4 / 1000, rel=1e-3)
