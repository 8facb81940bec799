"""Never flip, never fly a bad policy in silence: flight-stack limits, learning self-checks, one rule each.

- The thrust-vector limit against geometry computed here; the compensator's anti-windup.
- A ring of 30 that starts with every observer at zero (references metres away) flies 15 s
  with the limits and diverges without them (so the test can fail).
- A learner fed data that cannot identify the policy fails loudly, names the quadrotor,
  caches nothing, and nothing is flown.
- With contacts on, the learning flights keep the quadrotors apart: the same gains as
  with contacts off.
- One divergence rule (the fast check never passes what the norm rule stops), one pass rule.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from quadsim.controllers.attitude_reference import limit_thrust_vector
from quadsim.controllers.ftc import Compensator, CompensatorConfig

from quadsim.experiments.common import passes
from quadsim.learning import flights as flights_module
from quadsim.learning.cache import CacheSettings, learn_and_write, learned_policies
from quadsim.learning.learn import learn
from quadsim.learning.verification import LearningFailure
from quadsim.run import fly
from quadsim.scenario import load_scenario, parse_scenario
from quadsim.sim.plants.base import SANE_BOUNDS, TeamState, first_bad_quad, surely_sane

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
from bench_sim import ring_scenario  # noqa: E402

SHORT = ["plant=mujoco", "learning.attitude.duration=4", "learning.position.duration=6"]
TILT = np.deg2rad(35.0)


# --- the thrust-vector limit -----------------------------------------------------------------


def _tilt(u):
    return np.arctan2(np.linalg.norm(u[:, :2], axis=1), u[:, 2])


def test_inside_the_limits_nothing_changes():
    u = np.array([[1.0, -2.0, 9.81], [0.0, 0.0, 5.0]])
    out, limited = limit_thrust_vector(u, TILT, 0.0, 40.0)
    assert out is u and not limited.any()


def test_tilt_and_thrust_are_limited_with_vertical_priority():
    rng = np.random.default_rng(0)
    u = rng.normal(0.0, 30.0, (500, 3))
    out, limited = limit_thrust_vector(u, TILT, 1.0, 40.0)
    assert (_tilt(out) <= TILT + 1e-12).all()
    assert (np.linalg.norm(out, axis=1) <= 40.0 + 1e-9).all()
    assert (out[:, 2] >= np.cos(TILT) * 1.0 - 1e-12).all()  # never pointing down: the vehicle cannot flip
    # the vertical part is kept where it was attainable, the horizontal direction always
    ok = (u[:, 2] >= np.cos(TILT)) & (u[:, 2] <= 40.0)
    np.testing.assert_allclose(out[ok, 2], u[ok, 2], rtol=0, atol=0)
    moved = np.linalg.norm(out[:, :2], axis=1) > 1e-12
    cos = np.einsum("ni,ni->n", out[moved, :2], u[moved, :2]) / (
        np.linalg.norm(out[moved, :2], axis=1) * np.linalg.norm(u[moved, :2], axis=1)
    )
    np.testing.assert_allclose(cos, 1.0, atol=1e-12)
    assert limited[np.abs(_tilt(u)) > TILT + 1e-9].all()


def test_the_compensator_holds_its_estimate_where_the_input_was_cut():
    comp = Compensator(2, np.ones(3), CompensatorConfig(1.0, 0.0, mode="practical", per_channel=True, signed=True, u_hat_max=50))
    u_star = np.ones((2, 3))
    comp.step(0.0, u_star, 0.1)
    before = comp.u_hat.copy()
    comp.step(0.1, u_star, 0.1)
    comp.hold(np.array([True, False]))
    np.testing.assert_array_equal(comp.u_hat[0], before[0])  # held: no wind-up against the limit
    np.testing.assert_allclose(comp.u_hat[1], before[1] + 0.1)  # integrated as before


# --- large formations with ς(0) = 0 ---------------------------------------------------------------


def _ring(n: int, limits: dict | None = None):
    d = ring_scenario(n, 15.0)
    d["observer"]["initial_state"] = "zero"  # every reference starts metres away
    if limits is not None:
        d["controller"]["limits"] = limits
    return parse_scenario(d, f"ring{n}")


def _tilts(log):
    e = log["euler"]
    return np.arccos(np.clip(np.cos(e[..., 0]) * np.cos(e[..., 1]), -1.0, 1.0))


def test_a_ring_of_thirty_from_zero_observers_flies_within_the_tilt_limit():
    """The references start up to 6 m away.  The attitude reference never asks for more than 35°;
    the vehicles follow it within the attitude loop's tracking error (measured max 31.7°)."""
    result = fly(_ring(30))
    assert result.divergence is None
    er = result.log["euler_ref"]
    ref_tilt = np.arccos(np.clip(np.cos(er[..., 0]) * np.cos(er[..., 1]), -1.0, 1.0))
    assert ref_tilt.max() <= TILT + 1e-9
    assert _tilts(result.log).max() <= TILT


def test_without_limits_the_same_ring_flips():
    """The negative control: the exact inversion with no tilt limit turns a quadrotor over (0.2 s)."""
    result = fly(_ring(30, {"max_tilt_deg": None, "max_tilt_rate_deg": None}))
    assert result.divergence is not None and result.divergence.time < 1.0


# --- learning that knows when it failed -------------------------------------------------------------


def test_corrupted_flight_data_fail_loudly_and_nothing_is_cached(tmp_path, monkeypatch):
    """Quadrotor 2's position-flight inputs replaced by noise: its learned policy cannot predict the
    held-back intervals, the learner says so, names it, writes the report marked failed, caches nothing."""
    real = flights_module.position_flight

    def corrupted(*args, **kwargs):
        data, samples = real(*args, **kwargs)
        data.U[1] = np.random.default_rng(1).normal(0.0, 3.0, data.U[1].shape)
        return data, samples

    monkeypatch.setattr("quadsim.learning.learn.position_flight", corrupted)
    scenario = load_scenario("paper_triangle", SHORT)
    cache = CacheSettings(tmp_path / "cache")
    with pytest.raises(LearningFailure) as exc:
        learn_and_write(scenario, tmp_path / "out", cache=cache)
    msg = str(exc.value)
    assert "quadrotor 2" in msg and "position" in msg
    report = exc.value.report
    assert report["failed"] is True and {f["quad"] for f in report["failures"]} == {2}
    assert (tmp_path / "out" / "learning_report.json").is_file() and not (tmp_path / "out" / "policy.npz").exists()
    assert not (tmp_path / "cache").exists()
    with pytest.raises(LearningFailure):  # and `run` never flies it: learning is asked again, fails again
        learned_policies(scenario, cache=cache)
    assert not (tmp_path / "cache").exists()


def test_too_few_iterations_is_a_failure_not_a_policy():
    with pytest.raises(LearningFailure, match="did not converge in 2 iterations"):
        learn(load_scenario("paper_triangle", [*SHORT, "learning.max_iterations=2"]))


def test_contacts_do_not_change_what_is_learned():
    """Each quadrotor learns at its own station when contacts are on: nothing collides, and the
    gains equal those learned with contacts off (error coordinates are translation invariant;
    measured identical to 1e-12)."""
    _, off, _ = learn(load_scenario("paper_triangle", SHORT))
    _, on, _ = learn(load_scenario("paper_triangle", [*SHORT, "physics.contacts=true"]))
    for a, b in zip(off["quads"], on["quads"]):
        for sub in ("attitude", "position"):
            np.testing.assert_allclose(b[sub]["gain"], a[sub]["gain"], rtol=1e-6, atol=1e-9)


# --- one definition of each rule ------------------------------------------------------------------------


def test_the_fast_divergence_check_never_passes_what_the_norm_rule_stops():
    rng = np.random.default_rng(3)
    bound = SANE_BOUNDS["max_position"]
    for scale in (0.3, 0.56, 0.58, 0.7, 1.2):
        p = rng.uniform(-1, 1, (50, 3)) * scale * bound
        state = TeamState(p, np.zeros((50, 3)), np.zeros((50, 3)), np.zeros((50, 3)))
        if surely_sane(state, **SANE_BOUNDS):
            assert first_bad_quad(state, **SANE_BOUNDS) is None
    # the case the old per-component rule let through: every component below the bound, the norm above
    state = TeamState(np.array([[0.8e4, 0.8e4, 0.0]]), np.zeros((1, 3)), np.zeros((1, 3)), np.zeros((1, 3)))
    assert not surely_sane(state, **SANE_BOUNDS) and first_bad_quad(state, **SANE_BOUNDS) is not None


def test_one_pass_rule_for_compare_and_envelope():
    assert passes(0.2, 0.2) is True and passes(0.2000001, 0.2) is False
    assert passes(float("inf"), 0.2) is False and passes(None, 0.2) is None


def test_the_last_log_row_has_its_own_commands(load_paper):
    scenario = load_paper("duration=1", "faults=[]", "controller.name=model_based")
    log = fly(scenario).log
    assert not np.array_equal(log["rotor_cmd"][-1], log["rotor_cmd"][-2])


@pytest.mark.slow
def test_swarm100_flies_its_faults_from_zero_observers():
    """The 100-quadrotor grid (sparse digraph, four pinned, ten faulty rotors at 50 % from 4 s), every
    observer starting at zero, 6 s with the model's policies: no divergence, the tilt reference within
    35°, every faulty rotor named (measured 85 ms) and no false detection."""
    from quadsim.output.metrics import compute_metrics

    scenario = load_scenario("swarm100", ["duration=6", "controller.policy=model"])
    assert scenario.n_quads == 100 and int(np.count_nonzero(scenario.graph.pin_gains)) == 4
    links = np.count_nonzero(np.asarray(scenario.graph.adjacency), axis=1)
    assert links.max() <= 3 and (links[1:] >= 1).all()
    result = fly(scenario)
    assert result.divergence is None
    er = result.log["euler_ref"]
    assert np.arccos(np.clip(np.cos(er[..., 0]) * np.cos(er[..., 1]), -1, 1)).max() <= TILT + 1e-9
    det = compute_metrics(scenario, result)["fault_detection"]
    assert len(det["faults"]) == 10 and all(f["detected"] and f["detection_delay_s"] <= 0.5 for f in det["faults"])
    assert det["n_false_detections"] == 0


def test_the_3d_figure_has_equal_axes_and_the_slots(tmp_path, load_paper):
    """A metre is a metre on every axis of Fig. 2 (a 3 m square looks square), and the slots are drawn."""
    import matplotlib

    matplotlib.use("Agg")
    from unittest import mock

    from quadsim.output import figures

    log = fly(load_paper("duration=1", "faults=[]", "controller.name=model_based")).log
    captured = {}
    real_save = figures.save

    def keep(fig, path):
        captured["ax"] = fig.axes[0]
        return real_save(fig, path)

    with mock.patch.object(figures, "save", keep):
        figures.trajectories_3d(log, tmp_path / "fig2.png")
    ax = captured["ax"]
    spans = [np.diff(lim)[0] for lim in (ax.get_xlim(), ax.get_ylim(), ax.get_zlim())]
    np.testing.assert_allclose(spans, spans[0], rtol=1e-9)
    assert "desired slots" in [t.get_text() for t in ax.get_legend().get_texts()]
