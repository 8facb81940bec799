"""A sweep's learned policies: resolved in the driver, once per learning configuration
(:func:`quadsim.learning.key.learning_key`, through the cache), before any point is
dispatched, and handed to the workers; no worker learns.
"""

from __future__ import annotations

from quadsim.assembly.policy_set import PolicySet
from quadsim.experiments.points import Point
from quadsim.learning.cache import CacheSettings
from quadsim.learning.key import learning_key
from quadsim.run import resolve_policies
from quadsim.scenario import Scenario


def _learned(scenario: Scenario) -> bool:
    c = scenario.controller
    return not (c.name == "model_based" or c.policy == "model")


def policy_groups(
    points: list[Point], progress: bool = False, cache: CacheSettings | None = None
) -> tuple[dict[str, PolicySet], dict[int, str | None]]:
    """Resolve the learned policies once per learning configuration, in the driver.

    Returns
    -------
    (groups, by_point)
        ``groups``: learning key (with the policy file, if any) → PolicySet; ``by_point``:
        point index → its group, or None for the model's policies (cheap: each worker
        computes them).
    """
    groups: dict[str, PolicySet] = {}
    by_point: dict[int, str | None] = {}
    for p in points:
        if not _learned(p.scenario):
            by_point[p.index] = None
            continue
        group = f"{learning_key(p.scenario)}:{p.scenario.controller.policy_path or ''}"
        if group not in groups:
            groups[group] = resolve_policies(p.scenario, progress=progress, cache=cache)
        by_point[p.index] = group
    return groups, by_point
