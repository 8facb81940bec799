"""Scenarios: the schema, defaults and ``--set`` overrides, cross-field checks, loading."""

from quadsim.errors import ScenarioError
from quadsim.scenario.load import find_scenario, load_scenario, parse_scenario
from quadsim.scenario.schema import ControllerName, LearnPhase, PlantName, Scenario

__all__ = [
    "ControllerName",
    "LearnPhase",
    "PlantName",
    "Scenario",
    "ScenarioError",
    "find_scenario",
    "load_scenario",
    "parse_scenario",
]
