"""The team's network: the message schedule (rate, latency, jitter, loss, outages), the observer over the
received messages against the exact discretisation of (9) with held or predicted messages, the
partition report, and a networked scenario end to end (compiled and Python loops alike).
"""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from conftest import REPO
from quadsim.controllers.network_observer import NetworkedObserver, network_advance
from quadsim.controllers.observer import DistributedObserver
from scipy.linalg import expm
from scipy.sparse import csr_array
from scipy.sparse.csgraph import breadth_first_order

from quadsim.errors import ScenarioError
from quadsim.sim.network import LinkEvent, LinkModel, message_ages, message_schedule
from quadsim.sim.partition import cut_off_seconds, cut_offs

OUTAGE = REPO / "scenarios" / "network_outage.yaml"
PERIOD = 0.005


def one_link(model: LinkModel, steps: int = 4001, events=(), seed: int = 0) -> np.ndarray:
    """The schedule of a single link quadrotor 1 → 2 (0-based 0 → 1), ``(steps,)``."""
    return message_schedule(np.array([0]), np.array([1]), [model], list(events), steps, PERIOD, seed)[:, 0]


def sent_steps(model: LinkModel, steps: int, seed: int = 0) -> np.ndarray:
    """The steps the link's messages leave on: its schedule with nothing lost and no latency."""
    lossless = LinkModel(model.rate)
    held = one_link(lossless, steps, seed=seed)
    return np.unique(held[held >= 0])


# --- the schedule ------------------------------------------------------------------------------
def test_a_fixed_latency_delays_every_message_by_it_and_the_rate_spaces_them():
    model = LinkModel(rate=50.0, latency=0.02)  # 4 periods apart, 4 periods late
    src = one_link(model)
    k = np.arange(src.size)
    ages = (k - src)[src >= 0]
    assert set(ages.tolist()) == {4, 5, 6, 7}  # the latency, then one more period per step until the next
    assert np.all(np.diff(src) >= 0)


def test_bernoulli_loss_drops_its_share_of_the_messages():
    p, steps = 0.1, 40001
    model = LinkModel(rate=200.0, loss=p)
    sent = sent_steps(model, steps)
    src = one_link(model, steps)
    delivered = np.unique(src[src >= 0]).size
    lost = 1 - delivered / sent.size
    sigma = np.sqrt(p * (1 - p) / sent.size)  # binomial
    assert abs(lost - p) < 4 * sigma


def test_gilbert_elliott_loses_in_bursts_of_the_mean_length():
    p, burst, steps = 0.2, 4.0, 80001
    model = LinkModel(rate=200.0, loss=p, loss_model="gilbert_elliott", burst_length=burst)
    sent = sent_steps(model, steps)
    src = one_link(model, steps)
    lost = ~np.isin(sent, src[src >= 0])
    edges = np.diff(np.concatenate([[0], lost.astype(int), [0]]))
    runs = np.flatnonzero(edges == -1) - np.flatnonzero(edges == 1)
    assert abs(lost.mean() - p) < 0.03  # the chain's stationary loss (correlated samples: a loose bound)
    sigma = np.sqrt(burst * (burst - 1)) / np.sqrt(runs.size)  # a burst is geometric with mean B
    assert abs(runs.mean() - burst) < 4 * sigma


def test_jitter_keeps_the_newest_message_and_bounds_the_age():
    model = LinkModel(rate=50.0, latency=0.02, jitter=0.01)
    src = one_link(model)
    assert np.all(np.diff(src) >= 0)  # a message overtaken in flight never replaces a newer one
    ages = message_ages(src[:, None], PERIOD)[:, 0]
    held = np.isfinite(ages)
    # the oldest a message can be: the latest arrival (latency + jitter, read at the next step) plus a gap of 1/rate
    assert ages[held].max() <= 0.02 + 0.01 + 1 / 50 + PERIOD + 1e-12
    assert ages[held].min() >= 0.02 - 0.01 - 1e-12
    assert not np.array_equal(src, one_link(model, seed=1)) and np.array_equal(src, one_link(model, seed=0))


def test_a_link_that_is_down_delivers_nothing_and_recovers_when_it_is_up():
    model = LinkModel(rate=50.0, latency=0.02)
    events = [LinkEvent(8.0, 0, 1, up=False), LinkEvent(10.0, 0, 1, up=True)]
    src = one_link(model, events=events)
    t = np.arange(src.size) * PERIOD
    silent = (t >= 8.0 + 0.02 + 1 / 50) & (t < 10.0)
    assert np.all(src[silent] * PERIOD < 8.0)  # what it holds was sent before the outage
    ages = (np.arange(src.size) - src) * PERIOD
    assert np.allclose(np.diff(ages[silent]), PERIOD)  # the age grows one period per step
    back = t >= 10.0 + 0.02 + 1 / 50
    assert ages[back].max() <= 0.02 + 1 / 50 + 1e-12


# --- the observer kernel over messages --------------------------------------------------------
def paper_like_observer(gamma=80.0):
    A = np.zeros((6, 6))
    A[:3, 3:] = np.eye(3)
    A[3:, 3:] = -0.3 * np.eye(3)  # any leader model: a drag-like one, so e^{A t} is not a polynomial
    W = np.array([[0, 0, 1.0], [0.5, 0, 0], [0, 2.0, 0]])
    offsets = np.random.default_rng(2).standard_normal((3, 3))
    return DistributedObserver(W, np.array([1.5, 0, 0]), gamma, A, offsets)


@pytest.mark.parametrize("stale", ["hold", "predict"])
def test_the_networked_step_is_the_exact_discretisation_of_9_with_its_messages(stale):
    """Against scipy's expm of each vehicle's system over a period with its messages held (a constant
    input) or predicted (an input that obeys dv/dt = A_p0 v): to round-off (1e-12 of the state)."""
    ob = paper_like_observer()
    n, lag, steps = ob.n, 3, 40
    senders, receivers = np.array([3, 2, 0, 1]), np.array([0, 0, 1, 2])  # leader → 1, 3 → 1, 1 → 2, 2 → 3
    source = np.maximum(np.arange(steps)[:, None] - lag, -1) * np.ones((1, 4), dtype=np.int64)
    net = NetworkedObserver(ob, PERIOD, receivers, senders, source, stale)
    rng = np.random.default_rng(4)
    zeta = rng.standard_normal((n, 6))
    mine = zeta.copy()
    history = []
    A, db, k = ob.A0, ob.delta_bar, ob.gamma * (ob.degree + ob.pins)
    weight = np.array([ob.pins[0], ob.W[0, 2], ob.W[1, 0], ob.W[2, 1]])
    for step in range(steps):
        leader = rng.standard_normal(6)
        history.append(np.vstack([mine - db, leader]))  # what each vehicle (and the leader) broadcasts
        network_advance(zeta, net.plan, leader)
        new = np.empty_like(mine)
        for i in range(n):
            c = np.zeros(6)
            for e in np.flatnonzero(receivers == i):
                s = source[step, e]
                msg = history[step][i] if s < 0 else history[s][senders[e]]
                age = 0 if s < 0 else step - s
                c += weight[e] * (expm(A * age * PERIOD) @ msg if stale == "predict" else msg)
            g, const = ob.gamma[i], (ob.degree[i] + ob.pins[i]) * db[i]
            M = np.zeros((13, 13))
            M[:6, :6] = A - k[i] * np.eye(6)
            M[:6, 12] = g * const
            if stale == "hold":
                M[:6, 12] += g * c
            else:
                M[:6, 6:12], M[6:12, 6:12] = g * np.eye(6), A
            x0 = np.concatenate([mine[i], c if stale == "predict" else np.zeros(6), [1.0]])
            new[i] = (expm(M * PERIOD) @ x0)[:6]
        mine = new
        np.testing.assert_allclose(zeta, mine, rtol=0, atol=1e-12 * np.abs(mine).max())


def test_a_link_outside_the_graph_is_refused():
    ob = paper_like_observer()
    with pytest.raises(ValueError, match="not an edge"):
        NetworkedObserver(ob, PERIOD, np.array([0]), np.array([1]), np.zeros((5, 1), dtype=np.int64))


# --- partitions ---------------------------------------------------------------------------------
def reach_by_scipy(n, senders, receivers, up) -> set[int]:
    """The quadrotors the leader (node n) reaches, by scipy's breadth-first search (the independent answer)."""
    g = csr_array((np.ones(int(up.sum())), (np.asarray(senders)[up], np.asarray(receivers)[up])), shape=(n + 1, n + 1))
    return set(int(q) for q in breadth_first_order(g, n, directed=True, return_predecessors=False)) - {n}


@pytest.mark.parametrize(
    "senders, receivers, down",
    [
        ([3, 0, 1], [0, 1, 2], (0, 3)),  # a chain: the only link into it
        ([3, 2, 0, 1], [0, 0, 1, 2], (1, 0)),  # the paper's ring without 3 → 1: still reached
        ([3, 2, 0, 1], [0, 0, 1, 2], (0, 1)),  # the ring without 1 → 2: 2 and 3 cut off
    ],
)
def test_cut_off_intervals_name_who_the_leader_cannot_reach(senders, receivers, down):
    j, i = down
    events = [LinkEvent(8.0, j, i, up=False), LinkEvent(10.0, j, i, up=True)]
    found = cut_offs(3, senders, receivers, events, 20.0)
    up = np.array([(s, r) != (j, i) for s, r in zip(senders, receivers)])
    expected = sorted(set(range(3)) - reach_by_scipy(3, senders, receivers, up))
    if not expected:
        assert found == []
        return
    assert [(c.start, c.end, list(c.quads)) for c in found] == [(8.0, 10.0, expected)]
    assert cut_off_seconds(3, found) == [2.0 if q in expected else 0.0 for q in range(3)]
    assert "from 8 s to 10 s" in found[0].describe()


# --- a networked scenario end to end ----------------------------------------------------------
def load_outage(*overrides, data=None, tmp_path=None):
    from quadsim.scenario import load_scenario

    path = OUTAGE
    if data is not None:
        path = tmp_path / "s.yaml"
        path.write_text(yaml.safe_dump(data, sort_keys=False))
    return load_scenario(path, ["controller.policy=model", *overrides])


def test_the_outage_scenario_names_the_cut_off_quadrotors_and_recovers(tmp_path):
    from quadsim.assembly.network_build import cut_off_lines
    from quadsim.assembly.spec import run_spec
    from quadsim.output.metrics import compute_metrics
    from quadsim.run import fly

    scenario = load_outage("duration=13.5", "faults=[]")
    assert cut_off_lines(run_spec(scenario)) == ["network: quadrotors 1, 2, 3 cut off from the leader from 8 s to 10 s (2 s)"]
    fast, python = fly(scenario), fly(scenario, compiled=False)
    assert fast.loop == "compiled" and python.loop == "python"
    for key in python.log:
        assert np.array_equal(fast.log[key], python.log[key], equal_nan=True), key
    log = fast.log
    assert log["message_age"].shape == (log["t"].size, 3)
    assert log["message_links"].tolist() == [[0, 1], [1, 2], [2, 3]]
    k = int(np.searchsorted(log["t"], 13.0))  # 3 s after the link returns
    assert np.linalg.norm(log["observer_error"][k, :, :3], axis=1).max() < 0.01
    silent = (log["t"] > 8.05) & (log["t"] < 10.0)
    assert np.all(np.diff(log["message_age"][silent, 0]) > 0)  # the leader's link only ages
    metrics = compute_metrics(scenario, fast)
    assert metrics["network"]["cut_off_s"] == [2.0, 2.0, 2.0]


def test_a_network_event_on_a_link_the_graph_lacks_is_a_scenario_error(tmp_path):
    data = yaml.safe_load(OUTAGE.read_text())
    data["network"]["events"][0]["link"] = [3, 1]  # 1 does not hear 3 in the chain
    with pytest.raises(ScenarioError, match=r"network.events.1.link.*no link \[3, 1\]"):
        load_outage(data=data, tmp_path=tmp_path)
