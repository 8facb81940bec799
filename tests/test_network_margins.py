"""Known answers for delays on the team's links: delay margins from the characteristic equation against
the delay at which a simulated run diverges (bisection), on the network model's own delays.

* Pure consensus ``ẋ_i = Σ_j a_ij (x_j(t−τ) − x_i(t−τ))`` on an undirected graph (every term
  delayed, each vehicle's own state a message too): ``τ* = π / (2 λ_max(L))`` (Olfati-Saber and
  Murray 2004).  Simulated with :func:`quadsim.sim.network.message_schedule`'s delays.
* The observer (9) over the network (:func:`quadsim.controllers.network_observer.network_advance`,
  ``stale: predict``), its own state current: the error obeys
  ``ė_i = (A_p0 − k_i) e_i + γ_i Σ_j w_ij e^{A_p0 τ} e_j(t − τ)``.  Per eigenvalue μ of ``A_p0`` its
  characteristic equation on the paper's ring (pins on 1, 2 hears 1, 3 hears 2, 1 hears 3) is
  ``Π_i (s − μ + k_i) = Π_i γ_i w_i e^{3 (μ − s) τ}``; the margin is the smallest τ at which a root
  reaches ``s = iω`` (a frequency sweep).  With ``A_p0`` marginally stable (the paper's leader,
  μ = 0) ``|iω + k_i| ≥ k_i`` and ``Π k_i = 2 γ³ > γ³``: no root ever reaches the axis, stable for
  every delay.  With an accelerating leader (``dv/dt = c v``, μ = c) the margin is finite.

Tolerances: the schedule holds each message for one period, so the simulated delay is the latency
rounded up to the period plus up to one period: with the period τ*/50 that is within 3 % of τ*,
and bisection to 1 % leaves the 10 % the issue asks with room.  Divergence: the disagreement (or
error) grows over the second half of the horizon, 10 time constants of the critical mode's rate
(λ_max for consensus, μ for the observer): 10 % off the margin the norm changes by 10–30 % over it.
"""

from __future__ import annotations

import numpy as np
import pytest
from quadsim.controllers.network_observer import NetworkedObserver, network_advance
from quadsim.controllers.observer import DistributedObserver
from scipy.optimize import brentq

from quadsim.sim.network import LinkModel, message_schedule

RING = np.array([[0, 0, 1], [1, 0, 0], [0, 1, 0]], dtype=float)  # row i: whom i hears (the paper's graph)
PINS = np.array([1.0, 0.0, 0.0])


def bisect(diverges, low: float, high: float, rel: float = 0.01) -> float:
    """The delay between a stable ``low`` and a diverging ``high``, to ``rel`` of it."""
    assert not diverges(low) and diverges(high)
    while high - low > rel * high:
        mid = 0.5 * (low + high)
        low, high = (low, mid) if diverges(mid) else (mid, high)
    return 0.5 * (low + high)


def schedule(senders, receivers, latency: float, period: float, steps: int) -> np.ndarray:
    """Every link one message per step, a fixed latency, nothing lost (the network model's delays)."""
    model = LinkModel(rate=1.0 / period, latency=latency)
    return message_schedule(np.asarray(senders), np.asarray(receivers), [model] * len(senders), [], steps, period, seed=3)


# --- pure consensus ---------------------------------------------------------------------------
def consensus_diverges(A: np.ndarray, tau: float, period: float, horizon: float) -> bool:
    """Euler (exact for the held, delayed right-hand side) on the schedule's messages, own state included."""
    n = A.shape[0]
    i_idx, j_idx = np.nonzero(A)
    senders = np.concatenate([j_idx, np.arange(n)])  # the neighbours' messages, then each one's own
    receivers = np.concatenate([i_idx, np.arange(n)])
    steps = int(round(horizon / period)) + 1
    src = schedule(senders, receivers, tau, period, steps)
    x = np.zeros((steps, n))
    x[0] = np.random.default_rng(0).standard_normal(n)
    w = A[i_idx, j_idx]
    m = len(i_idx)
    for k in range(steps - 1):
        s = np.maximum(src[k], 0)  # nothing heard yet: the initial broadcast (the state stood still before 0)
        heard = x[s, senders]
        rhs = np.zeros(n)
        np.add.at(rhs, i_idx, w * (heard[:m] - heard[m:][i_idx]))
        x[k + 1] = x[k] + period * rhs
    spread = np.linalg.norm(x - x.mean(axis=1, keepdims=True), axis=1)
    half = steps // 2
    return spread[-1] > spread[half]


def test_consensus_diverges_at_the_olfati_saber_murray_margin():
    rng = np.random.default_rng(5)
    A = np.triu(rng.uniform(0.5, 1.5, (5, 5)) * (rng.random((5, 5)) < 0.7), 1)
    A[0, 1] = A[1, 2] = A[2, 3] = A[3, 4] = 1.0  # connected
    A = A + A.T
    L = np.diag(A.sum(axis=1)) - A
    lam = np.linalg.eigvalsh(L).max()
    tau_star = np.pi / (2 * lam)
    period = tau_star / 50
    horizon = 10 / (0.1 * lam)
    measured = bisect(lambda tau: consensus_diverges(A, tau, period, horizon), 0.5 * tau_star, 2 * tau_star)
    assert measured == pytest.approx(tau_star, rel=0.10)


# --- the observer over the network ------------------------------------------------------------
def leader_model(c: float) -> np.ndarray:
    """``A_p0`` of a leader whose velocity grows at rate ``c`` (c = 0: the paper's constant velocity)."""
    A = np.zeros((6, 6))
    A[:3, 3:] = np.eye(3)
    A[3:, 3:] = c * np.eye(3)
    return A


def ring_margin(k: np.ndarray, gains: np.ndarray, mu: float, w_max: float = 400.0) -> float:
    """Smallest τ ≥ 0 at which ``Π(s − μ + k_i) = Π g_i e^{3(μ − s)τ}`` has a root ``s = iω`` (inf: none).

    On ``s = iω`` the modulus fixes ``τ(ω) = ln(Π|iω − μ + k_i| / Π g_i) / (3μ)`` and the phase must
    satisfy ``Σ arg(iω − μ + k_i) + 3ωτ(ω) = 2πm``; swept over ω, refined by Brent's method.
    """
    if mu <= 0:
        return np.inf  # the modulus condition alone: Π|iω − μ + k_i| ≥ Π k_i > Π g_i (module docstring)
    n, G = len(k), np.prod(gains)

    def tau_of(w):
        return np.log(np.prod(np.abs(1j * w - mu + k)) / G) / (n * mu)

    def phase(w):
        return np.sum(np.angle(1j * w - mu + k)) + n * w * tau_of(w)

    ws = np.linspace(0.0, w_max, 40001)
    ph = np.array([phase(w) for w in ws])
    best = np.inf
    for m in range(int(np.floor(ph.min() / (2 * np.pi))), int(np.ceil(ph.max() / (2 * np.pi))) + 1):
        f = ph - 2 * np.pi * m
        for i in np.flatnonzero(f[:-1] * f[1:] <= 0):
            w = ws[i] if f[i] == 0 else brentq(lambda x: phase(x) - 2 * np.pi * m, ws[i], ws[i + 1])
            if tau_of(w) >= 0:
                best = min(best, tau_of(w))
    return best


def ring_links():
    """The paper's ring as links: the leader (sender 3) → 1, 3 → 1, 1 → 2, 2 → 3 (0-based)."""
    return np.array([3, 2, 0, 1]), np.array([0, 0, 1, 2])


def observer_error_growth(A: np.ndarray, gamma: float, tau: float, period: float, horizon: float) -> tuple[float, float]:
    """‖ς‖ at half the horizon and at its end, flying the networked observer's kernel.

    With the leader's state 0 (a trajectory of any ``A_p0``) and no offsets, ``ς`` is the error itself.
    """
    senders, receivers = ring_links()
    steps = int(round(horizon / period)) + 1
    ob = DistributedObserver(RING, PINS, gamma, A, np.zeros((3, 3)))
    net = NetworkedObserver(ob, period, receivers, senders, schedule(senders, receivers, tau, period, steps), "predict")
    zeta = np.random.default_rng(1).standard_normal((3, 6))
    leader = np.zeros(6)
    norms = np.empty(steps - 1)
    for k in range(steps - 1):
        network_advance(zeta, net.plan, leader)  # the observer kernel itself
        norms[k] = np.linalg.norm(zeta)
    return norms[(steps - 1) // 2], norms[-1]


@pytest.mark.parametrize("gamma, c", [(5.0, 1.0), (8.0, 1.5)])
def test_observer_margin_with_an_accelerating_leader_matches_its_characteristic_equation(gamma, c):
    k = gamma * (RING.sum(axis=1) + PINS)
    gains = gamma * RING[RING > 0]
    tau_star = ring_margin(k, gains, c)
    assert np.isfinite(tau_star) and ring_margin(k, gains, 0.0) == np.inf  # μ = c has the margin, μ = 0 none
    period = tau_star / 50
    horizon = 10 / c

    def diverges(tau):
        half, end = observer_error_growth(leader_model(c), gamma, tau, period, horizon)
        return end > half

    measured = bisect(diverges, 0.5 * tau_star, 2 * tau_star)
    assert measured == pytest.approx(tau_star, rel=0.10)


def test_the_observer_with_the_paper_leader_is_stable_for_every_delay():
    """Own state current, self-weight k_i ≥ the neighbours' (the pins make it strict): no root on the axis,
    checked on the sweep's modulus, and a delay 30× the observer's time constant still converges."""
    gamma = 80.0
    k = gamma * (RING.sum(axis=1) + PINS)
    ws = np.linspace(0.0, 1e4, 100001)
    modulus = np.prod(np.abs(1j * ws[:, None] + k[None, :]), axis=1) / gamma**3
    assert modulus.min() == pytest.approx(2.0, rel=1e-12)  # > 1 at every ω: never |λ| = 1, for any τ
    half, end = observer_error_growth(leader_model(0.0), gamma, tau=30 / gamma, period=0.005, horizon=60.0)
    assert end < 1e-6 * half
