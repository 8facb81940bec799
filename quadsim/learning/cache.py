"""The policy cache: learned policies keyed by everything they depend on, code included.

The key hashes the scenario fields learning reads, the bytes of every model file the
team is composed from (the airframe and the arena), and the source of every module
that learning runs: the data collection (``quadsim.learning``), the simulation it flies
(``quadsim.sim``, built by ``quadsim.assembly``) and the model-free side (``quadsim.controllers``).  Editing any of
them gives a new key, so a stale policy is never reused.  The folder is
``--cache-dir``, else ``$QUADSIM_CACHE_DIR``, else the user cache folder
(``$XDG_CACHE_HOME/quadsim/policies``, by default ``~/.cache/quadsim/policies``).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from quadsim.assembly.policy_set import PolicySet
from quadsim.atomic import write_json, write_npz
from quadsim.learning.key import learning_key
from quadsim.learning.learn import learn
from quadsim.learning.policy_npz import load_policy, load_policy_file
from quadsim.learning.verification import LearningFailure
from quadsim.scenario import Scenario

ENV_VAR = "QUADSIM_CACHE_DIR"


def cache_dir(override: str | Path | None = None) -> Path:
    """The policy cache folder: ``override``, else ``$QUADSIM_CACHE_DIR``, else the user cache folder."""
    if override is not None:
        return Path(override)
    if os.environ.get(ENV_VAR):
        return Path(os.environ[ENV_VAR])
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "quadsim" / "policies"


class CacheSettings:
    """Where learned policies are cached, and whether the cache is used at all.

    ``use=False`` (``--no-cache``) learns afresh and neither reads nor writes the cache.
    """

    def __init__(self, directory: str | Path | None = None, use: bool = True):
        self.directory = cache_dir(directory)
        self.use = bool(use)

    def paths(self, scenario: Scenario) -> tuple[Path, Path]:
        key = learning_key(scenario)
        return self.directory / f"{key}.npz", self.directory / f"{key}.json"


def learn_and_write(scenario: Scenario, out_dir: Path, progress: bool = False, cache: CacheSettings | None = None) -> dict[str, Any]:
    """``quadsim learn``: learn, write ``policy.npz`` and ``learning_report.json`` (and the cache entry)."""
    cache = cache or CacheSettings()
    out_dir = Path(out_dir)
    try:
        policies, report, arrays = learn(scenario, progress=progress)
    except LearningFailure as failure:  # the report says what failed; no policy, nothing cached
        (out_dir / "policy.npz").unlink(missing_ok=True)
        write_json(out_dir / "learning_report.json", failure.report)
        raise
    write_npz(out_dir / "policy.npz", arrays)
    write_json(out_dir / "learning_report.json", report)
    if cache.use:
        _store_cache(cache, scenario, arrays, report)
    return report


def _store_cache(cache: CacheSettings, scenario: Scenario, arrays, report) -> None:
    npz, rep = cache.paths(scenario)
    write_npz(npz, arrays)
    write_json(rep, report)


def learned_policies(scenario: Scenario, progress: bool = False, cache: CacheSettings | None = None) -> PolicySet:
    """The scenario's learned policies: from ``controller.policy_path``, the cache, or learned now."""
    cache = cache or CacheSettings()
    if scenario.controller.policy_path:
        return load_policy(Path(scenario.controller.policy_path), scenario)
    if not cache.use:
        return learn(scenario, progress=progress)[0]
    npz, _ = cache.paths(scenario)
    if npz.is_file():
        try:
            return load_policy_file(npz)
        except (OSError, KeyError, ValueError):
            npz.unlink(missing_ok=True)  # a damaged cache entry is relearned
    policies, report, arrays = learn(scenario, progress=progress)
    _store_cache(cache, scenario, arrays, report)
    return policies
