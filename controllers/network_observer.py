"""Observer (9) over a network: each quadrotor hears its neighbours only through the messages it received.

This is the boundary between the vehicles.  Quadrotor *i*'s observer reads its own state ``ς_i``
(current) and, for each link ``j → i`` (a neighbour, or the leader for a pinned quadrotor), the last
message it received on that link: the sender's leader estimate ``ŝ_j = ς_j − δ̄_j`` (the leader's
state ``x_p0`` on a leader link) as it was when sent, and its age.  Nothing else of the team is read.
The team's step stays vectorised: the messages in use are arrays ``(E, 6)`` over the E links, with
their ages ``(E,)``, gathered from the senders' broadcast history by a precomputed schedule
(which message each link holds at each step, :class:`NetworkPlan`).

Over one period ``T`` the received messages are held (zero-order hold, ``stale="hold"``) or
predicted forward with the leader model, ``ŝ_j(t) = e^{A_p0 (age + s)} ŝ_j`` (``"predict"``), and (9)
for vehicle *i* is linear with a constant or exponential input, integrated exactly:

    dς_i/dt = (A_p0 − k_i I) ς_i + γ_i [ Σ_j w_ij m_ij + ρ_i m_i0 + (d_i + ρ_i) δ̄_i ],   k_i = γ_i (d_i + ρ_i)

    hold:     ς_i(T) = Φ_i ς_i + γ_i Ψ_i (c_i + (d_i + ρ_i) δ̄_i),  Φ_i = e^{−k_i T} e^{A_p0 T},  Ψ_i = ∫_0^T e^{−k_i s} e^{A_p0 s} ds
    predict:  ς_i(T) = Φ_i ς_i + γ_i (1 − e^{−k_i T}) / k_i · e^{A_p0 T} c_i + γ_i Ψ_i (d_i + ρ_i) δ̄_i

with ``c_i = Σ_j w_ij m_ij + ρ_i m_i0`` the weighted messages at the period's start (``e^{A_p0 T}`` and
``e^{−k_i T}`` commute, which gives the predict form in closed form).  A link that has delivered no
message yet counts as agreeing with the receiver (its message is ``ŝ_i``).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.linalg import expm

from .jit import compiled

STALE_MODES = ("hold", "predict")


class NetworkPlan(NamedTuple):
    """One networked observer period (:func:`network_advance`), for N quadrotors, E links, S steps.

    ``receiver``, ``sender`` (E,) int64: link ``sender → receiver`` (0-based; ``sender == N`` the leader);
    ``weight`` (E,) ``w_ij`` or ``ρ_i``; ``source`` (S, E) int64: the step whose broadcast each link holds
    at each step (−1: none yet); ``history`` (S, N + 1, 6): the broadcasts ``ŝ_j`` and ``x_p0`` per step
    (written as the run goes); ``delta_bar`` (N, 6); ``decay`` (N, 6, 6) ``Φ_i``; ``message_gain`` (N, 6, 6)
    ``γ_i Ψ_i`` or ``γ_i (1 − e^{−k_i T})/k_i e^{A_p0 T}``; ``constant`` (N, 6) ``γ_i Ψ_i (d_i + ρ_i) δ̄_i``;
    ``powers`` (K, 6, 6) ``e^{A_p0 n T}``, n = 0 … K − 1 (predict; K = 0 for hold); ``work`` (N, 6) a buffer;
    ``step`` (1,) int64 the next step's index.
    """

    receiver: np.ndarray
    sender: np.ndarray
    weight: np.ndarray
    source: np.ndarray
    history: np.ndarray
    delta_bar: np.ndarray
    decay: np.ndarray
    message_gain: np.ndarray
    constant: np.ndarray
    powers: np.ndarray
    work: np.ndarray
    step: np.ndarray


def no_network() -> NetworkPlan:
    """A stand-in of :class:`NetworkPlan`'s numba types for an observer without a network (never read)."""
    empty3, idx = np.zeros((0, 6, 6)), np.zeros(0, dtype=np.int64)
    return NetworkPlan(
        idx, idx, np.zeros(0), np.zeros((0, 0), dtype=np.int64), np.zeros((0, 0, 6)), np.zeros((0, 6)), empty3, empty3,
        np.zeros((0, 6)), empty3, np.zeros((0, 6)), np.zeros(1, dtype=np.int64),
    )  # fmt: skip


@compiled
def network_advance(zeta, net, leader):
    """One period of the networked observer in place (module docstring); broadcasts step ``net.step[0]`` first.

    ``zeta`` (N, 6) ``ς``, ``leader`` (6,) ``x_p0`` at the step (what the leader broadcasts).
    """
    k = net.step[0]
    n = zeta.shape[0]
    hist, c = net.history, net.work
    for i in range(n):
        for a in range(6):
            hist[k, i, a] = zeta[i, a] - net.delta_bar[i, a]
            c[i, a] = 0.0
    for a in range(6):
        hist[k, n, a] = leader[a]
    predict = net.powers.shape[0] > 0
    for e in range(net.receiver.shape[0]):
        i, s, w = net.receiver[e], net.source[k, e], net.weight[e]
        if s < 0:  # nothing heard on this link yet: it agrees with the receiver
            for a in range(6):
                c[i, a] += w * hist[k, i, a]
            continue
        j = net.sender[e]
        if predict:
            P = net.powers[k - s]
            for a in range(6):
                acc = 0.0
                for b in range(6):
                    acc += P[a, b] * hist[s, j, b]
                c[i, a] += w * acc
        else:
            for a in range(6):
                c[i, a] += w * hist[s, j, a]
    for i in range(n):
        row = np.empty(6)
        for a in range(6):
            acc = net.constant[i, a]
            for b in range(6):
                acc += net.decay[i, a, b] * zeta[i, b] + net.message_gain[i, a, b] * c[i, b]
            row[a] = acc
        for a in range(6):
            zeta[i, a] = row[a]
    net.step[0] = k + 1


class NetworkedObserver:
    """Steps observer (9) (a :class:`.observer.DistributedObserver`) over a network, period by period.

    Parameters
    ----------
    observer : the observer's graph, gains, leader model ``A_p0`` and offsets
    period : T [s], the controller's step
    receiver, sender : (E,) the links ``sender → receiver`` (0-based; ``sender == N``: the leader); each
        must be an edge of the graph (``w_ij > 0``) or a pin (``ρ_i > 0``)
    source : (S, E) the step whose broadcast each link holds at each of S steps (−1: none yet); every
        entry ≤ its step
    stale : ``"hold"`` or ``"predict"`` (module docstring)
    """

    method = "network"
    transition = None

    def __init__(self, observer, period: float, receiver, sender, source, stale: str = "predict"):
        if stale not in STALE_MODES:
            raise ValueError(f"observer.stale must be one of {STALE_MODES}, got {stale!r}")
        n, A = observer.n, observer.A0
        receiver, sender = np.ascontiguousarray(receiver, dtype=np.int64), np.ascontiguousarray(sender, dtype=np.int64)
        source = np.ascontiguousarray(source, dtype=np.int64)
        weight = np.where(sender == n, observer.pins[receiver], observer.W[receiver, np.minimum(sender, n - 1)])
        if np.any(weight <= 0):
            raise ValueError("a network link that is not an edge of the graph (w_ij = 0) or a pin (ρ_i = 0)")
        steps = np.arange(source.shape[0])[:, None]
        if np.any(source > steps):
            raise ValueError("a message used before it was sent")
        self.observer, self.period, self.stale, self.steps = observer, period, stale, source.shape[0]
        # the degree the network sees: each vehicle's received links (the graph's, when every edge is a link)
        heard = np.zeros(n)
        np.add.at(heard, receiver, weight)
        k_i = observer.gamma * heard
        E = expm(A * period)
        decay = np.exp(-k_i * period)[:, None, None] * E
        psi = np.empty((n, 6, 6))
        for i in range(n):  # Ψ_i = ∫_0^T e^{(A − k_i I) s} ds: Van Loan's block
            V = np.zeros((12, 12))
            V[:6, :6], V[:6, 6:] = A - k_i[i] * np.eye(6), np.eye(6)
            psi[i] = expm(V * period)[:6, 6:]
        gamma = observer.gamma[:, None, None]
        constant = np.einsum("nab,nb->na", gamma * psi, heard[:, None] * observer.delta_bar)
        if stale == "hold":
            gain, powers = gamma * psi, np.zeros((0, 6, 6))
        else:
            ratio = np.where(k_i > 0, -np.expm1(-k_i * period) / np.where(k_i > 0, k_i, 1.0), period)
            gain = (observer.gamma * ratio)[:, None, None] * E
            oldest = int((steps - np.where(source < 0, steps, source)).max(initial=0))
            powers = np.empty((oldest + 1, 6, 6))
            powers[0] = np.eye(6)
            for m in range(1, oldest + 1):
                powers[m] = E @ powers[m - 1]
        self.plan = NetworkPlan(
            receiver, sender, np.ascontiguousarray(weight, dtype=float), source, np.full((self.steps, n + 1, 6), np.nan),
            np.ascontiguousarray(observer.delta_bar), np.ascontiguousarray(decay), np.ascontiguousarray(gain),
            np.ascontiguousarray(constant), np.ascontiguousarray(powers), np.zeros((n, 6)), np.zeros(1, dtype=np.int64),
        )  # fmt: skip

    def reset(self) -> None:
        """Back to step 0 (a new run): nothing broadcast yet."""
        self.plan.step[0] = 0
        self.plan.history.fill(np.nan)

    def step(self, zeta: np.ndarray, leader_state: np.ndarray) -> np.ndarray:
        """Advance ``ς`` (N, 6) by one period (a new array), from the messages held at this step."""
        if self.plan.step[0] >= self.steps:
            raise ValueError(f"the network's schedule covers {self.steps} steps; step {self.plan.step[0]} asked")
        out = np.array(zeta, dtype=float)
        network_advance(out, self.plan, np.ascontiguousarray(leader_state, dtype=float))
        return out
