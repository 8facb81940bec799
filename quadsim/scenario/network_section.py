"""The scenario's ``network`` section: how the team's messages travel (quadsim.sim.network), and its checks.

A link is written ``[from, to]``: ``[3, 1]`` carries quadrotor 3's observer state to quadrotor 1
(``w_13 > 0``: 1 hears 3); ``[0, i]`` is the leader's broadcast to a pinned quadrotor *i*
(``ρ_i > 0``).  Quadrotors are 1-based, 0 is the leader.  No ``network`` section: every
quadrotor hears its neighbours' current state continuously, as in the paper.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import Field

from quadsim.errors import ScenarioError
from quadsim.scenario.sections import StrictModel

Link = tuple[int, int]


class Loss(StrictModel):
    model: Literal["bernoulli", "gilbert_elliott"] = Field(
        "bernoulli", description="bernoulli: each message lost independently; gilbert_elliott: lost in bursts (two-state chain)"
    )
    probability: float = Field(0.0, ge=0, lt=1, description="the share of messages lost (the chain's stationary loss for gilbert_elliott)")
    burst_length: float = Field(1.0, ge=1, description="gilbert_elliott: mean length of a burst of lost messages [messages]")


class LinkOverride(StrictModel):
    link: Link = Field(description="[from, to]: 1-based quadrotors, 0 the leader")
    rate: float | None = Field(None, gt=0, description="this link's message rate [Hz] (default: the section's)")
    latency: float | None = Field(None, ge=0, description="this link's fixed latency [s]")
    jitter: float | None = Field(None, ge=0, description="this link's jitter [s]")
    loss: Loss | None = Field(None, description="this link's loss")


class LinkEvent(StrictModel):
    time: float = Field(ge=0, description="when the link switches [s]")
    link: Link = Field(description="[from, to]: 1-based quadrotors, 0 the leader")
    state: Literal["down", "up"] = Field(description="down: no message gets through from now; up: they do again")


class Network(StrictModel):
    rate: float = Field(50.0, gt=0, description="messages per second each sender broadcasts on each link [Hz]")
    latency: float = Field(0.0, ge=0, description="fixed latency of every message [s]")
    jitter: float = Field(0.0, ge=0, description="latency + U(−jitter, +jitter), seeded by `seed`, at least 0 [s]")
    loss: Loss = Field(Loss(), description="message loss on every link")
    links: list[LinkOverride] = Field([], description="per-link settings over the section's")
    events: list[LinkEvent] = Field([], description="links going down and up; every link starts up")


def team_links(adjacency, pin_gains) -> list[Link]:
    """Every link of the graph, ``[from, to]`` (1-based, 0 the leader): the pins first, then row by row."""
    W, pins = np.asarray(adjacency, dtype=float), np.asarray(pin_gains, dtype=float)
    links = [(0, i + 1) for i in np.flatnonzero(pins > 0)]
    links += [(int(j) + 1, int(i) + 1) for i, j in zip(*np.nonzero(W > 0))]
    return links


def check_network(network: Network | None, adjacency, pin_gains, duration: float, source: str) -> None:
    """Every link the section names exists in the graph (an event at or after the end never happens:
    a scenario shortened with ``--set duration=…`` keeps its events)."""
    if network is None:
        return
    known = set(team_links(adjacency, pin_gains))
    named = [(f"network.links.{k + 1}.link", o.link) for k, o in enumerate(network.links)]
    named += [(f"network.events.{k + 1}.link", e.link) for k, e in enumerate(network.events)]
    for field, link in named:
        if tuple(link) not in known:
            j, i = link
            what = f"quadrotor {i} does not hear quadrotor {j} (graph.adjacency)" if j else f"quadrotor {i} is not pinned (graph.pin_gains)"
            raise ScenarioError(source, field, f"no link {list(link)} in the team's graph: {what}")
    seen = [tuple(o.link) for o in network.links]
    if len(set(seen)) != len(seen):
        raise ScenarioError(source, "network.links", "a link is set twice")
