"""The run's network (its ``network`` section) → the links, their message schedule, the networked observer.

Links are 0-based here, the leader the sender ``N`` (:mod:`quadsim.sim.network`); the scenario
writes them 1-based with 0 the leader (:mod:`quadsim.scenario.network_section`).
"""

from __future__ import annotations

import numpy as np

from quadsim.assembly.spec import RunSpec
from quadsim.controllers.formation import FormationController
from quadsim.controllers.network_observer import NetworkedObserver
from quadsim.controllers.observer import DistributedObserver
from quadsim.errors import ScenarioError
from quadsim.scenario.network_section import Link, Loss, team_links
from quadsim.sim.network import LinkEvent, LinkModel, message_ages, message_schedule
from quadsim.sim.partition import CutOff, cut_offs
from quadsim.sim.processes import ProcessTeam


def _internal(link: Link, n: int) -> tuple[int, int]:
    """``[from, to]`` (1-based, 0 the leader) → ``(sender, receiver)`` (0-based, the leader ``n``)."""
    j, i = link
    return (n if j == 0 else j - 1), i - 1


def _model(rate: float, latency: float, jitter: float, loss: Loss) -> LinkModel:
    return LinkModel(rate, latency, jitter, loss.probability, loss.model, loss.burst_length)


def links(spec: RunSpec) -> tuple[np.ndarray, np.ndarray, list[LinkModel], list[LinkEvent]]:
    """The run's links: senders and receivers (E,), each link's model, and the link events (0-based)."""
    net, n = spec.network, spec.n_quads
    named = team_links(spec.adjacency, spec.pin_gains)
    overrides = {tuple(o.link): o for o in net.links}
    models = []
    for link in named:
        o = overrides.get(link)
        if o is None:
            models.append(_model(net.rate, net.latency, net.jitter, net.loss))
            continue
        pick = lambda mine, default: default if mine is None else mine  # noqa: E731
        models.append(_model(pick(o.rate, net.rate), pick(o.latency, net.latency), pick(o.jitter, net.jitter), pick(o.loss, net.loss)))
    pairs = np.array([_internal(link, n) for link in named], dtype=np.int64).reshape(-1, 2)
    events = [LinkEvent(e.time, *_internal(e.link, n), e.state == "up") for e in net.events]
    return pairs[:, 0], pairs[:, 1], models, events


def link_names(spec: RunSpec) -> np.ndarray:
    """The links ``[from, to]`` (E, 2), 1-based with 0 the leader, in the order of the log's message ages."""
    return np.array(team_links(spec.adjacency, spec.pin_gains), dtype=np.int64).reshape(-1, 2)


def steps(spec: RunSpec) -> int:
    """Controller steps of the run (samples of its log)."""
    return int(round(spec.duration / spec.attitude_period)) + 1


def schedule(spec: RunSpec) -> np.ndarray:
    """(steps, E): the step whose broadcast each link holds at each step (:func:`quadsim.sim.network.message_schedule`)."""
    senders, receivers, models, events = links(spec)
    return message_schedule(senders, receivers, models, events, steps(spec), spec.attitude_period, spec.seed)


def networked_observer(spec: RunSpec, observer: DistributedObserver) -> NetworkedObserver | None:
    """The observer stepped over the run's network (None without a ``network`` section)."""
    if spec.network is None:
        return None
    senders, receivers, _, _ = links(spec)
    return NetworkedObserver(observer, spec.attitude_period, receivers, senders, schedule(spec), spec.observer_stale)


def process_team(spec: RunSpec, controller, name: str) -> ProcessTeam:
    """The run's team controller split into one process per quadrotor (``quadsim run --processes``).

    The vehicles hear each other only through messages, so the scenario needs a ``network`` section
    (a ScenarioError otherwise), and the controller must be the built-in formation controller.
    """
    if spec.network is None:
        raise ScenarioError(
            spec.name,
            "network",
            "--processes needs a network section: each vehicle hears the others only through messages "
            "(for example --set network.rate=200 for a message every step with no latency)",
        )
    if not isinstance(controller, FormationController):
        raise ScenarioError(
            spec.name, "controller.name", f"--processes splits the built-in formation controller into vehicles; {name} is not it"
        )
    return ProcessTeam(controller, networked_observer(spec, controller.observer), name=name)


def run_cut_offs(spec: RunSpec) -> list[CutOff]:
    """Every interval in which the link events leave quadrotors without a path from the leader."""
    if spec.network is None:
        return []
    senders, receivers, _, events = links(spec)
    return cut_offs(spec.n_quads, senders, receivers, events, spec.duration)


#: The log's network arrays (a run with a ``network`` section): name → (shape, unit, meaning).
NETWORK_LOG_FIELDS = {
    "message_age": ("(T, E)", "s", "age of the message each link holds at each sample (NaN: none received yet)"),
    "message_links": ("(E, 2)", "index", "the links [from, to] of message_age's columns, 1-based quadrotors, 0 the leader"),
}


def network_log(spec: RunSpec, samples: int) -> dict[str, np.ndarray]:
    """The log's network arrays for a run of ``samples`` samples (:data:`NETWORK_LOG_FIELDS`; none without a network)."""
    if spec.network is None:
        return {}
    ages = message_ages(schedule(spec), spec.attitude_period)[:samples]
    return {"message_age": np.where(np.isfinite(ages), ages, np.nan), "message_links": link_names(spec)}


def cut_off_lines(spec: RunSpec) -> list[str]:
    """What a run says before it flies about its partitions (nothing without a network)."""
    if spec.network is None:
        return []
    found = run_cut_offs(spec)
    if not found:
        return ["network: every quadrotor has a path from the leader throughout"]
    return ["network: " + c.describe() for c in found]
