"""The team's network: when each message is sent, when (and whether) it arrives, precomputed from the seed.

Every link ``j → i`` (quadrotor *i* hears *j*, or the leader for a pinned *i*) carries the sender's
broadcasts.  A sender broadcasts at ``rate`` Hz from a phase drawn once per sender, at the first
controller step at or after each send time (its observer runs at the controller's rate).  Each
message on a link

* is lost with probability ``loss``: independently (``bernoulli``), or in bursts
  (``gilbert_elliott``: a two-state chain over the link's messages, every message lost in the bad
  state, none in the good one, stationary loss ``loss`` and mean burst ``burst_length`` messages,
  so ``P(bad → good) = 1 / burst_length`` and ``P(good → bad) = loss / (burst_length (1 − loss))``);
* is lost while the link is down (a link event's interval, by its send time);
* otherwise arrives ``latency + U(−jitter, +jitter)`` seconds (at least 0) after it was sent, and is
  read at the first controller step at or after its arrival.

A link holds the newest message (by send time) that has arrived.  The result is, for every step and
link, the step whose broadcast the link holds (:func:`message_schedule`): the run indexes it and
draws nothing, so it is deterministic with the seed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: The loss models.
LOSS_MODELS = ("bernoulli", "gilbert_elliott")
#: Rounding slack when a time is turned into a step index (a time on a step is that step).
_EPS = 1e-9


@dataclass(frozen=True)
class LinkModel:
    """One link's message rate [Hz], latency and jitter [s], loss probability and model, mean burst [messages]."""

    rate: float
    latency: float = 0.0
    jitter: float = 0.0
    loss: float = 0.0
    loss_model: str = "bernoulli"
    burst_length: float = 1.0

    def __post_init__(self):
        if self.loss_model not in LOSS_MODELS:
            raise ValueError(f"loss model must be one of {LOSS_MODELS}, got {self.loss_model!r}")
        if not (self.rate > 0 and self.latency >= 0 and self.jitter >= 0 and 0 <= self.loss < 1 and self.burst_length >= 1):
            raise ValueError(f"a link model needs rate > 0, latency, jitter ≥ 0, 0 ≤ loss < 1, burst_length ≥ 1: {self}")


@dataclass(frozen=True)
class LinkEvent:
    """At ``time`` [s] the link ``sender → receiver`` (0-based, ``sender == N`` the leader) goes down or up."""

    time: float
    sender: int
    receiver: int
    up: bool


def down_intervals(events: list[LinkEvent], sender: int, receiver: int, duration: float) -> list[tuple[float, float]]:
    """The intervals ``[start, end)`` in which the link is down (every link starts up)."""
    intervals, since = [], None
    for ev in sorted((e for e in events if (e.sender, e.receiver) == (sender, receiver)), key=lambda e: e.time):
        if not ev.up and since is None:
            since = ev.time
        elif ev.up and since is not None:
            intervals.append((since, ev.time))
            since = None
    if since is not None:
        intervals.append((since, max(duration, since)))
    return intervals


def _lost(model: LinkModel, count: int, rng: np.random.Generator) -> np.ndarray:
    """Which of ``count`` successive messages the loss model drops (bool)."""
    if model.loss == 0.0:
        return np.zeros(count, dtype=bool)
    if model.loss_model == "bernoulli":
        return rng.random(count) < model.loss
    recover = 1.0 / model.burst_length
    fall = model.loss / (model.burst_length * (1.0 - model.loss))
    draws = rng.random(count)
    lost = np.empty(count, dtype=bool)
    bad = rng.random() < model.loss  # the chain's stationary state at the first message
    for m in range(count):  # a two-state chain: one pass over the link's messages, before the run
        lost[m] = bad
        bad = (draws[m] >= recover) if bad else (draws[m] < fall)
    return lost


def message_schedule(
    senders: np.ndarray,
    receivers: np.ndarray,
    models: list[LinkModel],
    events: list[LinkEvent],
    n_steps: int,
    period: float,
    seed: int,
) -> np.ndarray:
    """For each of ``n_steps`` controller steps and each link, the step whose broadcast it holds (−1: none yet).

    Parameters
    ----------
    senders, receivers : (E,) the links (0-based; a sender equal to the team size is the leader)
    models : one :class:`LinkModel` per link
    events : the links' down/up events
    n_steps : steps of the run (times ``k · period``)
    period : the controller's step [s]
    seed : the run's seed (the network draws from its own stream of it)

    Returns
    -------
    (n_steps, E) int64
    """
    rng = np.random.default_rng([seed, 26])
    duration = (n_steps - 1) * period
    phases: dict[int, float] = {}
    for j in sorted(set(int(s) for s in senders)):
        rate = min(m.rate for m, s in zip(models, senders) if s == j)
        phases[j] = rng.random() / rate
    source = np.empty((n_steps, len(senders)), dtype=np.int64)
    for e, (j, i, model) in enumerate(zip(senders, receivers, models)):
        sent_t = np.arange(phases[int(j)], duration + period, 1.0 / model.rate)
        sent = np.unique(np.ceil(sent_t / period - _EPS).astype(np.int64))  # a step sends once, however fast the rate
        sent = sent[sent < n_steps]
        jitter = rng.uniform(-model.jitter, model.jitter, sent.size) if model.jitter > 0 else np.zeros(sent.size)
        arrival = sent * period + np.maximum(model.latency + jitter, 0.0)
        keep = ~_lost(model, sent.size, rng)
        for start, end in down_intervals(events, int(j), int(i), duration):
            t = sent * period
            keep &= ~((t >= start - _EPS) & (t < end - _EPS))
        read = np.ceil(arrival / period - _EPS).astype(np.int64)
        keep &= read < n_steps
        held = np.full(n_steps, -1, dtype=np.int64)
        np.maximum.at(held, read[keep], sent[keep])
        source[:, e] = np.maximum.accumulate(held)
    return source


def message_ages(source: np.ndarray, period: float) -> np.ndarray:
    """Each link's message age at each step [s] (``inf`` where nothing has arrived yet)."""
    steps = np.arange(source.shape[0])[:, None]
    return np.where(source < 0, np.inf, (steps - source) * period)
