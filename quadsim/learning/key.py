"""The learning key: a hash of everything the learned policies depend on, code included.

:func:`learning_key` covers the scenario fields learning reads, the bytes of every
model file the team is composed from (the airframe and the arena) and the source of
every module learning runs (:func:`learning_sources`).  A cached policy is found by
this key, so editing any of these gives a new one.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable
from pathlib import Path

from quadsim import resources
from quadsim.scenario import Scenario

#: Packages whose code learning runs: data collection, the plants it flies and how they are built, the learner.
LEARNING_PACKAGES = ("quadsim.learning", "quadsim.assembly", "quadsim.sim", "quadsim.controllers")


def learning_sources() -> list[Path]:
    """Every Python source file of :data:`LEARNING_PACKAGES`, sorted."""
    import importlib

    files: set[Path] = set()
    for name in LEARNING_PACKAGES:
        for folder in importlib.import_module(name).__path__:
            files.update(Path(folder).rglob("*.py"))
    return sorted(files)


def model_files(scenario: Scenario) -> list[Path]:
    """The model files a team is composed from: the airframe and the arena."""
    return [scenario.airframe_path, resources.arena_path()]


def digest(files: list[Path], read: Callable[[Path], bytes] = Path.read_bytes) -> str:
    """SHA-256 over the files' names (relative to their package) and contents."""
    h = hashlib.sha256()
    for f in files:
        h.update(f.name.encode())
        h.update(hashlib.sha256(read(f)).digest())
    return h.hexdigest()


def learning_key(scenario: Scenario, read: Callable[[Path], bytes] = Path.read_bytes) -> str:
    """Hash of every field, model file and source file the learned policies depend on.

    ``read`` reads a file's bytes (a test passes one that changes a file's content
    without touching the disk).
    """
    s = scenario.resolved()
    relevant = {
        "seed": s["seed"],
        "plant": s["plant"],
        "physics": s["physics"],
        "rates": s["rates"],
        "learning": s["learning"],
        "initial_positions": s["team"]["initial_positions"],
        "position": s["controller"]["position"],
        "attitude": s["controller"]["attitude"],
        "attitude_reference": s["controller"]["attitude_reference"],
        "yaw_reference": s["controller"]["yaw_reference"],
        "models": digest(model_files(scenario), read),
        "sources": digest(learning_sources(), read),
    }
    return hashlib.sha256(json.dumps(relevant, sort_keys=True).encode()).hexdigest()[:16]
