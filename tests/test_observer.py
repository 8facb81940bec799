"""The distributed observer (9) against its error dynamics (docs/paper-notes.md §5).

The error ``x̃ = ς − δ̄ − x_p0`` obeys ``dx̃/dt = (I_N ⊗ A_p0 − γ(L + P) ⊗ I_6) x̃``.  With
the constant-velocity leader ``A_p0`` is nilpotent, so every mode of ``L + P`` (eigenvalue
μ) evolves as ``ξ(t) = e^{−γμt}(I + A_p0 t) ξ(0)``: a pure exponential times a
polynomial of degree one.  Hence the log-slope bounds used below.
"""

import numpy as np
import pytest
from quadsim.controllers.observer import DistributedObserver, ObserverIntegrator
from scipy.linalg import expm

from quadsim.assembly.build import build_observer
from quadsim.assembly.spec import run_spec
from quadsim.sim.graph import CommunicationGraph

PERIOD = 0.005  # the paper scenario's attitude period, at which the controller steps the observer


def paper_graph():
    W = np.array([[0, 0, 1], [1, 0, 0], [0, 1, 0]], float)  # w_13 = w_21 = w_32 = 1 (Section 4)
    return W, np.array([1.0, 0.0, 0.0])


def cv_leader():
    A = np.zeros((6, 6))
    A[:3, 3:] = np.eye(3)
    return A


def fly(observer, method, x_tilde0, leader0, n_periods):
    """Errors ``x̃`` (T, N, 6) of the observer stepped from ``ς(0) = x_p0 + δ̄ + x̃(0)``."""
    integ = ObserverIntegrator(observer, PERIOD, method)
    step = expm(observer.A0 * PERIOD)
    x = np.asarray(leader0, float)
    zeta = x + observer.delta_bar + x_tilde0
    out = np.empty((n_periods + 1,) + zeta.shape)
    for k in range(n_periods + 1):
        out[k] = zeta - observer.delta_bar - x
        zeta, x = integ.step(zeta, x), step @ x
    return out


def log_slope(errors, t0, t1):
    t = np.arange(errors.shape[0]) * PERIOD
    sel = (t >= t0 - 1e-12) & (t <= t1 + 1e-12)
    norms = np.linalg.norm(errors.reshape(errors.shape[0], -1), axis=1)
    return np.polyfit(t[sel], np.log(norms[sel]), 1)[0]


def test_paper_graph_eigenvalues():
    W, pins = paper_graph()
    L = np.diag(W.sum(axis=1)) - W
    lam = np.linalg.eigvals(L + np.diag(pins))
    # docs/paper-notes.md §5 gives 3 decimals: half a unit of the last digit
    lam = lam[np.argsort(lam.imag)]
    np.testing.assert_allclose(lam, [1.877 - 0.745j, 0.245, 1.877 + 0.745j], atol=5e-4)


def test_error_matrix_is_kronecker_form(load_paper):
    ob = build_observer(run_spec(load_paper()))
    W, pins = paper_graph()
    L = np.diag(W.sum(axis=1)) - W
    expected = np.kron(np.eye(3), cv_leader()) - 80.0 * np.kron(L + np.diag(pins), np.eye(6))
    np.testing.assert_array_equal(ob.error_matrix(), expected)
    # its spectrum: −γμ for each μ of L + P, 6 times each (A_p0 is nilpotent)
    slowest = np.linalg.eigvals(ob.error_matrix()).real.max()
    np.testing.assert_allclose(slowest, -80.0 * 0.245, atol=80 * 5e-4)  # ≈ −19.6 1/s


@pytest.fixture(scope="module")
def paper_runs(load_paper):
    ob = build_observer(run_spec(load_paper()))
    rng = np.random.default_rng(7)
    x0 = np.array(load_paper().leader.initial_state)
    xt = rng.normal(size=(3, 6))
    n = 160  # 0.8 s
    return ob, x0, xt, {m: fly(ob, m, xt, x0, n) for m in ("exact", "rk4")}


def test_decay_rate_random_state(paper_runs):
    ob, _, _, runs = paper_runs
    sigma = np.linalg.eigvals(ob.error_matrix()).real.max()
    # window [0.2, 0.8] s: the fast modes (Re = −γ·1.877 = −150 1/s) are down by
    # e^{−(150−19.6)·0.2} ≈ 5e-12 relative to the slow one, so the slope is the slow mode's,
    # up to its degree-one polynomial factor ‖(a + t b, b)‖, whose log-derivative
    # b·(a+tb)/(|a+tb|² + |b|²) lies in [−½, ½] 1/s.  The least-squares slope is a positive-weight
    # average of the log-derivative, so |slope − σ| ≤ 0.5 1/s.
    for errors in runs.values():
        assert abs(log_slope(errors, 0.2, 0.8) - sigma) <= 0.5
        assert np.linalg.norm(errors[-1]) < 1e-4 * np.linalg.norm(errors[0])  # e^{−19.6·0.8}·(1+0.8)·cond ≈ 3e-7·κ


def test_decay_rate_without_velocity_error(paper_runs):
    ob, x0, xt, _ = paper_runs
    xt = xt.copy()
    xt[:, 3:] = 0.0  # velocity errors decay alone (dṽ/dt = −γ(L+P)ṽ), so the polynomial factor is 1
    errors = fly(ob, "exact", xt, x0, 160)
    sigma = np.linalg.eigvals(ob.error_matrix()).real.max()
    # only the fast-mode contamination is left: relative size ≤ κ e^{−130·0.2} ≈ 5e-12·κ, and the
    # exact integrator adds round-off ~1e-16 per step on a state of size ~1, i.e. 1e-16/‖x̃‖ ≤ 1e-9
    # relative at the window's end; the slope is then exact to ~1e-6 1/s.  Allow 1e-4.
    assert abs(log_slope(errors, 0.2, 0.8) - sigma) < 1e-4
    assert abs(sigma - (-80.0 * 0.245)) < 80 * 5e-4  # against the eigenvalue in docs/paper-notes.md §5


def test_exact_and_rk4_agree(paper_runs):
    ob, _, xt, runs = paper_runs
    integ = ObserverIntegrator(ob, PERIOD, "rk4")
    mu = np.linalg.eigvals(np.diag(ob.degree) - ob.W + np.diag(ob.pins))
    z = -80.0 * mu * integ.h  # per-substep exponent of each mode, |z| ≤ 0.5 by design
    assert np.abs(z).max() <= 0.5 + 1e-12
    # RK4's one-step amplification differs from e^z by ≈ |z|^5/120; on a decaying mode the
    # accumulated error is at most that over (1 − |e^z|); the Jordan factor (I + A_p0 t) at
    # most doubles it over 0.8 s; the eigenvector condition number κ of L + P maps modes to
    # states.  (The leader enters RK4 exactly: for A_p0² = 0 the stages see x̃ only.)
    per_step = np.abs(z) ** 5 / 120
    kappa = np.linalg.cond(np.linalg.eig(np.diag(ob.degree) - ob.W + np.diag(ob.pins))[1])
    bound = 2 * kappa * np.max(per_step / (1 - np.exp(z.real))) * np.linalg.norm(xt)
    diff = np.abs(runs["exact"] - runs["rk4"]).max()
    assert diff <= bound, (diff, bound)
    assert diff > 0  # they are different methods


def test_converges_to_leader_plus_offset(load_paper):
    """ς_i → x_p0 + δ̄_i, and ς_i − ς_j → the file's pair offsets δ_ij."""
    s = load_paper()
    ob = build_observer(run_spec(s))
    x0 = np.array(s.leader.initial_state)
    integ = ObserverIntegrator(ob, PERIOD, "exact")
    zeta = np.zeros((3, 6))  # as the controller starts it
    step = expm(ob.A0 * PERIOD)
    x = x0.copy()
    for _ in range(400):  # 2 s: slow mode down by e^{−39}
        zeta, x = integ.step(zeta, x), step @ x
    # leader at t = 2 s from its own closed form, δ_i from docs/decisions.md E6
    leader = np.concatenate([x0[:3] + 2.0 * x0[3:], x0[3:]])
    e6 = np.array([[1.5, 1.0, 0.0], [-1.5, 1.75, 0.0], [0.0, -2.75, 0.0]])
    # initial error ~10 (m, m/s), × e^{−39}·(1 + 2 s) ≈ 4e-16, plus round-off on |ς| ~ 5: 1e-12
    np.testing.assert_allclose(zeta[:, :3], leader[:3] + e6, atol=1e-12)
    np.testing.assert_allclose(zeta[:, 3:], np.broadcast_to(leader[3:], (3, 3)), atol=1e-12)
    for pr in s.formation.pair_offsets:
        np.testing.assert_allclose(zeta[pr.i - 1, :3] - zeta[pr.j - 1, :3], pr.delta, atol=1e-12)


def random_tree_graph(rng, n):
    """A random weighted digraph with a spanning tree rooted at a pinned quadrotor, plus extra links."""
    order = rng.permutation(n)
    W = np.zeros((n, n))
    for k in range(1, n):
        parent = order[rng.integers(0, k)]  # listens to someone already reached
        W[order[k], parent] = rng.uniform(0.5, 2.0)
    extra = (rng.random((n, n)) < 0.2) & ~np.eye(n, dtype=bool)
    W[extra] += rng.uniform(0.1, 1.0, size=extra.sum())
    pins = np.zeros(n)
    pins[order[0]] = rng.uniform(0.5, 2.0)
    return W, pins


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_random_spanning_tree_graph_converges(seed):
    rng = np.random.default_rng(seed)
    n = 7
    W, pins = random_tree_graph(rng, n)
    CommunicationGraph(W, pins)  # accepted: the leader reaches everyone
    L = np.diag(W.sum(axis=1)) - W
    mu_min = np.linalg.eigvals(L + np.diag(pins)).real.min()
    assert mu_min > 0  # a nonsingular M-matrix: every eigenvalue in the right half-plane
    gamma = 20.0
    offsets = rng.normal(size=(n, 3))
    ob = DistributedObserver(W, pins, gamma, cv_leader(), offsets)
    x0 = np.array([0.0, 0.0, 0.0, 1.0, -0.5, 0.2])
    xt = rng.normal(size=(n, 6))
    # run until the slowest mode is down by e^{−25}; its polynomial factor is ≤ 1 + t and the
    # non-normal transient of L + P is bounded by its eigenvector condition number κ
    t_end = 25.0 / (gamma * mu_min)
    periods = int(np.ceil(t_end / PERIOD))
    errors = fly(ob, "exact", xt, x0, periods)
    kappa = np.linalg.cond(np.linalg.eig(L + np.diag(pins))[1])
    ratio = np.linalg.norm(errors[-1]) / np.linalg.norm(errors[0])
    assert ratio < kappa * np.exp(-25.0) * (1 + periods * PERIOD) * 10
    # and the rate is the slowest mode's: polynomial factor ±½ 1/s as for the paper graph; the
    # next mode (≥ 1.6× faster here, checked) is down by ≥ e^{−0.6·12.5} ≈ 6e-4 at the window start
    mu_sorted = np.sort(np.linalg.eigvals(L + np.diag(pins)).real)
    assert mu_sorted[1] > 1.6 * mu_sorted[0]
    assert abs(log_slope(errors, 0.5 * t_end, t_end) + gamma * mu_min) <= 0.5


def test_unreached_quadrotor_never_converges():
    """Why the graph check matters: without a path from the leader, an error mode does not decay."""
    W = np.array([[0, 0, 1], [0, 0, 0], [1, 0, 0]], float)  # 2 hears nobody
    pins = np.array([1.0, 0.0, 0.0])
    with pytest.raises(Exception) as info:
        CommunicationGraph(W, pins)
    assert "2" in str(info.value)
    ob = DistributedObserver(W, pins, 80.0, cv_leader(), np.zeros((3, 3)))
    assert np.linalg.eigvals(ob.error_matrix()).real.max() > -1e-6  # a mode at 0 (plus A_p0's drift)
    xt = np.zeros((3, 6))
    xt[1, :3] = 1.0
    errors = fly(ob, "exact", xt, np.zeros(6), 100)
    np.testing.assert_allclose(errors[-1, 1, :3], 1.0, atol=1e-12)  # quadrotor 2's error stays


@pytest.mark.parametrize("leader", ["double_integrator", "general"])
def test_factored_transition_of_a_large_sparse_team_equals_the_dense_one(leader):
    """N = 100 on a ring with 2 neighbours each: one period applied in factors, the team's
    e^{−Γ(L+P)T} kept sparse (entries above 1e-18 of its largest), the leader's e^{A_p0 T} and the
    offsets' constant from a (N + 6)² exponential, against the product with the dense (6N + 7)²
    exponential.  The identities are exact for any A_p0, and the dropped entries are below
    float64 resolution of each product, so the two agree to a few ulps of the state's scale."""
    n = 100
    W = np.zeros((n, n))
    W[np.arange(n), (np.arange(n) - 1) % n] = 1.0
    W[np.arange(n), (np.arange(n) + 1) % n] = 1.0
    pins = np.zeros(n)
    pins[::25] = 1.0
    A0 = np.zeros((6, 6))
    A0[:3, 3:] = np.eye(3)
    if leader == "general":  # drift and coupling in every block, so A_p0 δ̄ ≠ 0 as well
        A0 += 0.3 * np.random.default_rng(2).normal(size=(6, 6))
    ob = DistributedObserver(W, pins, 80.0, A0, np.random.default_rng(0).normal(size=(n, 3)))
    factored = ObserverIntegrator(ob, 0.005)
    assert not isinstance(factored._transition, np.ndarray)
    assert factored._transition.team.nnz < 0.5 * n * n  # the point of it
    T = factored._dense_transition()
    z, x0 = 10 * np.random.default_rng(1).normal(size=(n, 6)), np.array([1.0, 2.0, 3.0, 0.1, 0.2, 0.3])
    for _ in range(50):
        a, b = factored.step(z, x0), (T @ np.concatenate([z.ravel(), x0, [1.0]])).reshape(n, 6)
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-13 * np.abs(b).max())
        z = b


def test_dense_period_is_numpys_product_bit_for_bit():
    """The compiled dense period is BLAS's gemv, as numpy's ``T @ [ς; x_p0; 1]``: small teams (the
    paper's three) fly exactly the observer they flew before it was compiled."""
    W = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    A0 = np.zeros((6, 6))
    A0[:3, 3:] = np.eye(3)
    ob = DistributedObserver(W, np.array([1.0, 0.0, 0.0]), 80.0, A0, np.random.default_rng(3).normal(size=(3, 3)))
    integrator = ObserverIntegrator(ob, 0.005)
    T = integrator._transition
    assert isinstance(T, np.ndarray)
    rng = np.random.default_rng(4)
    for _ in range(100):
        z, x0 = rng.normal(0, 5, (3, 6)), rng.normal(0, 3, 6)
        np.testing.assert_array_equal(integrator.step(z, x0), (T @ np.concatenate([z.ravel(), x0, [1.0]])).reshape(3, 6))
