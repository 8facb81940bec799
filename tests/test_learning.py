"""The learning pipeline (Algorithms 3.2/3.3 on flight data) on the real plants.

The grade of what was learned comes from an oracle this file computes itself: the optimal
gain of the augmented double integrator (12 states ``X = [x; dx; x_r; dx_r]``, cost on
``e = x − x_r``, discount α) from ``scipy.linalg.solve_continuous_are`` on ``A − α/2·I``,
with ``b_p = k_w/m`` and ``b_τ`` read from the MuJoCo model (mass, inertia, actuator gain
and gear, rotor sites) — not from ``quadsim.learning.oracle`` or ``quadsim.sim.airframe``.

Learning the paper scenario takes ~10–25 s per plant, so each plant is learned once per
module (not through the cache, so old cache files cannot matter).
"""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from math import comb
from pathlib import Path

import mujoco
import numpy as np
import pytest
from scipy.linalg import solve_continuous_are

import quadsim.learning.cache as learning_cache
from quadsim.learning.cache import CacheSettings, learn_and_write
from quadsim.learning.flights import LearningError
from quadsim.learning.learn import learn
from quadsim.learning.policy_npz import load_policy, load_policy_file
from quadsim.output.metrics import compute_metrics
from quadsim.run import fly
from quadsim.scenario import load_scenario

REPO = Path(__file__).resolve().parents[1]
PAPER = REPO / "scenarios" / "paper_triangle.yaml"
AIRFRAME_XML = REPO / "models" / "paper_quad" / "paper_quad.xml"
PLANTS = ("paper", "mujoco")

#: Largest relative gain error ‖K − K*‖_F/‖K*‖_F per quadrotor: what the method gives here, with
#: a margin of 2 on the worst quadrotor measured (seed 0; docs/learning.md).  Measured:
#: - paper plant, position 0.46–0.82 %: the first-order error of holding R(Θ)e3 over an RK4 step;
#: - paper plant, attitude 0.09–0.24 %: the O(h²) trapezoid quadrature of (24);
#: - MuJoCo, position 0.04 %: quadrature only;
#: - MuJoCo, attitude 1.2–3.4 %: the rigid body's tan θ yaw-to-roll coupling that a linear actor
#:   cannot represent (decision D8) — the Euler-angle dynamics are a double integrator only at hover.
MAX_ERROR = {"paper": {"position": 0.016, "attitude": 0.005}, "mujoco": {"position": 0.001, "attitude": 0.068}}

#: A short learning configuration: 80 attitude / 120 position intervals of 0.05 s, more than
#: the 39 / 49 unknowns (checked in the tests that use it).
SHORT = ["learning.attitude.duration=4", "learning.position.duration=6"]

E3 = np.array([0.0, 0.0, 1.0])


# --- the oracle, from the MJCF and scipy only --------------------------------------------


def mjcf_numbers(path: Path = AIRFRAME_XML) -> dict:
    """Input gains of (6) from the MuJoCo model itself.

    Rotor ``k`` (a ``motor`` on a site, ``ctrl`` = ω²) applies the wrench ``gain·ctrl·gear``
    at its site: force ``k_w ω² e3`` and torque ``(r_k − c) × k_w ω² e3 + k_w ω² gear[3:]``
    about the centre of mass ``c``.  With ``ω² = G⁻¹ [u_τ; u_z]`` and ``G`` of eq. (4),
    ``J ω̇ = T G⁻¹[:, :3] u_τ`` (at rest), so ``b_τ = J⁻¹ T G⁻¹[:, :3]`` — which must come out
    diagonal — and ``b_p = k_w / m``.
    """
    m = mujoco.MjModel.from_xml_path(str(path))
    body = m.body("quad").id
    mass = float(m.body_mass[body])
    assert np.allclose(m.body_iquat[body], [1, 0, 0, 0]), "principal axes must be the body axes"
    inertia = m.body_inertia[body].copy()
    acts = [m.actuator(f"thrust{k}").id for k in range(1, 5)]
    gain = m.actuator_gainprm[acts, 0]
    gear = m.actuator_gear[acts]
    assert np.all(m.actuator_trntype[acts] == mujoco.mjtTrn.mjTRN_SITE)
    sites = m.site_pos[m.actuator_trnid[acts, 0]] - m.body_ipos[body]
    assert np.allclose(m.site_quat[m.actuator_trnid[acts, 0]], [1, 0, 0, 0])
    force = gain[:, None] * gear[:, :3]  # (4, 3) per unit ω², body frame
    torque = np.cross(sites, force) + gain[:, None] * gear[:, 3:]  # (4, 3)
    G = np.array([[0, 1, 0, -1], [1, 0, -1, 0], [1, -1, 1, -1], [1, 1, 1, 1]], dtype=float)  # eq. (4)
    G_inv = np.linalg.inv(G)
    torque_per_input = torque.T @ G_inv[:, :3]  # (3, 3): body torque per unit u_τ
    b_tau_matrix = torque_per_input / inertia[:, None]
    assert np.allclose(b_tau_matrix, np.diag(np.diag(b_tau_matrix)), atol=1e-12), b_tau_matrix
    thrust_per_uz = force.T @ G_inv[:, 3]  # body force per unit u_z
    assert np.allclose(thrust_per_uz[:2], 0.0) and np.allclose(gain, gain[0])
    return {
        "mass": mass,
        "k_w": float(gain[0]),
        "g": float(-m.opt.gravity[2]),
        "b_p": np.full(3, thrust_per_uz[2] / mass),
        "b_tau": np.diag(b_tau_matrix).copy(),
    }


def riccati_gain(b: np.ndarray, Q: np.ndarray, R: np.ndarray, alpha: float) -> np.ndarray:
    """3×12 optimal gain ``u = −K X`` of the discounted tracking problem on the augmented model."""
    A = np.zeros((12, 12))
    A[0:3, 3:6] = np.eye(3)  # ẋ = dx
    A[6:9, 9:12] = np.eye(3)  # ẋ_r = dx_r, d(dx_r)/dt = 0
    B = np.zeros((12, 3))
    B[3:6] = np.diag(b)  # d(dx)/dt = b ⊙ u
    C = np.hstack([np.eye(3), np.zeros((3, 3)), -np.eye(3), np.zeros((3, 3))])  # e = x − x_r
    P = solve_continuous_are(A - 0.5 * alpha * np.eye(12), B, C.T @ Q @ C, R)
    return np.linalg.solve(R, B.T @ P)


AIRFRAME = mjcf_numbers()


def test_oracle_inputs_are_the_paper_numbers():
    """Section 4: b_p = 1, b_τ = diag(41, 41, 113) — the MJCF reading above is not off by a factor."""
    np.testing.assert_allclose(AIRFRAME["b_p"], 1.0, rtol=1e-9)
    np.testing.assert_allclose(AIRFRAME["b_tau"], [41.0, 41.0, 113.0], rtol=1e-9)


# --- one learning per plant, shared by the module -------------------------------------------


@pytest.fixture(scope="module", params=PLANTS)
def learned(request):
    """(plant, scenario, policies, report) of the full paper learning on one plant.

    Through the policy cache, whose key hashes every learning source and model file (so a
    cached entry is this code's own result): the results tests then fly the same policies
    without learning them again.
    """
    scenario = load_scenario(PAPER, [f"plant={request.param}"])
    cache = CacheSettings()
    npz, rep = cache.paths(scenario)
    if npz.is_file() and rep.is_file():
        return request.param, scenario, load_policy_file(npz), json.loads(rep.read_text())
    policies, report, arrays = learn(scenario)
    learning_cache._store_cache(cache, scenario, arrays, report)
    return request.param, scenario, policies, json.loads(rep.read_text())  # as stored: JSON, like the cached path


POSITION_ORDER = ["p_x", "p_y", "p_z", "v_x", "v_y", "v_z", "pr_x", "pr_y", "pr_z", "vr_x", "vr_y", "vr_z"]
ATTITUDE_ORDER = ["phi", "theta", "psi", "dphi", "dtheta", "dpsi", "phi_r", "theta_r", "psi_r", "dphi_r", "dtheta_r", "dpsi_r"]


def _oracle(scenario, name: str) -> np.ndarray:
    sub = getattr(scenario.controller, name)
    b = AIRFRAME["b_p"] if name == "position" else AIRFRAME["b_tau"]
    return riccati_gain(b, np.diag(sub.Q), np.diag(sub.R), sub.alpha)


def _n_unknowns(scenario, name: str) -> int:
    """n_φ + 3 n_ψ: monomials of total degree d in n variables number C(n + d − 1, d)."""
    phase = getattr(scenario.learning, name)
    n = 6 if phase.coordinates == "error" else 12
    count = lambda degrees: sum(comb(n + d - 1, d) for d in set(degrees))  # noqa: E731
    return count(phase.critic_degrees) + 3 * count(phase.actor_degrees)


@pytest.mark.parametrize("name", ["position", "attitude"])
def test_learned_gains_match_riccati(learned, name):
    """Relative gain error, recomputed here, within the acceptance bound for every quadrotor."""
    plant, scenario, _, report = learned
    oracle = _oracle(scenario, name)
    errors = []
    for q in report["quads"]:
        entry = q[name]
        assert entry["state_order"] == (POSITION_ORDER if name == "position" else ATTITUDE_ORDER)
        gain = np.asarray(entry["gain"], dtype=float)
        assert gain.shape == (3, 12)
        err = float(np.linalg.norm(gain - oracle) / np.linalg.norm(oracle))
        errors.append(err)
        # the report's own oracle and error agree with this file's (Riccati solutions of the
        # same 12-state problem: agreement to ~1e−9 relative is the ARE solver's accuracy)
        np.testing.assert_allclose(np.asarray(entry["oracle_gain"]), oracle, rtol=1e-8, atol=1e-8)
        assert entry["relative_error"] == pytest.approx(err, rel=1e-6, abs=1e-9)
    print(f"{plant} {name} relative errors: {[round(e, 5) for e in errors]}")
    assert max(errors) <= MAX_ERROR[plant][name], (plant, name, errors)


@pytest.mark.parametrize("name", ["position", "attitude"])
def test_least_squares_is_well_posed(learned, name):
    """Full rank = n_φ + 3 n_ψ (counted here), a finite condition number, ≥ 1 iteration, converged."""
    _, scenario, _, report = learned
    for q in report["quads"]:
        e = q[name]
        assert e["n_unknowns"] == _n_unknowns(scenario, name)
        assert e["rank"] == e["n_unknowns"]
        assert e["n_intervals"] == round(getattr(scenario.learning, name).duration / scenario.learning.interval)
        assert e["n_intervals"] >= e["n_unknowns"]
        assert np.isfinite(e["condition_number"]) and e["condition_number"] >= 1.0
        assert e["condition_number"] <= scenario.learning.max_condition
        assert e["iterations"] >= 1
        assert e["converged"] is True


def test_learned_hover_command(learned):
    """The measured hover command is within 3 % ("a few %") of m g / k_w.

    Sharper: the position actor is affine, and at zero tracking error it outputs the deviation
    from that measured trim that holds the quadrotor, so u_h + v*(0)_z must be m g / k_w.  The
    discounted optimum of ẍ = b v + c (c = b u_h − g) has v*(0) = −R⁻¹Bᵀp with
    p = −(A − BK − αI)⁻ᵀ P [0; c]; for Q = 10, α = 0.1 that is −0.997 c/b (linear in c), so the
    discount moves the total by 0.3 % of c ≈ 3e−4 (|c| ≤ 0.1); what remains is the learning error
    of the affine term.  Bound: 0.5 % of m g/k_w (≈ 0.05), half the trim's own offset, so a
    learner that ignored gravity in the actor (v*(0) = 0) would fail it.
    """
    _, _, policies, _ = learned
    hover = AIRFRAME["mass"] * AIRFRAME["g"] / AIRFRAME["k_w"]
    np.testing.assert_allclose(policies.hover_command, hover, rtol=0.03)
    total = policies.hover_command + policies.position.at_zero()[:, 2]
    np.testing.assert_allclose(total, hover, rtol=0.005)
    np.testing.assert_allclose(policies.position.at_zero()[:, :2], 0.0, atol=0.005 * hover)


# --- flying the learned policies ----------------------------------------------------------------

FLIGHT = ["controller.name=nominal", "faults=[]", "duration=6"]
BASELINE = ["controller.name=model_based", "faults=[]", "duration=6"]
LEADERS = {
    "paper_leader": [],  # [1, 1, 1] m/s: the learning reference was a random piecewise-linear one
    "other_leader": ["leader.initial_state=[0,0,0,-1,2,0.5]"],
}


@pytest.mark.parametrize("leader", sorted(LEADERS))
def test_learned_policies_fly_like_model_based(learned, leader):
    """No fault: formation errors at 4 s within max(20 %, 5 mm) of the model-based baseline's.

    Both runs start from the paper's initial positions, so at 4 s each quadrotor is still
    converging (errors of mm to cm); a gain within ~1–3 % of the optimum changes that error by
    a similar fraction, far inside 20 %.  The 5 mm floor covers quadrotors already within mm.
    Neither reference — the paper leader nor the other velocity — was seen during learning.
    """
    plant, _, policies, _ = learned
    over = [f"plant={plant}"] + LEADERS[leader]
    sc_learned = load_scenario(PAPER, over + FLIGHT)
    sc_model = load_scenario(PAPER, over + BASELINE)
    m_learned = compute_metrics(sc_learned, fly(sc_learned, policies=policies))
    m_model = compute_metrics(sc_model, fly(sc_model))
    assert not m_learned["diverged"] and not m_model["diverged"]
    got = np.array(m_learned["formation_error_at_4s_m"])
    ref = np.array(m_model["formation_error_at_4s_m"])
    print(f"{plant} {leader}: learned {got.round(5)} model {ref.round(5)}")
    assert np.all(np.abs(got - ref) <= np.maximum(0.2 * ref, 0.005)), (got, ref)


# --- poor excitation is an error ----------------------------------------------------------------


def test_too_short_attitude_flight_is_an_error():
    """1 s of data = 20 intervals < 39 unknowns: the message names the quadrotor, the subsystem
    and what to change.  (Fast: only the attitude flight is flown.)"""
    scenario = load_scenario(PAPER, ["plant=mujoco", "learning.attitude.duration=1"])
    with pytest.raises(LearningError) as info:
        learn(scenario)
    msg = str(info.value)
    assert "quadrotor 1" in msg and "attitude subsystem" in msg
    assert "learning.attitude" in msg
    assert "rank 20 of 39" in msg
    assert "intervals" in msg and "exploration" in msg


def test_unexcited_position_flight_is_an_error():
    """Exploration and reference motion 1e−9: the position data carry no information beyond the
    constant (gravity) features — an ill-conditioned LS, reported for the position subsystem."""
    scenario = load_scenario(
        PAPER,
        [
            "plant=mujoco",
            "learning.attitude.duration=4",
            "learning.position.duration=4",
            "learning.position.exploration.amplitude=1e-9",
            "learning.position.reference_amplitude=1e-9",
        ],
    )
    with pytest.raises(LearningError) as info:
        learn(scenario)
    msg = str(info.value)
    assert "position subsystem" in msg and "quadrotor 1" in msg
    assert "learning.position" in msg
    assert "condition number" in msg and "exploration" in msg


# --- determinism, policy.npz and learning_report.json ------------------------------------------

REPORT_FIELDS = {"Q", "R", "alpha", "iterations", "rank", "condition_number", "state_order", "gain", "oracle_gain", "relative_error"}


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    """``learn_and_write`` on the short configuration (MuJoCo), with the cache in a temp folder;
    also captures the PolicySet that ``learn`` returned inside it."""
    scenario = load_scenario(PAPER, ["plant=mujoco"] + SHORT)
    out = tmp_path_factory.mktemp("learned")
    captured = {}
    real_learn = learning_cache.learn

    def spy(sc, progress=False):
        captured["result"] = real_learn(sc, progress=progress)
        return captured["result"]

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(learning_cache, "learn", spy)
        report = learn_and_write(scenario, out / "run", cache=CacheSettings(out / "cache"))
    return scenario, out, report, captured["result"]


def test_short_configuration_is_still_well_posed(written):
    scenario, _, report, _ = written
    for q in report["quads"]:
        for name in ("position", "attitude"):
            assert q[name]["rank"] == q[name]["n_unknowns"] == _n_unknowns(scenario, name)
            assert q[name]["n_intervals"] >= 2 * q[name]["n_unknowns"]
            assert q[name]["converged"] is True


def test_learning_is_deterministic(written):
    """Same seed, same scenario: bit-identical weights, hover and gains."""
    scenario, _, _, (_, report1, arrays1) = written
    _, report2, arrays2 = learn(scenario)
    for key in arrays1:
        if key == "meta":
            assert str(arrays1[key]) == str(arrays2[key])
        else:
            np.testing.assert_array_equal(arrays1[key], arrays2[key], err_msg=key)
    for q1, q2 in zip(report1["quads"], report2["quads"]):
        for name in ("position", "attitude"):
            np.testing.assert_array_equal(q1[name]["gain"], q2[name]["gain"])


def test_another_seed_gives_other_data(written):
    """The determinism above is not the learner ignoring its random numbers: seed 1 differs."""
    scenario, _, _, (_, _, arrays1) = written
    other = load_scenario(PAPER, ["plant=mujoco", "seed=1"] + SHORT)
    _, _, arrays2 = learn(other)
    assert not np.array_equal(arrays1["position_actor_weights"], arrays2["position_actor_weights"])
    assert not np.array_equal(arrays1["attitude_actor_weights"], arrays2["attitude_actor_weights"])


def test_learn_and_write_outputs(written):
    """policy.npz + learning_report.json, the report's fields per quadrotor and subsystem, and the
    cache written where CacheSettings points (here a temp folder, never the repository's)."""
    scenario, out, report, _ = written
    run = out / "run"
    assert (run / "policy.npz").is_file()
    on_disk = json.loads((run / "learning_report.json").read_text())
    assert len(on_disk["quads"]) == scenario.n_quads
    for q in on_disk["quads"]:
        for name in ("position", "attitude"):
            entry = q[name]
            assert REPORT_FIELDS <= set(entry), REPORT_FIELDS - set(entry)
            sub = getattr(scenario.controller, name)
            assert entry["Q"] == list(sub.Q) and entry["R"] == list(sub.R) and entry["alpha"] == sub.alpha
            assert np.asarray(entry["gain"]).shape == (3, 12)
            assert np.asarray(entry["oracle_gain"]).shape == (3, 12)
            assert len(entry["state_order"]) == 12
            oracle = _oracle(scenario, name)
            np.testing.assert_allclose(entry["oracle_gain"], oracle, rtol=1e-8, atol=1e-8)
            err = np.linalg.norm(np.asarray(entry["gain"]) - oracle) / np.linalg.norm(oracle)
            assert entry["relative_error"] == pytest.approx(err, rel=1e-6, abs=1e-9)
            assert np.isfinite(entry["condition_number"])  # JSON null would mean non-finite
        for name in ("position", "attitude"):  # the file holds what learn_and_write returned
            np.testing.assert_array_equal(q[name]["gain"], report["quads"][q["quad"] - 1][name]["gain"])
    cached = list((out / "cache").glob("*.npz"))
    assert len(cached) == 1


def test_policy_file_round_trip(written):
    """load_policy(policy.npz) acts exactly like the PolicySet learned, on random states."""
    scenario, out, _, (policies, _, _) = written
    loaded = load_policy(out / "run" / "policy.npz", scenario)
    rng = np.random.default_rng(5)
    for _ in range(5):
        X = rng.normal(size=(scenario.n_quads, 12)) * np.r_[np.full(6, 2.0), np.full(6, 0.3)]
        # same float64 weights through the same code: identical up to evaluation order
        np.testing.assert_allclose(loaded.position(X), policies.position(X), rtol=1e-13, atol=1e-13)
        np.testing.assert_allclose(loaded.attitude(X), policies.attitude(X), rtol=1e-13, atol=1e-13)
    np.testing.assert_array_equal(loaded.hover_command, policies.hover_command)


# --- an airframe without actuator limits --------------------------------------------------------


def test_learning_on_an_airframe_without_limits(tmp_path):
    """The same airframe with ``ctrllimited="false"``: the learner must record what was applied."""
    tree = ET.parse(AIRFRAME_XML)
    for motor in tree.iter("motor"):
        if "ctrllimited" in motor.attrib or "ctrlrange" in motor.attrib:
            motor.set("ctrllimited", "false")
            motor.attrib.pop("ctrlrange", None)
    path = tmp_path / "unlimited_quad.xml"
    tree.write(path)
    m = mujoco.MjModel.from_xml_path(str(path))
    assert not m.actuator_ctrllimited.any()
    scenario = load_scenario(PAPER, ["plant=mujoco", f"airframe={path}"] + SHORT)
    _, report, _ = learn(scenario)
    oracle = _oracle(scenario, "position")
    errors = [np.linalg.norm(np.asarray(q["position"]["gain"]) - oracle) / np.linalg.norm(oracle) for q in report["quads"]]
    assert max(errors) <= MAX_ERROR["mujoco"]["position"], errors


#: Largest relative row error ‖B̂_row − B_row‖/‖B_row‖ of the learned input map (rows f, ω̇x, ω̇y, ω̇z)
#: against the model's diag(b_p, b_τ) G_m, twice the worst measured (seed 0).  MuJoCo: f and ω̇z
#: exact to round-off, ω̇x, ω̇y 1–4.5 % (the gyroscopic term ω × Iω of the rigid body, absent from
#: B).  Paper plant: its Euler-coordinate model Θ̈ = b_τ u − J⁻¹C dΘ differs from the body rates'
#: ω̇ = W Θ̈ + Ẇ Θ̇ by the Ẇ and Coriolis terms: 5–14 % on the torque rows.
MAX_MAP_ERROR = {"mujoco": (1e-3, 0.09, 0.09, 1e-3), "paper": (1e-3, 0.29, 0.29, 0.12)}


def test_learned_input_map_matches_the_model(learned):
    """The map ``y = B ω²`` the re-allocating controller inverts, learned from the same flights."""
    plant, scenario, policies, report = learned
    m = AIRFRAME
    G = np.array([[0, 1, 0, -1], [1, 0, -1, 0], [1, -1, 1, -1], [1, 1, 1, 1]], dtype=float)  # eq. (4)
    oracle = np.diag([m["b_p"][0], *m["b_tau"]]) @ G[[3, 0, 1, 2]]  # outputs [f, ω̇x, ω̇y, ω̇z]
    for i, q in enumerate(report["quads"]):
        B = policies.input_map.B[i]
        rows = np.linalg.norm(B - oracle, axis=1) / np.linalg.norm(oracle, axis=1)
        np.testing.assert_allclose(q["input_map"]["relative_error"], rows, rtol=1e-9)
        assert (rows <= np.array(MAX_MAP_ERROR[plant])).all(), (plant, i + 1, rows)
