"""Same commands, same initial state: the MuJoCo plant and the paper plant fly the same flight.

Open loop from rest: the hover command plus ±a sinusoids on each rotor (different
frequencies and phases), held for 5 ms control periods, for T = 0.5 s.  Two things differ:

1. **Integrator.** MuJoCo's semi-implicit Euler at step h against the paper plant's RK4
   (error ~h⁴, negligible).  For accelerations held piecewise constant on the step grid,
   Euler's velocity is exact and its position is a right Riemann sum of a piecewise-linear
   velocity, so to first order ``x_mj(t) − x(t) = (h/2)(ẋ(t) − ẋ(0))`` — for Θ with ẋ = dΘ
   and for p with ẋ = v; the attitude error then tilts the thrust, adding at most
   ``g (h/2) T max|Θ_tilt − Θ_tilt(0)|`` to p.  Halving h halves the difference.
2. **Attitude model** (paper plant ``constant`` only).  With ``τ = diag(k_t k_w, k_t k_w, l_τ) u_τ``
   and the same Coriolis term in both models, ``J(Θ)Θ̈ + C dΘ = Wᵀτ`` (exact) and
   ``I Θ̈ + C dΘ = τ`` (constant) differ in Θ̈ by
   ``Δ = I⁻¹[(1 − Wᵀ) τ + (WᵀIW − I) Θ̈]`` — a product of an angle and an input: second order
   in the manoeuvre.  Its double time integral predicts the angle difference (to first order
   in the difference itself), and ∫∫‖Δ‖ bounds it.
"""

import numpy as np
import pytest

from quadsim.sim.airframe import Airframe
from quadsim.sim.plants.base import TeamState
from quadsim.sim.plants.mujoco_plant import MujocoPlant
from quadsim.sim.plants.paper_plant import PaperPlant
from quadsim.sim.team import build_team

AF = Airframe.from_mjcf("models/paper_quad/paper_quad.xml")
PERIOD, T, G = 0.005, 0.5, 9.81
# Section 4 airframe: I = diag(4, 4, 8)e-3 kg m², τ per unit u: k_t k_w = 0.164, l_τ = 0.904
INERTIA = np.diag([0.004, 0.004, 0.008])
TORQUE_GAIN = np.array([0.164, 0.164, 0.904])
EQ4 = np.array([[0, 1, 0, -1], [1, 0, -1, 0], [1, -1, 1, -1], [1, 1, 1, 1]], float)  # allocation (4)


def commands(t, amp):
    freqs, phases = np.array([2.0, 2.7, 3.3, 1.6]), np.array([0.0, 1.0, 2.0, 3.0])
    return (9.81 / 4 * (1 + amp * np.sin(2 * np.pi * freqs * t + phases)))[None, :]


def fly(plant, amp):
    """Samples every control period: p, v, Θ, dΘ (T+1, 3) and the held u_τ (T, 3)."""
    z = np.zeros((1, 3))
    plant.reset(TeamState(z.copy(), z.copy(), z.copy(), z.copy()))
    n_sub = int(round(PERIOD / plant.timestep))
    out = {k: [] for k in ("p", "v", "euler", "rate")}
    u = []
    for k in range(int(round(T / PERIOD)) + 1):
        m = plant.measure()
        for key, val in zip(out, (m.p, m.v, m.euler, m.euler_rate)):
            out[key].append(val[0].copy())
        if k * PERIOD < T - 1e-12:
            cmd = commands(k * PERIOD, amp)
            u.append((EQ4 @ cmd[0])[:3])
            plant.step(cmd, n_sub)
    assert plant.check() is None
    res = {k: np.array(v) for k, v in out.items()}
    res["u"] = np.array(u)
    return res


def mujoco(amp, h=1e-3):
    return fly(MujocoPlant(build_team(AF.path, 1, timestep=h)), amp)


def paper(amp, model):
    return fly(PaperPlant(1, AF, 1e-3, attitude_model=model), amp)


def integrator_bounds(ref, h):
    """First-order semi-implicit-Euler differences (module docstring, item 1), with 20 % margin."""
    rate = h / 2 * np.abs(ref["rate"] - ref["rate"][0]).max()
    tilt = np.abs(ref["euler"][:, :2] - ref["euler"][0, :2]).max()
    pos = h / 2 * np.abs(ref["v"] - ref["v"][0]).max() + G * (h / 2) * T * tilt
    return 1.2 * rate, 1.2 * pos


def body_rate_matrix(e):
    f, t = e[0], e[1]
    return np.array([[1, 0, -np.sin(t)], [0, np.cos(f), np.sin(f) * np.cos(t)], [0, -np.sin(f), np.cos(f) * np.cos(t)]])


def model_difference(ref):
    """Predicted Θ_constant − Θ_exact (signed) and its bound ∫∫‖Δ‖_∞, at each sample."""
    acc = np.diff(ref["rate"], axis=0) / PERIOD  # Θ̈ averaged over each held period
    mid = 0.5 * (ref["euler"][1:] + ref["euler"][:-1])
    delta = []
    for e, a, u in zip(mid, acc, ref["u"]):
        W = body_rate_matrix(e)
        delta.append(np.linalg.solve(INERTIA, (np.eye(3) - W.T) @ (TORQUE_GAIN * u) + (W.T @ INERTIA @ W - INERTIA) @ a))
    delta = np.array(delta)

    def twice(x):
        once = np.concatenate([np.zeros((1,) + x.shape[1:]), np.cumsum(x * PERIOD, axis=0)])
        return np.concatenate([np.zeros((1,) + x.shape[1:]), np.cumsum(0.5 * (once[1:] + once[:-1]) * PERIOD, axis=0)])

    return twice(delta), twice(np.abs(delta).max(axis=1))


@pytest.fixture(scope="module")
def small():
    amp = 0.01
    return {"mj": mujoco(amp), "mj_half": mujoco(amp, 5e-4), "exact": paper(amp, "exact"), "constant": paper(amp, "constant")}


def test_small_manoeuvre_is_small_but_not_nothing(small):
    ex = small["exact"]
    tilt = np.abs(ex["euler"][:, :2]).max()
    assert 0.01 < tilt < 0.1 and np.abs(ex["p"]).max() > 0.005  # a manoeuvre, in the small-angle range


def test_exact_model_agrees_with_mujoco_to_integrator_order(small):
    mj, ex = small["mj"], small["exact"]
    tol_angle, tol_pos = integrator_bounds(ex, 1e-3)
    d_angle = np.abs(mj["euler"] - ex["euler"]).max()
    d_pos = np.abs(mj["p"] - ex["p"]).max()
    assert d_angle <= tol_angle and d_pos <= tol_pos, (d_angle, tol_angle, d_pos, tol_pos)
    # the leading term itself: Θ_mj − Θ ≈ (h/2)(dΘ − dΘ(0)); what is left is the state dependence
    # of the accelerations (tilt, gyroscopic terms) acting on an O(h) error: ≲ angle × that, and
    # the angles stay below 0.1 rad (test above)
    lead = 1e-3 / 2 * (ex["rate"] - ex["rate"][0])
    assert np.abs(mj["euler"] - ex["euler"] - lead).max() <= 0.1 * np.abs(lead).max()
    # first order in h: halving the MuJoCo step halves the difference (the O(h²) part is ~2 % here)
    half = small["mj_half"]
    ratio_angle = d_angle / np.abs(half["euler"] - ex["euler"]).max()
    ratio_pos = d_pos / np.abs(half["p"] - ex["p"]).max()
    assert 1.8 < ratio_angle < 2.2 and 1.8 < ratio_pos < 2.2, (ratio_angle, ratio_pos)


def test_constant_model_agrees_with_mujoco_to_second_order(small):
    mj, ex, co = small["mj"], small["exact"], small["constant"]
    predicted, bound = model_difference(ex)
    # signed prediction of the model difference, good to first order in the difference itself
    # (its feedback through ∂Θ̈/∂Θ over 0.5 s): 10 % of it
    assert np.abs(co["euler"] - ex["euler"] - predicted).max() <= 0.1 * np.abs(predicted).max()
    # against MuJoCo: integrator term + the model bound ∫∫‖Δ‖
    tol_angle, tol_pos = integrator_bounds(ex, 1e-3)
    d_angle = np.abs(mj["euler"] - co["euler"]).max(axis=1)
    assert (d_angle <= tol_angle + bound).all()
    # position: the tilt difference (≤ ∫∫‖Δ‖ in each of φ, θ) tilts the thrust (≤ √2 g per rad),
    # integrated twice
    once = np.concatenate([[0.0], np.cumsum(np.sqrt(2) * G * bound[:-1] * PERIOD)])
    twice = np.concatenate([[0.0], np.cumsum(once[:-1] * PERIOD)])
    d_pos = np.abs(mj["p"] - co["p"]).max(axis=1)
    assert (d_pos <= tol_pos + twice).all()


def test_model_difference_is_second_order_integrator_first_order():
    """Doubling the manoeuvre: constant-vs-exact ×4 (second order), MuJoCo-vs-exact ×2 (first)."""
    d = {}
    for amp in (0.01, 0.02):
        ex = paper(amp, "exact")
        d[amp] = (np.abs(paper(amp, "constant")["euler"] - ex["euler"]).max(), np.abs(mujoco(amp)["euler"] - ex["euler"]).max())
    model_ratio = d[0.02][0] / d[0.01][0]
    integ_ratio = d[0.02][1] / d[0.01][1]
    # the next order (third in amplitude) is ~ angle ≈ 0.1–0.15 relative: ±20 % on the ratio
    assert 3.2 < model_ratio < 4.8 and 1.6 < integ_ratio < 2.4, (model_ratio, integ_ratio)


def test_exact_model_is_better_for_larger_angles():
    amp = 0.05  # roll ≈ 0.3 rad, yaw ≈ 1 rad
    mj, ex, co = mujoco(amp), paper(amp, "exact"), paper(amp, "constant")
    assert np.abs(ex["euler"][:, :2]).max() > 0.2
    tol_angle, tol_pos = integrator_bounds(ex, 1e-3)
    d_exact = np.abs(mj["euler"] - ex["euler"]).max()
    d_const = np.abs(mj["euler"] - co["euler"]).max()
    assert d_exact <= tol_angle and np.abs(mj["p"] - ex["p"]).max() <= tol_pos  # still only the integrator
    assert d_const > 10 * d_exact, (d_const, d_exact)
    assert np.abs(mj["p"] - co["p"]).max() > 10 * np.abs(mj["p"] - ex["p"]).max()
