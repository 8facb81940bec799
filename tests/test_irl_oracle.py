"""Off-policy IRL against an oracle no one here wrote: ``scipy.linalg.solve_continuous_are``.

For ``dx/dt = A x + B u`` and the cost ``int e^{-alpha t} (x^T Q x + u^T R u) dt`` the
optimal policy is ``u = -K x`` with ``K = R^{-1} B^T P`` and ``P`` the stabilising
solution of the Riccati equation of ``A - alpha/2 I`` (docs/paper-notes.md §5).  The
model ``(A, B)`` is known only to these tests: they simulate the plant, hand the
learner data arrays, and compare what it learned with the Riccati gain.
"""

from __future__ import annotations

import ast
import pathlib
from dataclasses import dataclass
from typing import Callable

import numpy as np
import pytest
from quadsim.controllers.bases import PolynomialBasis
from quadsim.controllers.irl import ExcitationError, IntervalData, actor_gain, actor_offset, integrate_intervals, solve_off_policy_irl
from scipy.linalg import expm, solve_continuous_are

ALPHA = 0.1  # small discount (docs/paper-notes.md §6: large alpha erodes margins)
INTERVAL = 0.05  # IRL interval dt of the paper's section 4
RK4_STEP = 1e-3  # step of the "exact integrals" augmented ODE
N_SINES = 10  # sinusoids per input in the exploration signal
MAX_FREQUENCY = 10.0  # rad/s, highest exploration frequency

QUADRATIC_CRITIC = (2,)
LINEAR_ACTOR = (1,)
SYSTEM_SIZES = [(2, 1), (4, 2), (6, 2), (12, 3)]
SEEDS = [0, 1]


@dataclass
class Plant:
    """A linear (or affine) plant known only to the tests, with its cost and initial policy."""

    A: np.ndarray
    B: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    K0: np.ndarray
    drift: np.ndarray

    @property
    def n(self) -> int:
        return self.A.shape[0]

    @property
    def m(self) -> int:
        return self.B.shape[1]


def riccati_gain(A, B, Q, R, alpha=ALPHA) -> np.ndarray:
    """The oracle: ``K = R^{-1} B^T P``, ``P`` from the ARE of ``A - alpha/2 I``."""
    P = solve_continuous_are(A - 0.5 * alpha * np.eye(A.shape[0]), B, Q, R)
    return np.linalg.solve(R, B.T @ P)


def random_spd(k: int, rng: np.random.Generator) -> np.ndarray:
    M = rng.standard_normal((k, k))
    return M @ M.T / k + 0.5 * np.eye(k)


def make_plant(A, B, Q, R, drift=None) -> Plant:
    """Attach an admissible initial policy: LQR for other weights (model used by the test only)."""
    n, m = B.shape
    K0 = riccati_gain(A, B, 10.0 * np.eye(n), np.eye(m))
    closed_loop = A - 0.5 * ALPHA * np.eye(n) - B @ K0
    assert np.max(np.linalg.eigvals(closed_loop).real) < 0, "initial policy must be admissible"
    return Plant(A, B, Q, R, K0, np.zeros(n) if drift is None else np.asarray(drift, float))


def random_plant(n: int, m: int, seed: int) -> Plant:
    """Random controllable plant, typically with unstable open-loop modes."""
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, n)) / np.sqrt(n) + 0.2 * np.eye(n)
    B = rng.standard_normal((n, m))
    ctrb = np.hstack([np.linalg.matrix_power(A, k) @ B for k in range(n)])
    assert np.linalg.matrix_rank(ctrb) == n
    return make_plant(A, B, random_spd(n, rng), random_spd(m, rng))


class Exploration:
    """Sum of many sinusoids with random frequencies, independent per trajectory and input."""

    def __init__(self, n_traj: int, m: int, rng: np.random.Generator, scale: float = 1.0):
        self.freq = rng.uniform(0.5, MAX_FREQUENCY, (n_traj, m, N_SINES))
        self.phase = rng.uniform(0.0, 2 * np.pi, (n_traj, m, N_SINES))
        self.amp = scale * rng.uniform(0.5, 1.5, (n_traj, m, N_SINES)) / np.sqrt(N_SINES)

    def __call__(self, t: float) -> np.ndarray:
        return np.sum(self.amp * np.sin(self.freq * t + self.phase), axis=-1)


Jump = Callable[[np.ndarray, np.random.Generator], np.ndarray]


def exact_interval_data(
    plant: Plant,
    critic: PolynomialBasis,
    actor: PolynomialBasis,
    state_weight: np.ndarray,
    n_traj: int,
    n_intervals: int,
    seed: int,
    exploration_scale: float = 1.0,
    jump: Jump | None = None,
    step: float = RK4_STEP,
) -> IntervalData:
    """IntervalData whose integrals are extra ODE states, integrated with RK4 with the plant.

    ``n_traj`` trajectories from random initial states under the behaviour input
    ``u = -K0 x + e(t)``, each cut into ``n_intervals`` consecutive intervals; ``jump``
    (optional) resets part of the state at the start of every interval.
    """
    rng = np.random.default_rng(seed)
    n, m, n_psi = plant.n, plant.m, actor.n_features
    explore = Exploration(n_traj, m, rng, exploration_scale)
    steps = round(INTERVAL / step)
    assert np.isclose(steps * step, INTERVAL), "the RK4 step must divide the interval"

    def rhs(tau: float, t: float, z: np.ndarray) -> np.ndarray:
        x = z[:, :n]
        psi = actor(x)
        u = -x @ plant.K0.T + explore(t)
        w = np.exp(-ALPHA * tau)
        return np.hstack(
            [
                x @ plant.A.T + u @ plant.B.T + plant.drift,
                w * np.einsum("ki,kj->kij", psi, psi).reshape(n_traj, -1),
                w * np.einsum("ki,kj->kij", psi, u).reshape(n_traj, -1),
                w * np.einsum("ki,ij,kj->k", x, state_weight, x)[:, None],
            ]
        )

    x = rng.standard_normal((n_traj, n))
    parts = []
    for interval in range(n_intervals):
        x = x if jump is None else jump(x, rng)
        z = np.hstack([x, np.zeros((n_traj, n_psi * n_psi + n_psi * m + 1))])
        t0 = interval * INTERVAL
        for s in range(steps):
            tau, h = s * step, step
            k1 = rhs(tau, t0 + tau, z)
            k2 = rhs(tau + h / 2, t0 + tau + h / 2, z + h / 2 * k1)
            k3 = rhs(tau + h / 2, t0 + tau + h / 2, z + h / 2 * k2)
            k4 = rhs(tau + h, t0 + tau + h, z + h * k3)
            z = z + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        x_end = z[:, :n]
        integrals = np.split(z[:, n:], [n_psi * n_psi, n_psi * (n_psi + m)], axis=1)
        parts.append(
            IntervalData(
                critic_start=critic(x),
                critic_end=critic(x_end),
                discount=np.full(n_traj, np.exp(-ALPHA * INTERVAL)),
                state_cost=integrals[2][:, 0],
                psi_psi=integrals[0].reshape(n_traj, n_psi, n_psi),
                psi_u=integrals[1].reshape(n_traj, n_psi, m),
                alpha=ALPHA,
            )
        )
        x = x_end
    return IntervalData.concatenate(*parts)


def sampled_trajectories(plant: Plant, n_traj: int, n_intervals: int, sample_time: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Exact sampled simulation: ZOH discretisation by the matrix exponential.

    The behaviour input ``u_s = -K0 x_s + e(t_s)`` is computed at each sample and
    held until the next.  Returns X ``(n_traj * n_intervals, S+1, n)`` and
    U ``(n_traj * n_intervals, S, m)``, the trajectories cut into intervals.
    """
    rng = np.random.default_rng(seed)
    n, m = plant.n, plant.m
    explore = Exploration(n_traj, m, rng)
    block = np.zeros((n + m, n + m))
    block[:n, :n], block[:n, n:] = plant.A, plant.B
    discrete = expm(block * sample_time)
    Ad, Bd = discrete[:n, :n], discrete[:n, n:]
    steps = round(INTERVAL / sample_time)
    total = steps * n_intervals
    X = np.empty((n_traj, total + 1, n))
    U = np.empty((n_traj, total, m))
    X[:, 0] = rng.standard_normal((n_traj, n))
    for s in range(total):
        U[:, s] = -X[:, s] @ plant.K0.T + explore(s * sample_time)
        X[:, s + 1] = X[:, s] @ Ad.T + U[:, s] @ Bd.T
    starts = np.arange(n_intervals) * steps
    X_int = X[:, starts[:, None] + np.arange(steps + 1)]
    U_int = U[:, starts[:, None] + np.arange(steps)]
    return X_int.reshape(-1, steps + 1, n), U_int.reshape(-1, steps, m)


def intervals_needed(n: int, m: int, factor: int = 3) -> tuple[int, int]:
    """(trajectories, intervals each) giving about ``factor`` times as many intervals as unknowns."""
    unknowns = n * (n + 1) // 2 + n * m
    n_intervals = 10
    return -(-factor * unknowns // n_intervals), n_intervals


# Stopping tolerance of the tests.  Least squares is backward stable, so each solve carries
# rounding noise of about kappa * eps relative; kappa reaches ~1e9 for the n = 12 plants
# (seed 0), i.e. ~2e-7: smaller policy changes cannot be resolved there.  Policy iteration
# is Newton's method (Kleinman), so the iterate after a change of 1e-7 |W| is within
# ~(1e-7)^2 + noise of its fixed point: the stopping rule adds no error of its own.
TEST_TOL = 1e-7


def learn(plant: Plant, data: IntervalData, initial_actor: np.ndarray):
    result = solve_off_policy_irl(data, plant.R, initial_actor, tol=TEST_TOL)
    assert result.converged, result.report
    return result.actor_weights[-1], result


def relative_error(K, K_ref) -> float:
    return float(np.linalg.norm(K - K_ref) / np.linalg.norm(K_ref))


# ---------------------------------------------------------------------------------------
# Tolerance of the "exact integral" tests (1, 3, 4).
#
# Identity (16) holds exactly along any trajectory, so the only error is the RK4 truncation
# of the augmented ODE.  RK4 on a mode e^{lambda t} errs by |lambda h|^5 / 120 per step;
# the integrals restart every interval of S = dt/h steps, so every equation has a relative
# defect eps(h) ~ dt |lambda| (|lambda| h)^4 / 120.  The integrands are products of two
# signals: |lambda| <= 2 Omega, Omega = max(|closed-loop eigenvalue|, top exploration
# frequency) ~ 10 rad/s, so eps(1e-3) ~ 0.05 * 20 * 0.02^4 / 120 = 1.3e-9.  The learned
# gain moves linearly with eps, by a factor that the worst-case bound (the condition number
# kappa, up to ~1e9 at n = 12) does not usefully limit, so the tests measure it by step
# doubling instead: err(2h) / err(h) must be 2^4 = 16 (asserted in [8, 32]: the O(h)
# correction and, at n = 12, the rounding floor of the LS, ~5e-9 measured, well below its
# worst case kappa * eps = 2e-7, move it a little),
# which shows the error left is the integration error; then err(h) ~ |K_2h - K_h| / 15.
# Measured: err(h) <= 1e-8, |K_2h - K_h| <= 1e-7, so err(h) < 1e-6 holds with a margin of
# 100 and is asserted; the structure (3) and offset (4) errors obey the same analysis.
# ---------------------------------------------------------------------------------------
EXACT_TOLERANCE = 1e-6
ORDER4_RATIO = (8.0, 32.0)


def learn_exact_two_steps(
    plant: Plant,
    critic: PolynomialBasis,
    actor: PolynomialBasis,
    state_weight: np.ndarray,
    initial_actor: np.ndarray,
    n_traj: int,
    n_intervals: int,
    seed: int,
    jump: Jump | None = None,
):
    """Learned actor weights from exact-integral data at RK4 steps h and 2h (same seed)."""
    out = []
    for step in (RK4_STEP, 2 * RK4_STEP):
        data = exact_interval_data(plant, critic, actor, state_weight, n_traj, n_intervals, seed, jump=jump, step=step)
        out.append(learn(plant, data, initial_actor))
    (W_h, result), (W_2h, _) = out
    return W_h, W_2h, result


def assert_fourth_order(err_h: float, err_2h: float) -> None:
    assert err_h < EXACT_TOLERANCE
    assert ORDER4_RATIO[0] < err_2h / err_h < ORDER4_RATIO[1], (err_h, err_2h)


# ---------------------------------------------------------------------------------------
# 1. Random controllable plants, exact integrals.
# ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("n,m", SYSTEM_SIZES)
def test_exact_integrals_match_riccati(n, m, seed):
    plant = random_plant(n, m, seed)
    actor = PolynomialBasis(n, LINEAR_ACTOR)
    W_h, W_2h, result = learn_exact_two_steps(
        plant, PolynomialBasis(n, QUADRATIC_CRITIC), actor, plant.Q, -plant.K0.T, *intervals_needed(n, m), seed
    )
    assert result.report["rank"] == result.report["n_unknowns"]
    K_ref = riccati_gain(plant.A, plant.B, plant.Q, plant.R)
    err_h, err_2h = (relative_error(actor_gain(actor, W), K_ref) for W in (W_h, W_2h))
    print(
        f"exact integrals n={n} m={m} seed={seed}: gain error {err_h:.2e} "
        f"(2h: {err_2h:.2e}), cond {result.report['condition_number']:.1e}, "
        f"{result.iterations} iterations"
    )
    assert_fourth_order(err_h, err_2h)


# ---------------------------------------------------------------------------------------
# 2. Sampled data, trapezoid integrals.
#
# Inside a sample step the input is held and the state smooth, so the composite trapezoid
# rule errs by -(h^2/12) int f'' + O(h^4) per step: the data error, and to first order the
# gain error, is E(h) = c h^2 + d h^3 with |d h| / |c| ~ h Omega' (Omega' = 2 Omega + alpha =
# 20 rad/s; the h^3 term comes from the sampled feedback changing with h): 2 % at 1 kHz.
# (b) |E(h)| / |E(h/2)| = 4 (1 + O(h Omega')): asserted in [3, 5].
# (a) Richardson: E(h/2) = (K_h - K_{h/2}) / 3 + O(h^3), so, the O(h^3) part being a few
#     percent, |E(h/2)| <= |K_h - K_{h/2}| / 2 (a 50 % margin): the bound asserted.  It
#     uses the error *vectors*, so it also checks that the error keeps its direction.
# ---------------------------------------------------------------------------------------
SAMPLE_RATES = (1000.0, 2000.0)


def sampled_gain(plant: Plant, rate: float, seed: int):
    n, m = plant.n, plant.m
    X, U = sampled_trajectories(plant, *intervals_needed(n, m), 1.0 / rate, seed)
    actor = PolynomialBasis(n, LINEAR_ACTOR)
    data = integrate_intervals(X, U, 1.0 / rate, ALPHA, plant.Q, PolynomialBasis(n, QUADRATIC_CRITIC), actor)
    W, result = learn(plant, data, -plant.K0.T)
    return actor_gain(actor, W), result


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("n,m", SYSTEM_SIZES)
def test_sampled_data_error_is_second_order(n, m, seed):
    plant = random_plant(n, m, seed)
    K_ref = riccati_gain(plant.A, plant.B, plant.Q, plant.R)
    (K_coarse, _), (K_fine, result) = (sampled_gain(plant, rate, seed) for rate in SAMPLE_RATES)
    coarse, fine = relative_error(K_coarse, K_ref), relative_error(K_fine, K_ref)
    bound = np.linalg.norm(K_coarse - K_fine) / np.linalg.norm(K_ref) / 2
    print(
        f"sampled n={n} m={m} seed={seed}: gain error {coarse:.2e} at "
        f"{SAMPLE_RATES[0]:.0f} Hz, {fine:.2e} at {SAMPLE_RATES[1]:.0f} Hz, ratio "
        f"{coarse / fine:.2f}, Richardson bound {bound:.2e}, "
        f"cond {result.report['condition_number']:.1e}"
    )
    assert fine < bound
    assert 3.0 < coarse / fine < 5.0


def test_double_integrator_sampled_errors():
    """docs/paper-notes.md §6 quotes 1.5e-2 at 100 Hz ... 1e-4 at 1 kHz on a double integrator.

    The level depends on the exploration and the weights; the h^2 law does not: 10x the
    rate gives 100x less error, up to O(h Omega') = 20 % at 100 Hz (range [60, 140]).
    """
    plant = make_plant(np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[0.0], [1.0]]), np.eye(2), np.eye(1))
    K_ref = riccati_gain(plant.A, plant.B, plant.Q, plant.R)
    errors = [relative_error(sampled_gain(plant, rate, seed=3)[0], K_ref) for rate in (100.0, 1000.0)]
    print(f"double integrator: gain error {errors[0]:.2e} at 100 Hz, {errors[1]:.2e} at 1 kHz")
    assert 60.0 < errors[0] / errors[1] < 140.0


# ---------------------------------------------------------------------------------------
# 3. Tracking structure.  X = [p, v, p_r, v_r], dp = v, dv = b u, dp_r = v_r, dv_r = 0
# inside an interval, v_r jumping between intervals; cost on e = p - p_r only.
# The error e, de = v - v_r obeys d^2e/dt^2 = b u on its own and the cost sees nothing
# else, so the value depends on X only through (e, de): the optimal gain on X is
# [K_e, -K_e] with K_e the gain of the error system.  Tolerance: as for 1.
# ---------------------------------------------------------------------------------------
def tracking_plant(b: float, q: float, r: float) -> tuple[Plant, np.ndarray]:
    A = np.zeros((4, 4))
    A[0, 1] = A[2, 3] = 1.0
    B = np.array([[0.0], [b], [0.0], [0.0]])
    error_row = np.array([[1.0, 0.0, -1.0, 0.0]])
    Q_X = error_row.T * q @ error_row
    plant = make_plant(A, B, Q_X, np.array([[r]]))
    return plant, Q_X


def jump_reference_velocity(x: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    x = x.copy()
    x[:, 3] = rng.uniform(-2.0, 2.0, x.shape[0])
    return x


def test_tracking_gain_has_error_structure():
    plant, Q_X = tracking_plant(b=1.0, q=4.0, r=0.5)
    actor = PolynomialBasis(4, LINEAR_ACTOR)
    W_h, W_2h, result = learn_exact_two_steps(
        plant, PolynomialBasis(4, QUADRATIC_CRITIC), actor, Q_X, -plant.K0.T, n_traj=8, n_intervals=10, seed=5, jump=jump_reference_velocity
    )
    K_ref = riccati_gain(plant.A, plant.B, Q_X, plant.R)
    np.testing.assert_allclose(K_ref[:, 2:], -K_ref[:, :2], rtol=1e-9)
    err_h, err_2h = (relative_error(actor_gain(actor, W), K_ref) for W in (W_h, W_2h))
    K = actor_gain(actor, W_h)
    structure = np.linalg.norm(K[:, :2] + K[:, 2:]) / np.linalg.norm(K)
    print(
        f"tracking: gain error {err_h:.2e} (2h: {err_2h:.2e}), structure defect "
        f"{structure:.2e}, cond {result.report['condition_number']:.1e}"
    )
    assert_fourth_order(err_h, err_2h)
    assert structure < EXACT_TOLERANCE


# ---------------------------------------------------------------------------------------
# 4. Affine plant dx = A x + B u + c.  Oracle: the ARE of the plant augmented with a
# constant state [x; 1] (dynamics [[A, c], [0, 0]], B_aug = [B; 0], Q_aug = diag(Q, 0));
# K_aug = [K, k0] and u = -K x - k0.  The constant mode sits at -alpha/2 after the shift,
# so the ARE is solvable.  Tolerance: as for 1.
# ---------------------------------------------------------------------------------------
def test_affine_plant_learns_offset():
    base = random_plant(3, 2, seed=7)
    drift = np.array([0.0, -9.81, 0.5])
    plant = Plant(base.A, base.B, base.Q, base.R, base.K0, drift)
    actor = PolynomialBasis(3, (0, 1))
    initial = np.vstack([np.zeros((1, 2)), -plant.K0.T])
    W_h, W_2h, result = learn_exact_two_steps(
        plant, PolynomialBasis(3, (0, 1, 2)), actor, plant.Q, initial, n_traj=8, n_intervals=10, seed=7
    )

    A_aug = np.block([[plant.A, drift[:, None]], [np.zeros((1, 4))]])
    B_aug = np.vstack([plant.B, np.zeros((1, 2))])
    Q_aug = np.zeros((4, 4))
    Q_aug[:3, :3] = plant.Q
    K_aug = riccati_gain(A_aug, B_aug, Q_aug, plant.R)
    gain = [relative_error(actor_gain(actor, W), K_aug[:, :3]) for W in (W_h, W_2h)]
    offset = [relative_error(actor_offset(actor, W), -K_aug[:, 3]) for W in (W_h, W_2h)]
    print(
        f"affine: gain error {gain[0]:.2e} (2h: {gain[1]:.2e}), offset error "
        f"{offset[0]:.2e} (2h: {offset[1]:.2e}), cond {result.report['condition_number']:.1e}"
    )
    assert_fourth_order(*gain)
    assert_fourth_order(*offset)


# ---------------------------------------------------------------------------------------
# 5. Poor excitation must fail loudly.
# ---------------------------------------------------------------------------------------
def assert_excitation_error(data: IntervalData, plant: Plant, initial=None):
    initial = -plant.K0.T if initial is None else initial
    with pytest.raises(ExcitationError) as info:
        solve_off_policy_irl(data, plant.R, initial)
    error = info.value
    assert error.rank < error.n_unknowns or error.condition_number > 1e10
    assert f"rank {error.rank}" in str(error)
    assert f"{error.n_unknowns} unknowns" in str(error)
    return error


def test_no_exploration_raises():
    plant = random_plant(4, 2, seed=0)
    n_traj, n_intervals = intervals_needed(4, 2)
    data = exact_interval_data(
        plant, PolynomialBasis(4, (2,)), PolynomialBasis(4, (1,)), plant.Q, n_traj, n_intervals, seed=0, exploration_scale=0.0
    )
    error = assert_excitation_error(data, plant)
    assert error.rank <= 10  # the 8 actor columns vanish: only the 10 critic ones remain


def test_fewer_intervals_than_unknowns_raises():
    plant = random_plant(4, 2, seed=1)
    data = exact_interval_data(plant, PolynomialBasis(4, (2,)), PolynomialBasis(4, (1,)), plant.Q, n_traj=3, n_intervals=5, seed=1)
    error = assert_excitation_error(data, plant)
    assert error.rank == 15 < error.n_unknowns == 18


def test_unexcited_reference_raises():
    """A reference at rest (p_r = v_r = 0 throughout) leaves its features unidentified."""
    plant, Q_X = tracking_plant(b=1.0, q=4.0, r=0.5)

    def park_reference(x, rng):
        x = x.copy()
        x[:, 2:] = 0.0
        return x

    data = exact_interval_data(
        plant, PolynomialBasis(4, (2,)), PolynomialBasis(4, (1,)), Q_X, n_traj=8, n_intervals=10, seed=2, jump=park_reference
    )
    assert_excitation_error(data, plant)


# ---------------------------------------------------------------------------------------
# Interfaces.
# ---------------------------------------------------------------------------------------
def test_integrate_intervals_validates_shapes():
    basis = PolynomialBasis(2, (2,))
    actor = PolynomialBasis(2, (1,))
    X, U, Q = np.zeros((3, 6, 2)), np.zeros((3, 5, 1)), np.eye(2)
    assert integrate_intervals(X, U, 0.01, ALPHA, Q, basis, actor).n_intervals == 3
    with pytest.raises(ValueError, match="U must have shape"):
        integrate_intervals(X, U[:, :4], 0.01, ALPHA, Q, basis, actor)
    with pytest.raises(ValueError, match="X must have shape"):
        integrate_intervals(X[0], U, 0.01, ALPHA, Q, basis, actor)
    with pytest.raises(ValueError, match="state_weight"):
        integrate_intervals(X, U, 0.01, ALPHA, np.eye(3), basis, actor)
    with pytest.raises(ValueError, match="bases"):
        integrate_intervals(X, U, 0.01, ALPHA, Q, PolynomialBasis(3, (2,)), actor)


def test_trapezoid_integrals_of_known_signals():
    """Constant state and input: closed-form integrals; the trapezoid errs on the discount only."""
    h, S, alpha = 1e-3, 50, 0.3
    x, u = np.array([2.0, -1.0]), np.array([0.5])
    X, U = np.broadcast_to(x, (1, S + 1, 2)), np.broadcast_to(u, (1, S, 1))
    Q = np.diag([1.0, 3.0])
    data = integrate_intervals(X, U, h, alpha, Q, PolynomialBasis(2, (2,)), PolynomialBasis(2, (0, 1)))
    weight = (1 - np.exp(-alpha * S * h)) / alpha  # int_0^dt e^{-alpha tau}
    psi = np.array([1.0, *x])
    # Trapezoid on e^{-alpha tau}: relative error (alpha h)^2 / 12 = 7.5e-9.
    rtol = 1e-8
    np.testing.assert_allclose(data.discount, np.exp(-alpha * S * h), rtol=1e-15)
    np.testing.assert_allclose(data.state_cost, weight * x @ Q @ x, rtol=rtol)
    np.testing.assert_allclose(data.psi_psi[0], weight * np.outer(psi, psi), rtol=rtol)
    np.testing.assert_allclose(data.psi_u[0], weight * np.outer(psi, u), rtol=rtol)


def test_concatenate_checks_discount():
    data = integrate_intervals(
        np.ones((2, 3, 1)), np.ones((2, 2, 1)), 0.1, ALPHA, np.eye(1), PolynomialBasis(1, (2,)), PolynomialBasis(1, (1,))
    )
    other = integrate_intervals(
        np.ones((1, 3, 1)), np.ones((1, 2, 1)), 0.1, 0.2, np.eye(1), PolynomialBasis(1, (2,)), PolynomialBasis(1, (1,))
    )
    assert IntervalData.concatenate(data, data).n_intervals == 4
    with pytest.raises(ValueError, match="alpha"):
        IntervalData.concatenate(data, other)


def test_actor_gain_sign_and_offset():
    actor = PolynomialBasis(2, (0, 1))
    W = np.array([[0.5, -1.0], [1.0, 2.0], [3.0, 4.0]])  # rows: 1, x0, x1; columns: inputs
    np.testing.assert_array_equal(actor_gain(actor, W), -W[1:].T)
    np.testing.assert_array_equal(actor_offset(actor, W), W[0])
    np.testing.assert_array_equal(actor_offset(PolynomialBasis(2, (1,)), W[1:]), [0.0, 0.0])


def test_learner_sees_only_data():
    """controllers/ imports no simulator and reads no file (docs/paper-notes.md §1)."""
    forbidden = {"quadsim", "mujoco", "dm_control"}
    for path in (pathlib.Path(__file__).parents[1] / "controllers").glob("*.py"):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                names = [node.module or ""]
            else:
                names = []
            assert not {name.split(".")[0] for name in names} & forbidden, path
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Name):
                assert node.func.id != "open", path
