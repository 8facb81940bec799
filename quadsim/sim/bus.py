"""The message bus between the simulator and the vehicles' controller processes: Zenoh on the loopback interface.

Every session is a Zenoh peer with multicast scouting (and gossip) off and explicit
``tcp/127.0.0.1`` endpoints only: the simulator listens on one port, each vehicle connects to it,
and nothing leaves the loopback interface; no router runs.  Keys are
``quadsim/<run>/v<i>/step`` (simulator → vehicle *i*) and ``quadsim/<run>/v<i>/reply`` (vehicle *i* →
simulator).  A message is a pickled dict of numbers and NumPy arrays (both ends are this package,
on one machine): floats cross the bus bit for bit.
"""

from __future__ import annotations

import json
import pickle
import socket
from typing import Any

#: Why a run with processes cannot start where the package is missing.
MISSING = "quadsim run --processes needs the Zenoh bus: pip install 'quadsim[network]' (the package eclipse-zenoh)"


def zenoh_module():
    """The ``zenoh`` module, or an ImportError that says how to install it."""
    try:
        import zenoh
    except ImportError as exc:
        raise ImportError(MISSING) from exc
    return zenoh


def free_port() -> int:
    """A TCP port free on 127.0.0.1 now (the OS picks it)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def endpoint(port: int) -> str:
    """The Zenoh endpoint of a loopback port."""
    return f"tcp/127.0.0.1:{port}"


def session_config(listen: list[str] | None = None, connect: list[str] | None = None) -> dict[str, Any]:
    """A peer's configuration: no scouting, only the given loopback endpoints."""
    for ep in (listen or []) + (connect or []):
        if not ep.startswith("tcp/127.0.0.1:"):
            raise ValueError(f"the bus stays on the loopback interface: endpoint {ep!r} is not tcp/127.0.0.1:PORT")
    return {
        "mode": "peer",
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "listen": {"endpoints": list(listen or [])},
        "connect": {"endpoints": list(connect or [])},
    }


def open_session(listen: list[str] | None = None, connect: list[str] | None = None):
    """A Zenoh session with :func:`session_config`."""
    zenoh = zenoh_module()
    config = zenoh.Config()
    for key, value in _flat(session_config(listen, connect)):
        config.insert_json5(key, json.dumps(value))
    return zenoh.open(config)


def _flat(tree: dict[str, Any], prefix: str = ""):
    for key, value in tree.items():
        if isinstance(value, dict):
            yield from _flat(value, f"{prefix}{key}/")
        else:
            yield f"{prefix}{key}", value


def step_key(run: str, i: int) -> str:
    return f"quadsim/{run}/v{i}/step"


def reply_key(run: str, i: int) -> str:
    return f"quadsim/{run}/v{i}/reply"


def encode(message: dict[str, Any]) -> bytes:
    return pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL)


def decode(payload: bytes) -> dict[str, Any]:
    return pickle.loads(payload)


def payload_bytes(sample) -> bytes:
    """The bytes of a received Zenoh sample."""
    return sample.payload.to_bytes()
