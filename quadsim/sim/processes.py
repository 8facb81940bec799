"""Each vehicle's controller in its own process, in lockstep with the simulator, over the Zenoh bus.

:class:`ProcessTeam` is a team controller (:class:`quadsim.sim.controller.Controller`) whose
quadrotors' controllers run in N processes (:mod:`quadsim.sim.vehicle_runtime`), one per vehicle.
At each controller step ``k`` the simulator sends vehicle *i* its measurement and the messages its
links hold at ``k`` (:class:`MessageRelay`: the scenario's network model applied to what the
vehicles broadcast, the same schedule as the in-process run), waits for all N replies (commands,
signals, the next broadcast) and hands the commands to the plant.  The vehicles exchange their
observer states only through the simulator's relay, so the run is the in-process one with the same
network model, step for step.

A vehicle that dies, raises or does not answer within ``timeout`` seconds stops the run at that
step with ``stop_kind`` "controller_error" naming it (exit 3 from ``quadsim run``).  :meth:`ProcessTeam.close`
stops every process (asked, then killed); it runs at exit too, and each process also exits when
its standard input (a pipe from the simulator) closes, so none outlives the simulator.
"""

from __future__ import annotations

import atexit
import os
import pickle
import queue
import subprocess
import sys
import tempfile
import time
import uuid
from pathlib import Path

import numpy as np

from quadsim.controllers.network_observer import NetworkedObserver
from quadsim.controllers.vehicle import vehicle_links, vehicle_slice
from quadsim.sim import bus
from quadsim.sim.plugins import ControllerError

#: Seconds a vehicle has for its first answer (its process starts, imports and compiles) and for each later one.
START_TIMEOUT, STEP_TIMEOUT = 300.0, 30.0
#: One thread for the numerical libraries in each vehicle's process (N of them share the machine).
_CHILD_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


class MessageRelay:
    """The network model between the vehicles: what each link holds at each step, from the broadcasts.

    ``network`` is the team's :class:`~quadsim.controllers.network_observer.NetworkedObserver`; its
    plan's schedule (``source``, ``sender``, ``receiver``) is the run's message schedule.  The
    broadcasts of every step are kept (``history`` (S, N + 1, 6), the leader's state in column N).
    """

    def __init__(self, network: NetworkedObserver, n: int):
        plan = network.plan
        self.n, self.source, self.sender = n, plan.source, plan.sender
        self.links = [vehicle_links(network, i) for i in range(n)]
        self.history = np.full((plan.source.shape[0], n + 1, 6), np.nan)

    def broadcast(self, k: int, i: int, message: np.ndarray) -> None:
        """Vehicle ``i``'s (or the leader's, ``i == N``) broadcast for step ``k``."""
        self.history[k, i] = message

    def delivered(self, k: int, i: int) -> tuple[np.ndarray, np.ndarray]:
        """What vehicle ``i``'s links hold at step ``k``: the step each message was sent at (−1: none yet) and the messages."""
        e = self.links[i]
        sent = self.source[k, e]
        messages = np.zeros((e.size, 6))
        held = sent >= 0
        messages[held] = self.history[sent[held], self.sender[e][held]]
        return sent.copy(), messages


class ProcessTeam:
    """The team controller of N vehicle processes (module docstring).

    Parameters
    ----------
    team : the scenario's :class:`~quadsim.controllers.formation.FormationController` (split into vehicles)
    network : its networked observer (the run's network model)
    timeout : seconds a vehicle has for each answer after its first
    """

    def __init__(self, team, network: NetworkedObserver, timeout: float = STEP_TIMEOUT, name: str = "controller"):
        self.n, self.timeout, self.name = team.n, float(timeout), name
        self.slices = [vehicle_slice(team.config, team.observer, network, i) for i in range(self.n)]
        self.relay = MessageRelay(network, self.n)
        self.signals: dict[str, np.ndarray] = {}
        self.processes: list[subprocess.Popen] = []
        self._session = self._folder = None
        self._inbox: queue.Queue = queue.Queue()
        self._k = 0
        atexit.register(self.close)

    # --- the processes ------------------------------------------------------------------------
    def reset(self) -> None:
        """Start the N vehicle processes (a fresh set); the first step waits for their hello."""
        self.close()
        self._k = 0
        self._inbox = queue.Queue()
        self.relay.history.fill(np.nan)
        run, port = uuid.uuid4().hex[:12], bus.free_port()
        self._run = run
        self._session = bus.open_session(listen=[bus.endpoint(port)])
        self._subscribers = [
            self._session.declare_subscriber(bus.reply_key(run, i), lambda s: self._inbox.put(bus.payload_bytes(s))) for i in range(self.n)
        ]
        self._publishers = [self._session.declare_publisher(bus.step_key(run, i)) for i in range(self.n)]
        self._folder = tempfile.TemporaryDirectory(prefix="quadsim-vehicles-")
        env = {**os.environ, **_CHILD_ENV}
        self._started = time.monotonic()
        for i, setup in enumerate(self.slices):
            path = Path(self._folder.name) / f"vehicle{i + 1}.pkl"
            path.write_bytes(pickle.dumps(setup, protocol=pickle.HIGHEST_PROTOCOL))
            cmd = [sys.executable, "-m", "quadsim.sim.vehicle_runtime", str(path), bus.endpoint(port), run, str(i)]
            self.processes.append(subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, env=env))

    @property
    def pids(self) -> list[int]:
        """The vehicles' process ids, vehicle 1 first."""
        return [p.pid for p in self.processes]

    def close(self) -> None:
        """Stop every vehicle process (asked to stop, then killed) and close the bus; safe to call twice."""
        if self._session is not None:
            for pub in self._publishers:
                pub.put(bus.encode({"stop": True}))
        for p in self.processes:
            if p.stdin is not None and not p.stdin.closed:
                try:
                    p.stdin.close()  # the process exits when its standard input closes
                except OSError:
                    pass
        deadline = time.monotonic() + 2.0
        for p in self.processes:
            try:
                p.wait(max(deadline - time.monotonic(), 0.01))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        self.processes = []
        if self._session is not None:
            self._session.close()
            self._session = None
        if self._folder is not None:
            self._folder.cleanup()
            self._folder = None

    # --- a step -------------------------------------------------------------------------------
    def step(self, t: float, meas, leader_state: np.ndarray) -> np.ndarray:
        """Rotor commands (N, 4): each vehicle's step over its messages, in lockstep."""
        k, n = self._k, self.n
        if k == 0:
            for hello in self._collect(-1, START_TIMEOUT, t).values():
                self.relay.broadcast(0, hello["i"], hello["broadcast"])
            up = time.monotonic() - self._started
            print(
                f"vehicles: {n} controller processes up in {up:.1f} s (pids {', '.join(map(str, self.pids))})", file=sys.stderr, flush=True
            )
        self.relay.broadcast(k, n, np.asarray(leader_state, dtype=float))
        fields = {f: np.asarray(getattr(meas, f), dtype=float) for f in ("p", "v", "euler", "euler_rate")}
        body = getattr(meas, "body_rate", None)
        fields["body_rate"] = np.full((n, 3), np.nan) if body is None else np.asarray(body, dtype=float)
        for i in range(n):
            sent, messages = self.relay.delivered(k, i)
            step = {"k": k, "t": float(t), "meas": {f: a[i] for f, a in fields.items()}, "sent": sent, "messages": messages}
            self._publishers[i].put(bus.encode(step))
        replies = self._collect(k, START_TIMEOUT if k == 0 else self.timeout, t)
        commands = np.empty((n, 4))
        for i in range(n):
            r = replies[i]
            commands[i] = r["commands"]
            if k + 1 < self.relay.history.shape[0]:
                self.relay.broadcast(k + 1, i, r["broadcast"])
        self.signals = {name: np.concatenate([replies[i]["signals"][name] for i in range(n)]) for name in replies[0]["signals"]}
        self._k = k + 1
        return commands

    def _collect(self, k: int, timeout: float, t: float) -> dict[int, dict]:
        """Every vehicle's reply for step ``k`` (−1: its hello), or a :class:`ControllerError` naming the first one lost."""
        replies: dict[int, dict] = {}
        deadline = time.monotonic() + timeout
        while len(replies) < self.n:
            try:
                reply = bus.decode(self._inbox.get(timeout=0.05))
            except queue.Empty:
                for i, p in enumerate(self.processes):
                    if i not in replies and p.poll() is not None:
                        self._lost(i, f"its controller process (pid {p.pid}) exited with code {p.returncode} at step {k}", t)
                if time.monotonic() > deadline:
                    i = min(set(range(self.n)) - set(replies))
                    self._lost(i, f"its controller process gave no answer for step {k} within {timeout:g} s", t)
                continue
            if reply.get("k") != k:
                continue  # a repeated hello
            if "error" in reply:
                self._lost(reply["i"], f"its controller raised at step {k}:\n{reply['error']}", t)
            replies[reply["i"]] = reply
        return replies

    def _lost(self, i: int, why: str, t: float):
        raise ControllerError(self.name, f"vehicle {i + 1} lost at t = {t:.3f} s: {why}", quad=i)
