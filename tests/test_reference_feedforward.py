"""The leader's acceleration fed forward (controllers/reference_feedforward.py): a manoeuvring leader.

Independent answers: a double-integrator closed loop integrated by scipy's ``solve_ivp`` with the
LQR gain of ``solve_continuous_are``, tracking a leader on a circle and on a helix.  With the
feedforward the tracking error of the exact solution is zero, so what is left is the integrator's
error; without it the steady error is the closed-form forced response of ``ë + b k_d ė + b k_p e =
−a_r`` at ω, ``|e| = ω² r / |b k_p − ω² + jω b k_d|``.  The chain's feedforward is held to
``[A_p0 (ς − δ̄)]_{3:6} · u_hover / g`` written out with numpy, the fused step to the numpy step,
and the shipped ``circle_leader`` scenario on MuJoCo to its 1 cm requirement.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from quadsim.controllers.formation import FormationConfig, FormationController
from quadsim.controllers.formation_kernels import position_chain
from quadsim.controllers.formation_plan import PositionLaw, PositionState, no_compensation
from quadsim.controllers.ftc import CompensatorConfig
from quadsim.controllers.observer import DistributedObserver
from quadsim.controllers.policy import PolynomialPolicy
from quadsim.controllers.reference_feedforward import add_reference_feedforward, no_reference_feedforward, reference_feedforward
from scipy.integrate import solve_ivp
from scipy.linalg import expm, solve_continuous_are

G = 9.81
OMEGA, RADIUS = 0.2, 5.0  # the circle of circle_leader: 5 m at 1 m/s


def circle_dynamics(omega: float = OMEGA) -> np.ndarray:
    """``A_p0`` of a leader circling the z-axis: ṗ = v, v̇ = −ω² [x, y, 0]."""
    A = np.zeros((6, 6))
    A[:3, 3:] = np.eye(3)
    A[3, 0] = A[4, 1] = -(omega**2)
    return A


def leader_state(t: float, climb: float) -> np.ndarray:
    """``x_p0(t)`` in closed form: the circle of radius 5 m about the z-axis at ω, climbing at ``climb``."""
    c, s = np.cos(OMEGA * t), np.sin(OMEGA * t)
    return np.array([RADIUS * c, RADIUS * s, climb * t, -RADIUS * OMEGA * s, RADIUS * OMEGA * c, climb])


def lqr_axis(b: float, q: float, r: float) -> tuple[float, float]:
    """``(k_p, k_d)`` of one axis ``ë = b u`` with cost ``q e² + r u²`` (scipy's ARE)."""
    A = np.array([[0.0, 1.0], [0.0, 0.0]])
    B = np.array([[0.0], [b]])
    P = solve_continuous_are(A, B, np.diag([q, 0.0]), np.array([[r]]))
    k = (B.T @ P / r)[0]
    return float(k[0]), float(k[1])


def fly_double_integrators(feedforward: bool, climb: float, b: float = 1.7):
    """Two vehicles ``p̈ = b u − g e3`` under ``u = −k_p (p − ς_p) − k_d (v − ς_v) + (g/b) e3 (+ u_ff)``,
    with ς = x_p0 + δ̄ exact (a converged observer), from the reference at rest in error; (t, e (T, 2, 3))."""
    kp, kd = lqr_axis(b, 10.0, 1.0)
    A = circle_dynamics()
    x0 = np.array([RADIUS, 0.0, 0.0, 0.0, OMEGA * RADIUS, climb])
    delta = np.array([[1.5, 1.0, 0.0], [-1.5, 1.75, 0.3]])
    delta_bar = np.hstack([delta, np.zeros((2, 3))])
    hover = np.full(2, G / b)  # what the learning flights measure: b u_hover = g
    ff = reference_feedforward(A, delta_bar, hover, G) if feedforward else no_reference_feedforward(2)

    np.testing.assert_allclose(expm(A * 7.0) @ x0, leader_state(7.0, climb), rtol=0, atol=1e-12)  # A is that leader

    def zeta(t):
        return leader_state(t, climb) + delta_bar  # (2, 6)

    def rhs(t, y):
        p, v = y[:6].reshape(2, 3), y[6:].reshape(2, 3)
        z = zeta(t)
        u = -kp * (p - z[:, :3]) - kd * (v - z[:, 3:])
        u[:, 2] += hover
        add_reference_feedforward(u, z, ff)
        return np.concatenate([v.ravel(), (b * u - [0.0, 0.0, G]).ravel()])

    z0 = zeta(0.0)
    t = np.linspace(0.0, 60.0, 3001)
    sol = solve_ivp(rhs, (0.0, 60.0), np.concatenate([z0[:, :3].ravel(), z0[:, 3:].ravel()]), t_eval=t, rtol=1e-11, atol=1e-12)
    assert sol.success
    p = sol.y[:6].T.reshape(-1, 2, 3)
    ref = np.array([zeta(tk)[:, :3] for tk in t])
    return t, p - ref, (kp, kd, b)


@pytest.mark.parametrize("climb", [0.0, 0.2], ids=["circle", "helix"])
def test_feedforward_removes_the_steady_error_of_a_circling_leader(climb):
    """The exact solution tracks with zero error: what is left is solve_ivp's error (rtol 1e-11 on
    states of ~10 over 60 s; measured ~1e-9 m), asserted below 1e-7 m."""
    t, e, _ = fly_double_integrators(True, climb)
    assert np.abs(e).max() < 1e-7


@pytest.mark.parametrize("climb", [0.0, 0.2], ids=["circle", "helix"])
def test_without_feedforward_the_steady_error_is_the_forced_response(climb):
    """|e| over the last 10 s (the transient, at the closed loop's slowest rate ≈ 1.6/s, is e^−80 by then)
    against ω² r / |b k_p − ω² + jω b k_d|, per vehicle; the climb, a constant velocity, leaves no error."""
    t, e, (kp, kd, b) = fly_double_integrators(False, climb)
    want = OMEGA**2 * RADIUS / abs(b * kp - OMEGA**2 + 1j * OMEGA * b * kd)
    late = t >= t[-1] - 10.0
    np.testing.assert_allclose(np.linalg.norm(e[late][..., :2], axis=-1), want, rtol=1e-6)
    assert np.abs(e[late][..., 2]).max() < 1e-7
    assert want > 0.03  # the standing error the feedforward removes (3.7 cm here)


def _law(rng, n, reference):
    lin, const = rng.normal(size=(n, 12, 3)), rng.normal(size=(n, 3))
    comp, _ = no_compensation(n, 0.02)
    hover = rng.uniform(5.0, 15.0, n)
    return PositionLaw(
        lin, const, hover, np.zeros((n, 3)), True, comp, False, 0.0, np.inf, np.inf, np.inf, True, 0.0, False, 0.0, 0.02, reference
    )  # fmt: skip


def test_the_chain_adds_the_leaders_acceleration_over_the_input_gain():
    """u_p(on) − u_p(off) = [A_p0 (ς_i − δ̄_i)]_{3:6} · u_hover,i / g, written out with numpy (round-off only)."""
    rng = np.random.default_rng(5)
    n = 4
    A = rng.normal(size=(6, 6))
    delta_bar = np.hstack([rng.normal(size=(n, 3)), np.zeros((n, 3))])
    u_hover = rng.uniform(5.0, 15.0, n)
    p, v, zeta, euler = rng.normal(size=(n, 3)), rng.normal(size=(n, 3)), rng.normal(size=(n, 6)), np.zeros((n, 3))
    out = {}
    for on in (True, False):
        ff = reference_feedforward(A, delta_bar, u_hover, G) if on else no_reference_feedforward(n)
        state = PositionState(np.empty((n, 3)), np.empty(n), np.zeros((n, 3)), np.empty((n, 3)), np.empty(n, bool))
        _, hat = no_compensation(n, 0.02)
        position_chain(_law(np.random.default_rng(9), n, ff), state, hat, p, v, zeta, euler, 1.0, True)
        out[on] = state.u_p.copy()
    want = ((zeta - delta_bar) @ A.T)[:, 3:6] * (u_hover / G)[:, None]
    np.testing.assert_allclose(out[True] - out[False], want, rtol=0, atol=1e-12 * max(1.0, np.abs(out[False]).max()))


def _controller(feedforward: bool, fused: bool, compensation=None) -> FormationController:
    n = 3
    rng = np.random.default_rng(7)
    Kp = np.hstack([4 * np.eye(3), 3 * np.eye(3), -4 * np.eye(3), -3 * np.eye(3)])
    Ka = np.hstack([60 * np.eye(3), 12 * np.eye(3), -60 * np.eye(3), -12 * np.eye(3)])
    pos = PolynomialPolicy.linear(Kp + 0.1 * rng.normal(size=(n, 3, 12)), 0.1 * rng.normal(size=(n, 3)))
    att = PolynomialPolicy.linear(Ka + 0.5 * rng.normal(size=(n, 3, 12)), 0.01 * rng.normal(size=(n, 3)))
    config = FormationConfig(
        attitude_period=0.005, position_every=4, position_policy=pos, attitude_policy=att, hover_command=np.array([9.0, 9.5, 10.0]),
        position_compensation=compensation, attitude_compensation=compensation, max_tilt=0.4, max_tilt_rate=2.0,
        thrust_range=(1.0, 20.0), reference_feedforward=feedforward,
    )  # fmt: skip
    offsets = np.array([[1.5, 1.0, 0.0], [-1.5, 1.75, 0.0], [0.0, -2.75, 0.0]])
    observer = DistributedObserver(np.array([[0, 0, 1], [1, 0, 0], [0, 1, 0]]), [1, 0, 0], 80.0, circle_dynamics(), offsets)
    return FormationController(config, observer, fused=fused)


def test_the_controller_scales_by_the_hover_thrust_it_feeds_forward():
    """The input gain comes from the hover thrust ``u_h + v*(0)`` (the policy's constant included): at
    the first step the feedforward is ``[A_p0 (ς − δ̄)]_{3:6} (u_h + v*_z(0)) / g``."""
    meas = SimpleNamespace(p=np.zeros((3, 3)), v=np.zeros((3, 3)), euler=np.zeros((3, 3)), euler_rate=np.zeros((3, 3)))
    zeta0 = np.array([[6.5, 1.0, 0.0, 0.0, 1.0, 0.0], [3.5, 1.75, 0.0, 0.0, 1.0, 0.0], [5.0, -2.75, 0.0, 0.0, 1.0, 0.0]])
    u_p = {}
    for on in (True, False):
        ctrl = _controller(on, True, None)
        ctrl.config.max_tilt = ctrl.config.thrust_range = None  # no limit: u_p is u*_p
        ctrl.reset(zeta0)
        ctrl.step(0.0, meas, np.array([5.0, 0.0, 0.0, 0.0, 1.0, 0.0]))
        u_p[on] = np.array(ctrl.signals["u_p"])
    hover_thrust = ctrl.config.hover_command + ctrl.config.position_policy.at_zero()[:, 2]
    a_r = -(OMEGA**2) * np.array([[5.0, 0.0, 0.0]] * 3)  # the leader at [5, 0, 0]: a_r = −ω² p_0
    np.testing.assert_allclose(u_p[True] - u_p[False], a_r * (hover_thrust / G)[:, None], rtol=0, atol=1e-12)


@pytest.mark.parametrize("compensation", [None, "signed"])
def test_the_fused_step_is_the_numpy_step(compensation):
    """Both paths of the controller give the same commands to round-off, with a circling leader."""
    comp = None
    if compensation == "signed":
        comp = CompensatorConfig(k_sigma=5.0, u_hat0=0.0, mode="practical", per_channel=True, signed=True, leak=1e-3, u_hat_max=4.0)
    ctrls = [_controller(True, fused, comp) for fused in (True, False)]
    assert ctrls[0].fused and not ctrls[1].fused
    rng = np.random.default_rng(11)
    leader = np.array([5.0, 0.0, 0.0, 0.0, 1.0, 0.0])
    for k in range(120):
        p, v = rng.normal(0, 0.3, (3, 3)), rng.normal(0, 0.3, (3, 3))
        meas = SimpleNamespace(p=p, v=v, euler=rng.normal(0, 0.1, (3, 3)), euler_rate=rng.normal(0, 0.2, (3, 3)))
        fused, ref = (c.step(0.005 * k, meas, leader) for c in ctrls)
        np.testing.assert_allclose(fused, ref, rtol=0, atol=1e-12 * max(1.0, np.abs(ref).max()))
        np.testing.assert_allclose(ctrls[0].signals["u_p"], ctrls[1].signals["u_p"], rtol=0, atol=1e-12 * 20)
        leader = expm(circle_dynamics() * 0.005) @ leader


def test_a_leader_model_of_the_wrong_shape_or_no_hover_is_refused():
    with pytest.raises(ValueError, match=r"\(6, 6\)"):
        reference_feedforward(np.zeros((4, 4)), np.zeros((1, 6)), np.ones(1), G)
    with pytest.raises(ValueError, match="hover thrust must be positive"):
        reference_feedforward(np.zeros((6, 6)), np.zeros((1, 6)), np.zeros(1), G)


@pytest.mark.slow
def test_circle_leader_on_mujoco_holds_the_team_within_a_centimetre():
    """The shipped ``circle_leader`` (learned policies, MuJoCo, no fault), RMS over the last 10 s.

    With the feedforward: ≤ 1 cm (the requirement; measured 0.16–0.86 mm, the rest the observer's
    lag behind a turning leader and the attitude loop's).  Without it: the forced response
    ``ω² r / |b̂ k_p − ω² + jω b̂ k_d|`` of the learned gains and ``b̂ = g / u_hover`` (6.58 cm;
    measured 6.58–6.64 cm), within 2 % for what the double integrator leaves out (the attitude loop's
    lag, the observer's bias).  About 15 s with the policies cached.
    """
    from quadsim.output.metrics import run_metrics
    from quadsim.run import fly, resolve_policies
    from quadsim.scenario import load_scenario

    steady = {}
    scenario = load_scenario("circle_leader")
    policies = resolve_policies(scenario)
    for on in (True, False):
        s = load_scenario("circle_leader", [f"controller.reference_feedforward={str(on).lower()}"])
        result = fly(s, policies)
        steady[on] = np.array(run_metrics(result.spec, result)["steady_rms_error_m"])
        log = result.log  # the metric is the RMS of ‖p − p_0 − δ‖ over [T − 10 s, T], read off the log here
        late = log["t"] >= s.duration - 10.0 - 1e-9
        np.testing.assert_allclose(steady[on], np.sqrt((np.linalg.norm(log["p"] - log["p_ref"], axis=2)[late] ** 2).mean(0)), rtol=1e-12)
    assert steady[True].max() <= 0.01, steady[True]
    K = policies.position.gains()
    b = G / (policies.hover_command + policies.position.at_zero()[:, 2])
    kp, kd = K[:, 0, 0], K[:, 0, 3]
    want = OMEGA**2 * RADIUS / np.abs(b * kp - OMEGA**2 + 1j * OMEGA * b * kd)
    np.testing.assert_allclose(steady[False], want, rtol=0.02)
