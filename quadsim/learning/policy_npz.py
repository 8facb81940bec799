"""``policy.npz``: the learned policies as arrays, and reading them back."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from quadsim.assembly.policy_set import InputMap, PolicySet
from quadsim.controllers.bases import PolynomialBasis
from quadsim.controllers.policy import PolynomialPolicy
from quadsim.controllers.tracking import error_coordinates
from quadsim.errors import ScenarioError
from quadsim.learning.actuated import learning_map
from quadsim.scenario import Scenario


def coordinate_map(coordinates: str) -> np.ndarray | None:
    """``T`` of the learning coordinates: tracking error (6×12) or None (the full X)."""
    return error_coordinates() if coordinates == "error" else None


def load_policy_file(path: Path) -> PolicySet:
    """The policies (and, when present, the healthy input map) stored in a ``policy.npz``."""
    with np.load(path, allow_pickle=False) as z:
        meta = json.loads(str(z["meta"]))
        pos = PolynomialPolicy(
            PolynomialBasis.from_description(meta["position_actor_basis"]),
            z["position_actor_weights"],
            learning_map(
                meta["position_coordinates"],
                12,
                False,
                bool(meta.get("position_reference_rate", False)),
                integral=bool(meta.get("position_integral", False)),
            ),
        )
        att = PolynomialPolicy(
            PolynomialBasis.from_description(meta["attitude_actor_basis"]),
            z["attitude_actor_weights"],
            learning_map(
                meta["attitude_coordinates"],
                12,
                meta.get("actuator_time_constant", 0.0) > 0,
                bool(meta.get("attitude_reference_rate", False)),
                bool(meta.get("attitude_velocity", False)),
            ),
        )
        input_map = InputMap.from_arrays(z) if "input_map_B" in z.files else None
        return PolicySet(
            position=pos,
            attitude=att,
            hover_command=z["hover_command"].copy(),
            source=f"learned:{path}",
            input_map=input_map,
            actuator_time_constant=float(meta.get("actuator_time_constant", 0.0)),
            attitude_velocity=bool(meta.get("attitude_velocity", False)),
            position_integral=bool(meta.get("position_integral", False)),
        )


def load_policy(path: str | Path, scenario: Scenario) -> PolicySet:
    """A ``policy.npz`` written by ``quadsim learn``, checked against the scenario's team size."""
    path = Path(path)
    try:
        policies = load_policy_file(path)
    except (OSError, KeyError, ValueError) as exc:
        raise ScenarioError(scenario.name, "controller.policy_path", f"cannot read policy file {path}: {exc}") from None
    if policies.position.n_quads != scenario.n_quads:
        raise ScenarioError(
            scenario.name, "controller.policy_path", f"{path} holds {policies.position.n_quads} quadrotors, the scenario {scenario.n_quads}"
        )
    return policies
