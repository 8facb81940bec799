"""One vehicle's flight computer: its slice of the team controller, stepped by the simulator's messages.

:class:`VehicleRuntime` holds quadrotor *i*'s controller (:func:`quadsim.controllers.vehicle.vehicle_slice`)
and answers one step message at a time: the step's index and time, the vehicle's own measurement
and the messages its links hold (each sender's leader estimate and the step it was sent at), and
replies with its rotor commands, its signals for the log and its own broadcast for the next step,
``ŝ_i = ς_i − δ̄_i``.  Nothing else of the team reaches it.

Run as a module (``python -m quadsim.sim.vehicle_runtime SETUP ENDPOINT RUN INDEX``) it is the
vehicle's own process: it reads its setup (a pickle the simulator wrote), connects to the
simulator's Zenoh endpoint, says hello with its first broadcast and answers step messages until
the simulator says stop.  It exits as soon as its standard input closes, so that it never outlives
the simulator, however that ends.
"""

from __future__ import annotations

import os
import pickle
import queue
import signal
import sys
import threading
import traceback
from typing import Any, NamedTuple

import numpy as np

from quadsim.controllers.formation import FormationController
from quadsim.controllers.vehicle import VehicleObserver
from quadsim.sim import bus

#: The measurement fields a vehicle receives, each (3,) of its own.
MEASUREMENT_FIELDS = ("p", "v", "euler", "euler_rate", "body_rate")


class VehicleMeasurement(NamedTuple):
    """One vehicle's measurement as the team controller reads it, each (1, 3)."""

    p: np.ndarray
    v: np.ndarray
    euler: np.ndarray
    euler_rate: np.ndarray
    body_rate: np.ndarray


class VehicleRuntime:
    """Quadrotor ``index``'s controller over its messages (module docstring)."""

    def __init__(self, index: int, config, observer, network: VehicleObserver):
        self.index, self.network = index, network
        self.controller = FormationController(config, observer, network=network)
        self.delta_bar = np.array(observer.delta_bar[0], dtype=float)

    def hello(self) -> dict[str, Any]:
        """Reset, and the first broadcast ``ŝ_i(0)``."""
        self.controller.reset()
        return {"i": self.index, "k": -1, "broadcast": self.broadcast()}

    def broadcast(self) -> np.ndarray:
        """``ŝ_i = ς_i − δ̄_i`` (6,), the vehicle's message for its next step."""
        return np.asarray(self.controller.zeta, dtype=float)[0] - self.delta_bar

    def handle(self, message: dict[str, Any]) -> dict[str, Any]:
        """One step: the reply to a step message (its commands, signals and next broadcast)."""
        k = int(message["k"])
        self.network.receive(k, message["sent"], message["messages"])
        meas = VehicleMeasurement(*(np.array(message["meas"][f], dtype=float).reshape(1, 3) for f in MEASUREMENT_FIELDS))
        commands = self.controller.step(float(message["t"]), meas, np.zeros(6))
        signals = {name: np.array(value) for name, value in self.controller.signals.items()}
        return {"i": self.index, "k": k, "commands": np.array(commands, dtype=float)[0], "signals": signals, "broadcast": self.broadcast()}


def _watch_stdin() -> None:
    """End the process when standard input closes (the simulator is gone or done), whatever its threads do."""
    try:
        sys.stdin.buffer.read()
    finally:
        os.kill(os.getpid(), signal.SIGTERM)


def serve(setup_path: str, listen_to: str, run: str, index: int) -> None:
    """The vehicle's process: connect, say hello, answer steps until told to stop."""
    threading.Thread(target=_watch_stdin, daemon=True).start()
    with open(setup_path, "rb") as fh:
        config, observer, network = pickle.load(fh)
    runtime = VehicleRuntime(index, config, observer, network)
    inbox: queue.Queue = queue.Queue()
    session = bus.open_session(connect=[listen_to])
    session.declare_subscriber(bus.step_key(run, index), lambda sample: inbox.put(bus.payload_bytes(sample)))
    reply = session.declare_publisher(bus.reply_key(run, index))
    hello = bus.encode(runtime.hello())
    while True:  # hello until the simulator's first step comes (it may not hear us yet)
        reply.put(hello)
        try:
            payload = inbox.get(timeout=0.2)
            break
        except queue.Empty:
            continue
    while True:
        message = bus.decode(payload)
        if message.get("stop"):
            break
        try:
            answer = runtime.handle(message)
        except Exception:  # noqa: BLE001 - the simulator stops the run and says why
            answer = {"i": index, "k": message.get("k"), "error": traceback.format_exc()}
        reply.put(bus.encode(answer))
        payload = inbox.get()
    session.close()


if __name__ == "__main__":
    serve(sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4]))
