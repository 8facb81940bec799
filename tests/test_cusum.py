"""The CUSUM fault detector (controllers/detectors.py) and its calibration (quadsim calibrate-detector).

Independent answers: the textbook recursion written out here as a plain Python loop (Page
1954); Siegmund's approximation of the average run length for i.i.d. Gaussian data; Wald's
identity with Lorden's overshoot bound for the delay after a step change; and, for the
calibration, flights of the calibrated scenario itself.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from quadsim.controllers.detectors import CUSUM, THRESHOLD, CusumDetector, CusumLaw, FaultDetector, detect
from quadsim.controllers.effectiveness import EffectivenessEstimator
from quadsim.controllers.formation_plan import EffectivenessLaw, EffectivenessState
from scipy.stats import norm


def textbook(law: CusumLaw, times, rho, std):
    """Page's one-sided CUSUM, the held alarm and its hysteresis, one rotor at a time, in plain Python."""
    T, n, _ = rho.shape
    s_out = np.zeros((T, n, 4))
    flags_out = np.zeros((T, n, 4), dtype=bool)
    first = np.full((n, 4), np.nan)
    s = np.zeros((n, 4))
    flag = np.zeros((n, 4), dtype=bool)
    since = [[None] * 4 for _ in range(n)]
    for k, t in enumerate(times):
        if t >= law.arm:
            for q in range(n):
                for j in range(4):
                    x = (1.0 - rho[k, q, j] - law.drift) / std[k, q, j]
                    s[q, j] = max(0.0, s[q, j] + x - law.reference)
                top = max(range(4), key=lambda j: (s[q, j], -j))  # the largest, the first of equals
                for j in range(4):
                    tested = s[q, j] if (j == top or not law.isolate) else 0.0
                    above = tested > law.h
                    since[q][j] = (since[q][j] if since[q][j] is not None else t) if above else None
                    if above and t - since[q][j] >= law.hold - 1e-9 * max(1.0, law.hold):
                        if not flag[q, j] and math.isnan(first[q, j]):
                            first[q, j] = t
                        flag[q, j] = True
                    if tested <= law.release_ratio * law.h:
                        flag[q, j] = False
        s_out[k] = s
        flags_out[k] = flag
    return s_out, flags_out, first


def run_kernel(law, times, rho, std):
    det = CusumDetector(rho.shape[1], law)
    s, flags = np.empty_like(rho), np.empty(rho.shape, dtype=bool)
    for k, t in enumerate(times):
        flags[k] = det.update(t, rho[k], std[k])
        s[k] = det.statistic
    return s, flags, det.first_detection_time


@pytest.mark.parametrize("isolate", [False, True])
def test_kernel_is_the_textbook_recursion(isolate):
    """Random estimates dipping in and out of a fault: the statistic, every flag and the first raise
    times agree with the plain loop (the same operations in the same order: to 1e-12 relative)."""
    rng = np.random.default_rng(3)
    T, n, dt = 1500, 3, 0.004
    times = np.arange(T) * dt
    rho = 1.0 + 0.03 * rng.standard_normal((T, n, 4))
    rho[400:440, 0, 1] -= 0.3  # a dip that alarms and clears
    rho[900:905, 1, 2] -= 0.5  # a burst: s stays above h well past it (it decays by about κ per sample)
    rho[1000:, 2, 3] -= 0.25  # a fault that stays
    rho[1010:1100, 2, 1] -= 0.15  # and a smaller dip on another rotor of that quadrotor
    std = 0.02 + 0.05 * rng.random((T, n, 4))
    law = CusumLaw(drift=0.02, reference=0.5, h=20.0, hold=0.04, release_ratio=0.4, arm=0.2, isolate=isolate)
    s_ref, flags_ref, first_ref = textbook(law, times, rho, std)
    s, flags, first = run_kernel(law, times, rho, std)
    np.testing.assert_allclose(s, s_ref, rtol=1e-12, atol=0)
    np.testing.assert_array_equal(flags, flags_ref)
    np.testing.assert_array_equal(first, first_ref)
    assert flags_ref[:, 0, 1].any() and not flags_ref[-1, 0, 1], "the dip alarms, then clears"
    assert flags_ref[-1, 2, 3], "the fault stays flagged"
    assert flags_ref[:, 2, 1].any() != isolate, "the smaller dip beside it is flagged only without isolation"


def siegmund_arl(delta: float, h: float) -> float:
    """Siegmund's approximation of the CUSUM's average run length, increments N(delta, 1), b = h + 1.166."""
    b = h + 1.166
    if abs(delta) < 1e-12:
        return b * b
    return (math.exp(-2 * delta * b) + 2 * delta * b - 1) / (2 * delta * delta)


def run_lengths(mu: float, kappa: float, h: float, chains: int, max_steps: int, seed: int) -> np.ndarray:
    """Samples to the first alarm of ``chains`` independent CUSUMs on i.i.d. N(mu, 1) increments (hold 0)."""
    rng = np.random.default_rng(seed)
    law = CusumLaw(drift=0.0, reference=kappa, h=h, hold=0.0, release_ratio=0.0, arm=0.0, isolate=False)
    det = CusumDetector(chains // 4, law)
    std = np.ones((chains // 4, 4))
    for k in range(1, max_steps + 1):
        x = mu + rng.standard_normal((chains // 4, 4))
        det.update(float(k), 1.0 - x, std)  # (1 − ρ̂ − 0)/1 = x
        if not np.isnan(det.first_detection_time).any():
            break
    first = det.first_detection_time.ravel()
    assert not np.isnan(first).any(), "a chain ran past max_steps (censored)"
    return first


@pytest.mark.parametrize(("mu", "h"), [(0.0, 4.0), (1.0, 4.0), (0.0, 3.0)])
def test_average_run_length_is_siegmunds(mu, h):
    """Mean run length of 8000 chains (κ = 0.5) against Siegmund's formula.  Tolerance: 4 standard
    errors of the sample mean (run lengths are near-geometric: sd ≈ mean) plus 2 % for the
    approximation itself (it is within 1 % of the exact integral-equation values here, e.g. 338.1
    against 336 for h = 4)."""
    kappa, chains = 0.5, 8000
    arl = siegmund_arl(mu - kappa, h)
    lengths = run_lengths(mu, kappa, h, chains, max_steps=int(20 * arl) + 100, seed=11)
    se = lengths.std(ddof=1) / math.sqrt(chains)
    assert abs(lengths.mean() - arl) <= 4 * se + 0.02 * arl, (lengths.mean(), arl, se)


def test_delay_after_a_step_is_within_walds_bound():
    """After a shift to N(μ₁, 1) the CUSUM from s = 0 crosses h no later than the unreflected walk,
    whose mean crossing time is (h + E[overshoot])/Δ (Wald), with E[overshoot] ≤ E[(X⁺)²]/E[X]
    (Lorden 1970) for increments X ~ N(Δ, 1).  The sample mean (4 standard errors of slack) is
    below that bound and above h/Δ − 1 (the walk needs h/Δ samples of its mean drift)."""
    mu1, kappa, h, chains = 1.5, 0.5, 8.0, 8000
    delta = mu1 - kappa
    lengths = run_lengths(mu1, kappa, h, chains, max_steps=200, seed=5)
    overshoot = ((delta**2 + 1) * norm.cdf(delta) + delta * norm.pdf(delta)) / delta
    bound = (h + overshoot) / delta
    se = lengths.std(ddof=1) / math.sqrt(chains)
    assert lengths.mean() - 4 * se <= bound, (lengths.mean(), bound)
    assert lengths.mean() + 4 * se >= h / delta - 1, (lengths.mean(), h / delta)


def test_hold_time_and_hysteresis():
    """Noiseless: s climbs Δ per sample, so it first exceeds h at k₀ = ⌊h/Δ⌋ + 1 and the flag rises
    ``hold`` later, exactly; a burst above h shorter than the hold raises nothing; the flag drops at
    the first sample with s ≤ release_ratio · h (s falls κ per sample once ρ̂ = 1)."""
    dt, hold, h, kappa = 0.01, 0.05, 3.0, 0.5
    law = CusumLaw(drift=0.0, reference=kappa, h=h, hold=hold, release_ratio=0.45, arm=0.0, isolate=False)
    x = 1.3  # Δ = 0.8: s_k = 0.8 k, above 3 from k₀ = 4 (s = 3.2)
    T = 100
    rho = np.ones((T, 1, 4))
    std = np.ones((T, 1, 4))
    rho[1:31, 0, 0] = 1.0 - x  # steps 1..30 at x, then healthy (x = 0)
    rho[1:6, 0, 1] = 1.0 - x  # five steps: s above h at steps 4 to 6 only (0.02 s < hold)
    times = np.arange(T) * dt
    s, flags, first = run_kernel(law, times, rho, std)
    k0 = math.floor(h / (x - kappa)) + 1
    assert s[k0, 0, 0] > h >= s[k0 - 1, 0, 0]
    assert first[0, 0] == pytest.approx(times[k0] + hold, abs=1e-12)
    assert not flags[:, 0, 1].any()
    peak = 30 * (x - kappa)
    k_clear = 30 + math.ceil((peak - 0.45 * h) / kappa)  # first sample with s ≤ 1.35 (no tie: s steps 24, 23.5, …)
    assert flags[k_clear - 1, 0, 0] and not flags[k_clear, 0, 0]


def test_nothing_before_arming():
    law = CusumLaw(drift=0.0, reference=0.1, h=1.0, hold=0.0, release_ratio=0.5, arm=0.5, isolate=False)
    times = np.arange(100) * 0.01
    rho, std = np.full((100, 2, 4), 0.2), np.full((100, 2, 4), 0.05)
    s, flags, first = run_kernel(law, times, rho, std)
    assert not s[times < 0.5].any() and not flags[times < 0.5].any()
    assert np.all(first == pytest.approx(0.5, abs=1e-12))  # x = 16 ≫ h at the first armed sample


def test_bad_constants_are_refused():
    with pytest.raises(ValueError, match="reference"):
        CusumDetector(1, CusumLaw(0.0, 0.0, 1.0, 0.0, 0.5, 0.0, True))
    with pytest.raises(ValueError, match="release_ratio"):
        CusumDetector(1, CusumLaw(0.0, 1.0, 1.0, 0.0, 1.0, 0.0, True))


def _law(kind: int, est: EffectivenessEstimator, cusum: CusumLaw, c: float, thr: FaultDetector) -> EffectivenessLaw:
    return EffectivenessLaw(
        0.005, 9.81, 10.0, est.whitened_map, est.whitened_offset, est.sigma, est.lam, est.rho_min, est.rho_max,
        est.p_min, est.p_max, c, thr.raise_level, thr.clear_level, thr.dwell, True, np.eye(4), 0.0, 1e9, False, 0.0, 0.0, kind, cusum,
    )  # fmt: skip


@pytest.mark.parametrize("kind", [THRESHOLD, CUSUM])
def test_the_chains_detector_step_is_the_numpy_detectors(kind):
    """:func:`detect` (what the compiled chain calls) on an estimator's live state gives the flags
    and statistic of the numpy detectors fed ρ̂ and the estimator's own standard error."""
    rng = np.random.default_rng(7)
    n, dt, c = 2, 0.005, 2.0
    B = np.broadcast_to(np.array([[1, 1, 1, 1], [1, -1, -1, 1], [1, 1, -1, -1], [1, -1, 1, -1.0]]), (n, 4, 4))
    est = EffectivenessEstimator(B, None, 0.1, dt, residual_std=0.05)
    cusum = CusumLaw(drift=0.02, reference=0.5, h=5.0, hold=0.02, release_ratio=0.5, arm=0.05, isolate=True)
    numpy_det = CusumDetector(n, cusum) if kind == CUSUM else FaultDetector(n, 0.15, 0.02)
    thr = FaultDetector(n, 0.15, 0.02)
    law = _law(kind, est, cusum, c, thr)
    none3 = np.zeros((n, 3))
    state = EffectivenessState(
        applied=np.zeros((n, 4)), y=np.zeros((n, 4)), weight=np.ones(n), v_prev=none3, euler_prev=none3, rate_prev=none3,
        rho=est.rho, P=est.P, resid_var=est.resid_var, flags=np.zeros((n, 4), bool), below_since=np.full((n, 4), np.nan),
        first=np.full((n, 4), np.nan), statistic=np.zeros((n, 4)), delivered=np.zeros((n, 4)), delivered_mean=np.zeros((n, 4)),
    )  # fmt: skip
    rho_true = np.ones((n, 4))
    for k in range(400):
        if k == 150:
            rho_true[1, 2] = 0.6
        u = 1.0 + 0.1 * rng.random((n, 4))
        y = np.einsum("nij,nj->ni", B, rho_true * u) + 0.05 * rng.standard_normal((n, 4))
        rho = est.update(y, u)
        t = k * dt
        detect(law, state, t)
        expected = numpy_det.update(t, rho, est.confidence) if kind == CUSUM else numpy_det.update(t, rho + c * est.confidence)
        np.testing.assert_array_equal(state.flags, expected)
        np.testing.assert_allclose(state.statistic, numpy_det.statistic, rtol=1e-13, atol=1e-15)
    assert state.flags[1, 2], "the loss on quadrotor 2, rotor 3 is flagged"


# --- the calibration --------------------------------------------------------------------------


@pytest.fixture(scope="module")
def calibration(tmp_path_factory):
    from quadsim.experiments.calibrate import calibrate_detector
    from quadsim.scenario import load_scenario

    # the model's policies at the scenario's learned-policy weights would be too stiff for the lagging rotors
    sets = [
        "controller.policy=model",
        "controller.position={Q: [10, 10, 10]}",
        "controller.effectiveness.detector.kind=cusum",
        "duration=5",
        "seed=4",
    ]
    scenario = load_scenario("realistic_triangle", sets)
    out = tmp_path_factory.mktemp("calibration")
    return scenario, out, calibrate_detector(scenario, out, seeds=2, duration=5.0, margin=1.5)


def test_calibration_sets_h_above_every_healthy_statistic(calibration):
    """h = margin × the largest healthy s; flown healthy at that h, no seed raises a flag (its own
    log says so); at h just below a seed's largest s with no hold, that seed's flight does raise one."""
    from quadsim.experiments.calibrate import healthy_variant
    from quadsim.output.detection import detection_metrics
    from quadsim.run import fly
    from quadsim.scenario import parse_scenario

    scenario, out, report = calibration
    assert (out / "calibration.json").is_file() and (out / "calibration.png").is_file()
    field = "controller.effectiveness.detector.h"
    largest = max(x["max_statistic"] for x in report["seeds"])
    assert [x["seed"] for x in report["seeds"]] == [4, 5]
    assert report["suggested"][field] == pytest.approx(1.5 * largest, rel=1e-12)
    assert largest > 0
    worst = max(report["seeds"], key=lambda x: x["max_statistic"])
    h_cal = report["suggested"][field]
    for h, hold, seed in [(h_cal, 0.02, 4), (h_cal, 0.02, 5), (0.999 * largest, 0.0, worst["seed"])]:
        data = healthy_variant(scenario, seed, 5.0).resolved()
        data["controller"]["effectiveness"]["detector"].update(h=h, hold=hold)
        det = detection_metrics(fly(parse_scenario(data, "test")).log, ())
        if h < largest:
            assert det["n_false_detections"] >= 1
        else:
            assert det["n_false_detections"] == 0


def test_calibration_checks_the_faults(calibration):
    """The check flight (the scenario's faults at the suggested h) detects each fault within 0.3 s
    (issue 25's number; measured 0.04-0.11 s on this scenario with the model's policies)."""
    _, _, report = calibration
    check = report["check"]
    assert check is not None and len(check["faults"]) == 3
    delays = [f["detection_delay_s"] for f in check["faults"]]
    assert all(d is not None and d <= 0.3 for d in delays), delays


def test_calibrate_refuses_a_controller_without_a_detector(capsys):
    from quadsim.cli import main

    assert main(["calibrate-detector", "paper_triangle", "--quiet"]) == 2
    assert "no fault detector" in capsys.readouterr().err
    assert main(["calibrate-detector", "realistic_triangle", "--seeds", "0", "--quiet"]) == 2


def test_detection_metrics_report_the_worst_delay_and_the_missed():
    """A hand-written log: rotor (1, 1) faulty at 4 s and flagged at 4.1 s, rotor (2, 2) faulty at 5 s, never flagged."""
    from quadsim.output.detection import detection_metrics

    t = np.arange(0, 8.0001, 0.005)
    truth = np.ones((t.size, 3, 4))
    truth[t >= 4.0 - 1e-9, 0, 0] = 0.3
    truth[t >= 5.0 - 1e-9, 1, 1] = 0.5
    flags = np.zeros_like(truth)
    flags[t >= 4.1 - 1e-9, 0, 0] = 1.0
    log = {"t": t, "effectiveness": truth, "effectiveness_estimate": truth.copy(), "fault_detected": flags}
    det = detection_metrics(log, ((1, 1, 0.3, 4.0), (2, 2, 0.5, 5.0)))
    assert det["n_undetected"] == 1 and det["worst_detection_delay_s"] is None
    det = detection_metrics(log, ((1, 1, 0.3, 4.0),))
    assert det["n_undetected"] == 0 and det["worst_detection_delay_s"] == pytest.approx(0.1, abs=1e-9)


def test_cusum_in_the_closed_loop_compiled_and_python_alike():
    """The paper's faults (0.1, 0.3, 0.1 at 4 s) on MuJoCo, ``realloc`` with the model's policies and
    the CUSUM detector: the compiled loop and the Python loop log the same flags to the bit, each
    faulty rotor is flagged within 0.3 s and no healthy one is."""
    from quadsim.output.detection import detection_metrics
    from quadsim.run import fly
    from quadsim.scenario import load_scenario

    sets = ["controller.name=realloc", "controller.policy=model", "controller.effectiveness.detector.kind=cusum", "duration=6"]
    scenario = load_scenario("paper_triangle", sets)
    fast, slow = fly(scenario), fly(scenario, compiled=False)
    assert fast.loop == "compiled" and slow.loop == "python"
    for key in ("fault_detected", "effectiveness_estimate", "rotor_cmd"):
        np.testing.assert_array_equal(fast.log[key], slow.log[key])
    det = detection_metrics(fast.log, tuple((f.quad, f.rotor, f.effectiveness, f.time) for f in scenario.faults))
    assert det["n_undetected"] == 0 and det["worst_detection_delay_s"] <= 0.3, det["faults"]
    assert det["n_false_detections"] == 0, det["false_detections"]
