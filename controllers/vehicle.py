"""One vehicle's slice of the team controller: its own rows of everything, its observer over its own messages.

The team's :class:`.formation.FormationController` is vectorised over N quadrotors, and every law
in it but the observer (9) acts on each quadrotor's row alone.  :func:`vehicle_slice` cuts
quadrotor *i*'s controller out of the team's: an N = 1 :class:`.formation_config.FormationConfig`
(its policy weights, hover command, ς(0), effectiveness map), an N = 1
:class:`.observer.DistributedObserver` (its gain γ_i, its offset δ̄_i, the leader model A_p0) and a
:class:`VehicleObserver`, the observer (9) of quadrotor *i* over the messages it receives: the links
into *i* of the team's :class:`.network_observer.NetworkedObserver`, in the same order, with the
same constants (its rows of ``Φ``, the message gain and the constant term).  Each step it is given
the messages its links hold (each sender's ``ŝ_j`` and the step it was sent at), and advances its
own ``ς_i`` with the team's kernel (:func:`.network_observer.network_advance`) on a plan of one
vehicle, so that it computes what the team's kernel computes for row *i*, operation for operation.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from scipy.linalg import expm

from .formation_config import FormationConfig
from .network_observer import NetworkedObserver, NetworkPlan, network_advance
from .observer import DistributedObserver
from .policy import PolynomialPolicy

#: Slots of the vehicle's message history before its links': its own broadcast, the kernel's leader slot (unused).
_OWN, _LINKS = 0, 2


class VehicleObserver(NetworkedObserver):
    """Observer (9) of one quadrotor over the messages it receives (module docstring).

    Parameters
    ----------
    A0 : (6, 6) the leader model ``A_p0`` every vehicle knows
    period : T [s], the controller's step
    weights : (m,) ``w_ij`` or ``ρ_i`` of the m links into the vehicle, in the team's link order
    decay, message_gain : (6, 6) the vehicle's ``Φ_i`` and message gain (:class:`.network_observer.NetworkPlan`)
    constant : (6,) ``γ_i Ψ_i (d_i + ρ_i) δ̄_i``
    delta_bar : (6,) ``δ̄_i``
    steps : S, the steps of the run
    stale : ``"hold"`` or ``"predict"``
    """

    def __init__(self, A0, period, weights, decay, message_gain, constant, delta_bar, steps, stale):
        m = len(weights)
        self.period, self.stale, self.steps, self.A0 = period, stale, steps, np.asarray(A0, dtype=float)
        self._E = expm(self.A0 * period)
        powers = np.eye(6)[None] if stale == "predict" else np.zeros((0, 6, 6))
        self.plan = NetworkPlan(
            np.zeros(m, dtype=np.int64), np.arange(_LINKS, _LINKS + m, dtype=np.int64), np.array(weights, dtype=float),
            np.full((steps, m), -1, dtype=np.int64), np.full((steps, _LINKS + m, 6), np.nan),
            np.array(delta_bar, dtype=float).reshape(1, 6), np.array(decay, dtype=float).reshape(1, 6, 6),
            np.array(message_gain, dtype=float).reshape(1, 6, 6), np.array(constant, dtype=float).reshape(1, 6),
            powers, np.zeros((1, 6)), np.zeros(1, dtype=np.int64),
        )  # fmt: skip
        self._received = -1

    @property
    def n_links(self) -> int:
        """How many links come into the vehicle."""
        return self.plan.weight.shape[0]

    @property
    def step_index(self) -> int:
        """The step the observer takes next."""
        return int(self.plan.step[0])

    def reset(self) -> None:
        """Back to step 0: nothing received."""
        self.plan.step[0] = 0
        self.plan.history.fill(np.nan)
        self.plan.source.fill(-1)
        self._received = -1

    def receive(self, step: int, sent: np.ndarray, messages: np.ndarray) -> None:
        """The messages the vehicle's links hold at ``step``: ``sent`` (m,) the step each was sent at
        (−1: nothing received yet on that link), ``messages`` (m, 6) each sender's ``ŝ_j`` (ignored where −1)."""
        sent = np.asarray(sent, dtype=np.int64)
        if step != self.step_index or sent.shape != (self.n_links,) or np.any(sent > step):
            raise ValueError(f"messages for step {step} (sent at {sent.tolist()}) at the observer's step {self.step_index}")
        oldest = int(step - sent[sent >= 0].min(initial=step))
        if self.stale == "predict" and oldest >= self.plan.powers.shape[0]:
            self._grow_powers(oldest)
        self.plan.source[step] = sent
        for e in np.flatnonzero(sent >= 0):
            self.plan.history[sent[e], _LINKS + e] = messages[e]
        self._received = step

    def _grow_powers(self, oldest: int) -> None:
        """``e^{A_p0 n T}`` up to ``n = oldest``, by the team's recursion ``P_n = E P_{n−1}``."""
        old = self.plan.powers
        powers = np.empty((oldest + 1, 6, 6))
        powers[: old.shape[0]] = old
        for m in range(old.shape[0], oldest + 1):
            powers[m] = self._E @ powers[m - 1]
        p = self.plan
        self.plan = NetworkPlan(
            p.receiver, p.sender, p.weight, p.source, p.history, p.delta_bar, p.decay, p.message_gain, p.constant, powers, p.work, p.step
        )

    def step(self, zeta: np.ndarray, leader_state: np.ndarray) -> np.ndarray:
        """Advance the vehicle's ``ς_i`` (1, 6) by one period from the messages received for this step (a new array).

        ``leader_state`` is not read: the vehicle hears the leader only through its messages."""
        if self._received != self.step_index:
            raise ValueError(f"the observer's step {self.step_index} has received no messages")
        if self.step_index >= self.steps:
            raise ValueError(f"the run has {self.steps} steps; step {self.step_index} asked")
        out = np.array(zeta, dtype=float)
        network_advance(out, self.plan, np.zeros(6))
        return out


def vehicle_links(network: NetworkedObserver, i: int) -> np.ndarray:
    """The team's link indices into quadrotor ``i`` (0-based), in the team's order."""
    return np.flatnonzero(network.plan.receiver == i)


def vehicle_observer(observer: DistributedObserver, network: NetworkedObserver, i: int) -> VehicleObserver:
    """Quadrotor ``i``'s (0-based) observer over its messages: its links and rows of the team's networked observer."""
    plan, e = network.plan, vehicle_links(network, i)
    return VehicleObserver(
        observer.A0, network.period, plan.weight[e], plan.decay[i], plan.message_gain[i], plan.constant[i], plan.delta_bar[i],
        network.steps, network.stale,
    )  # fmt: skip


def _policy_row(policy: PolynomialPolicy, i: int) -> PolynomialPolicy:
    return PolynomialPolicy(policy.basis, policy.weights[i : i + 1], policy.input_map)


def _row(x, i):
    return None if x is None else np.array(np.asarray(x)[i : i + 1])


def vehicle_slice(
    config: FormationConfig, observer: DistributedObserver, network: NetworkedObserver, i: int
) -> tuple[FormationConfig, DistributedObserver, VehicleObserver]:
    """Quadrotor ``i``'s (0-based) controller cut out of the team's (module docstring).

    Returns the N = 1 configuration and observer, and the vehicle's networked observer, from which
    ``FormationController(config, observer, network=vehicle_observer)`` is the vehicle's controller.
    """
    if config.reference_override is not None or config.position_exploration is not None:
        raise ValueError("a learning flight's controller (reference override, exploration) is not split into vehicles")
    eff = config.effectiveness
    if eff is not None:
        eff = replace(eff, B=_row(eff.B, i), offset=_row(eff.offset, i), residual_std=_row(eff.residual_std, i))
    sliced = replace(
        config,
        position_policy=_policy_row(config.position_policy, i),
        attitude_policy=_policy_row(config.attitude_policy, i),
        hover_command=_row(config.hover_command, i),
        observer_initial=_row(config.observer_initial, i),
        effectiveness=eff,
    )
    own = DistributedObserver(
        np.zeros((1, 1)), observer.pins[i : i + 1], observer.gamma[i : i + 1], observer.A0, observer.delta_bar[i : i + 1, :3]
    )
    return sliced, own, vehicle_observer(observer, network, i)
