"""The Python API, for notebooks and scripts: load a scenario, fly it, get the log, metrics and figures.

>>> import quadsim.api as qs
>>> scenario = qs.load("paper_triangle", set=["controller.name=realloc"])   # a file, a shipped name, or a dict
>>> run = qs.run(scenario)                                                     # nothing is written
>>> run.metrics["rms_error_post_fault_m"]
>>> run.formation_error()                                                      # (T, N) array
>>> run.write("runs/mine")                                                     # the same folder as `quadsim run`

A controller of your own (docs/controllers.md) is named in the scenario
(``controller.name: "package.module:ClassName"``), or given to :func:`run` as a class.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from quadsim.scenario import Scenario, load_scenario, parse_scenario
from quadsim.scenario.overrides import apply_overrides, merge_defaults
from quadsim.sim.loop import RunResult

__all__ = ["Run", "load", "run", "compare", "envelope", "validate"]


def load(source: str | Path | dict | Scenario, set: list[str] | None = None) -> Scenario:  # noqa: A002 - as on the command line
    """A validated scenario from a file path, a shipped scenario's name, or a dict.

    ``set`` takes the command line's ``key.path=value`` overrides.  Errors are
    :class:`~quadsim.scenario.ScenarioError` naming the field.
    """
    if isinstance(source, Scenario):
        if not set:
            return source
        source = source.resolved()
    if isinstance(source, dict):
        data = merge_defaults(Scenario, copy.deepcopy(source))
        if set:
            data = apply_overrides(data, list(set), "<dict>")
        return parse_scenario(data, str(source.get("name", "<dict>")))
    return load_scenario(source, list(set or []))


@dataclass
class Run:
    """A finished flight: its scenario, log (the arrays of docs/outputs.md) and metrics."""

    scenario: Scenario
    result: RunResult
    metrics: dict[str, Any]
    _figures: list[Path] = field(default_factory=list)

    @property
    def log(self) -> dict[str, np.ndarray]:
        return self.result.log

    @property
    def diverged(self) -> bool:
        """Whether the run stopped early, for any reason (:attr:`stop_kind`)."""
        return self.result.diverged

    @property
    def stop_kind(self) -> str | None:
        """How the run stopped early: "diverged", "crashed", "flipped", "lost" or "controller_error"; None if it flew to the end."""
        return self.result.stop_kind

    def formation_error(self) -> np.ndarray:
        """``‖p_i − p_0 − δ_i‖`` over time, ``(T, N)``, against the true reference."""
        from quadsim.output.metrics import formation_error

        return formation_error(self.log)

    def write(self, out_dir: str | Path, figures: bool = True) -> Path:
        """Write the run folder (scenario.yaml, team.xml, log.npz, metrics.json, figures/), as ``quadsim run``."""
        from quadsim.run import write_outputs

        out = Path(out_dir)
        write_outputs(self.scenario, self.result, out, figures=figures)
        return out

    def figures(self, out_dir: str | Path) -> list[Path]:
        """Only the figures, into ``out_dir``."""
        from quadsim.output.figures import write_run_figures

        return write_run_figures(self.log, Path(out_dir), [f.time for f in self.scenario.faults], self.scenario.controller.name)


def run(scenario: Scenario | str | Path | dict, controller: type | None = None, progress: bool = False, cache=None) -> Run:
    """Fly a scenario; nothing is written unless you call :meth:`Run.write`.

    Parameters
    ----------
    scenario : a :class:`Scenario`, or anything :func:`load` takes
    controller : a plug-in controller class to fly instead of the scenario's (built from its
        :class:`~quadsim.sim.plugins.ControllerContext`, ``controller.params`` included)
    progress : show a progress bar
    cache : :class:`~quadsim.learning.cache.CacheSettings` for learned policies
    """
    from quadsim.output.metrics import compute_metrics
    from quadsim.run import fly

    s = scenario if isinstance(scenario, Scenario) else load(scenario)
    if controller is None:
        result = fly(s, progress=progress, cache=cache)
    else:
        result = _fly_with(s, controller, progress)
    return Run(s, result, compute_metrics(s, result))


def _fly_with(s: Scenario, controller_class: type, progress: bool) -> RunResult:
    from quadsim.assembly.plugin_context import context_of
    from quadsim.assembly.spec import run_spec
    from quadsim.run import fly

    name = f"{controller_class.__module__}:{controller_class.__qualname__}"
    return fly(s, progress=progress, controller=controller_class(context_of(run_spec(s))), controller_name=name)


def compare(scenario, controllers: list[str], plants: list[str], out_dir: str | Path, **kwargs) -> dict[str, Any]:
    """:func:`quadsim.experiments.compare.compare` on anything :func:`load` takes."""
    from quadsim.experiments.compare import compare as _compare

    return _compare(load(scenario), controllers, plants, Path(out_dir), **kwargs)


def envelope(scenario, controllers: list[str], plants: list[str], **kwargs) -> dict[str, Any]:
    """:func:`quadsim.experiments.envelope.envelope` on anything :func:`load` takes."""
    from quadsim.experiments.envelope import envelope as _envelope

    return _envelope(load(scenario), controllers, plants, **kwargs)


def validate(scenario, out_dir: str | Path, **kwargs) -> dict[str, Any]:
    """:func:`quadsim.experiments.validate.validate` on anything :func:`load` takes."""
    from quadsim.experiments.validate import validate as _validate

    return _validate(load(scenario), Path(out_dir), **kwargs)
