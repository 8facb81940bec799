"""Several controllers on several plants under the same faults: one scenario, many runs.

``compare`` flies every (plant, controller) pair of a scenario, writes each run's
directory under ``DIR/runs/<plant>_<controller>/`` (the name made safe by
:func:`quadsim.experiments.common.run_name`: ``mujoco_mypkg.cascade-Cascade`` for the
plug-in ``mypkg.cascade:Cascade``) and a comparison of them all: ``comparison.json``,
``comparison.md`` and ``figures/`` (:mod:`quadsim.experiments.compare_report`,
:mod:`quadsim.experiments.compare_figures`).  Each controller may get its own params
(``--params NAME.key=value``).  A controller whose learning or flight fails is a row marked
with the reason; the others fly.  The run directories, figures and report are written into
a staging folder ``DIR/.compare-<id>/`` and moved into ``DIR`` once all are written: a
compare that stops on an error leaves nothing of its own behind.

JSON has no infinity.  In ``comparison.json`` (and ``envelope.json``) an infinite value
is written as the string ``"inf"`` (a stopped run's worst RMS; the improvement over a
stopped ``nominal``); ``null`` means undefined (no post-fault window, both runs stopped,
or the run did not fly).  Non-finite values inside a run's metrics follow ``metrics.json``
(``null``).
"""

from __future__ import annotations

import os
import shutil
import uuid
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any

from quadsim.assembly.policy_set import PolicySet
from quadsim.atomic import write_json, write_text
from quadsim.experiments.common import (
    INF_NOTE,
    check_names,
    check_params,
    check_workers,
    failure_text,
    first_fault_time,
    json_ready,
    plant_policies,
    run_name,
    stop_word,
    threshold_of,
    variant,
)
from quadsim.experiments.compare_figures import plant_figures
from quadsim.experiments.compare_report import comparison_markdown, comparison_table, improvement, verdict_lines, verdicts
from quadsim.experiments.engine import fly_runs, run_point
from quadsim.output.metrics import chattering, control_effort
from quadsim.run import fly, write_outputs
from quadsim.scenario import Scenario

if TYPE_CHECKING:
    from quadsim.learning.cache import CacheSettings

__all__ = ["compare", "comparison_markdown", "comparison_table", "fly_run", "improvement", "verdict_lines", "verdicts"]

#: fault-tolerant controllers: the ones a verdict is about
COMPENSATED = ("ftc", "ftc_practical", "realloc", "ftc_realloc")

# --- flying ------------------------------------------------------------------------------


def _not_flown(scenario: Scenario, error: str) -> dict[str, Any]:
    """The report entry of a run that did not fly (its learning or its flight failed)."""
    return {"controller": scenario.controller.name, "plant": scenario.plant, "run_dir": None, "metrics": None, "error": error}


def fly_run(
    variant_scenario: Scenario, policies: PolicySet | None, out_dir: str | Path, stage: str | Path | None = None
) -> tuple[dict[str, Any], dict | None]:
    """Fly one variant and write its run directory; return its report entry and its log.

    The point function of :func:`compare` on the sweep engine: it runs where the run flies
    (a worker), so ``out_dir`` must be reachable from there.  The directory is written under
    ``stage`` (default ``out_dir``) at ``runs/<run_name>``; the entry's ``run_dir`` is that
    path relative to either.  An exception of the flight or of writing it is the entry's
    ``error`` (no log; nothing of it left in ``stage``): the other runs fly on.
    """
    root = Path(out_dir if stage is None else stage)
    rel = Path("runs") / run_name(variant_scenario.plant, variant_scenario.controller.name)
    try:
        result = fly(variant_scenario, policies=policies)
        metrics = write_outputs(variant_scenario, result, root / rel)
    except Exception as exc:  # noqa: BLE001 - one run's failure is its row, not the compare's end
        if stage is not None:  # what the run wrote of its own folder goes (an older run in out_dir stays)
            shutil.rmtree(root / rel, ignore_errors=True)
        return _not_flown(variant_scenario, f"the flight failed: {failure_text(exc)}"), None
    t_s = first_fault_time(variant_scenario)
    entry = {
        "controller": variant_scenario.controller.name,
        "plant": variant_scenario.plant,
        "run_dir": str(rel),
        "metrics": metrics,
        "control_effort": control_effort(result.log),
        "chattering": chattering(result.log, since=0.0 if t_s is None else t_s),
    }
    return entry, result.log


def _move_into_place(stage: Path, out_dir: Path, rel: str) -> None:
    """Replace ``out_dir/rel`` by ``stage/rel``, a file or a run directory (an older one of the same name goes)."""
    final, staged = out_dir / rel, stage / rel
    final.parent.mkdir(parents=True, exist_ok=True)
    if staged.is_file():
        os.replace(staged, final)  # atomic over an older file
        return
    old = None
    if final.exists():
        old = final.with_name(f".{final.name}.old-{uuid.uuid4().hex[:8]}")
        os.replace(final, old)
    os.replace(staged, final)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


# --- the command -------------------------------------------------------------------------------


def compare(
    scenario: Scenario,
    controllers: list[str],
    plants: list[str],
    out_dir: Path,
    progress: bool = False,
    cache: CacheSettings | None = None,
    threshold: float | None = None,
    workers: int | None = 0,
    scheduler: str | None = None,
    params: dict[str, dict[str, Any]] | None = None,
) -> dict[str, Any]:
    """Fly every controller on every plant; write run directories, ``comparison.json/.md`` and figures.

    The runs fly on the sweep engine (:func:`quadsim.experiments.engine.dispatch`), each
    writing its own run directory; the policies are resolved here, once per plant.  The
    numbers do not depend on ``workers``.  A learning that fails on a plant (a
    :class:`~quadsim.learning.flights.LearningError`) and a flight that raises are rows
    marked with the reason (``error``); the other runs fly.

    Parameters
    ----------
    scenario : the experiment; its ``plant`` and ``controller.name`` are replaced per run
    controllers : names among ftc, ftc_practical, nominal, model_based, realloc, ftc_realloc, or
        plug-ins (repeats ignored)
    plants : names among mujoco, paper (repeats ignored)
    out_dir : DIR; runs go to ``DIR/runs/<plant>_<controller>/`` (:func:`~quadsim.experiments.common.run_name`)
    progress : show progress bars
    cache : where learned policies are cached (default: :class:`~quadsim.learning.cache.CacheSettings`)
    threshold : a run holds the formation at or below this worst post-fault RMS [m]; None: the
        scenario's ``validation.max_rms_m``, else 0.2 m (:func:`~quadsim.experiments.common.threshold_of`)
    workers : worker processes of an embedded Dask cluster (one thread each); None: one per
        core; 0: in this process, no Dask
    scheduler : address of a running ``dask scheduler`` (``tcp://host:8786``) instead; its
        workers write the run directories, so they must see ``out_dir``
    params : per controller name, the ``controller.params`` it flies with (plug-ins only;
        merged over the scenario's own params for the scenario's own controller)

    Returns
    -------
    dict
        The report written to ``DIR/comparison.json``: ``scenario``, ``fault_time_s``,
        ``threshold_m``, ``runs`` (per run: ``controller``, ``plant``, ``run_dir``,
        ``metrics`` as in its ``metrics.json``, per-quadrotor ``control_effort`` and
        ``chattering``; ``run_dir`` and ``metrics`` null and ``error`` set for a run that did
        not fly), ``verdicts`` (per run: ``holds_formation``, ``worst_rms_m``, ``stop_kind``,
        ``improvement_over_nominal`` where nominal flew the plant, ``error``), ``figures``.
        In memory infinities are ``float('inf')``; in the JSON ``"inf"``.

    Raises
    ------
    ScenarioError
        For an unknown controller or plant, params for a built-in or an unknown controller,
        a bad threshold or a negative ``workers``, before anything is written; for an
        unreachable scheduler.
    """
    controllers, plants = check_names(scenario, controllers, plants)
    params = check_params(scenario, controllers, params)
    threshold = threshold_of(scenario, threshold)
    check_workers(scenario, workers)
    out_dir = Path(out_dir)
    t_s = first_fault_time(scenario)
    variants = {(p, c): variant(scenario, p, c, params=params.get(c)) for p in plants for c in controllers}
    created = not out_dir.exists()
    stage = out_dir / f".compare-{uuid.uuid4().hex[:8]}"
    try:
        report = _fly_and_report(
            scenario, controllers, plants, variants, out_dir, stage, t_s, threshold, progress, cache, workers, scheduler
        )
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        if created and out_dir.is_dir() and not any(out_dir.iterdir()):
            out_dir.rmdir()
        raise
    shutil.rmtree(stage, ignore_errors=True)
    return report


def _fly_and_report(
    scenario, controllers, plants, variants, out_dir, stage, t_s, threshold, progress, cache, workers, scheduler
) -> dict[str, Any]:
    """Learn per plant, fly every run into ``stage``, write the figures and the report there, then
    move it all into ``out_dir``."""
    points, policies, entries = [], [], {}
    for plant in plants:
        by_controller, failed = plant_policies(scenario, plant, controllers, progress, cache)
        for controller in controllers:
            s = variants[(plant, controller)]
            if controller in failed:
                entries[(plant, controller)] = (_not_flown(s, f"learning failed on the {plant} plant: {failed[controller]}"), None)
                continue
            points.append(run_point(len(points), s, {"plant": plant, "controller": controller}))
            policies.append(by_controller[controller])
    fly = partial(fly_run, out_dir=str(out_dir.resolve()), stage=str(stage.resolve()))
    for point, flown in zip(points, fly_runs(points, fly, policies, workers, scheduler, progress, name="compare")):
        entries[(point.values["plant"], point.values["controller"])] = flown
    runs, figures = [], []
    for plant in plants:
        logs, stopped = {}, {}
        for controller in controllers:
            entry, log = entries[(plant, controller)]
            runs.append(entry)
            if entry["run_dir"] is not None:
                logs[controller] = log
                if entry["metrics"]["diverged"]:
                    stopped[controller] = stop_word(entry["metrics"])
        figures += [str(p.relative_to(stage)) for p in plant_figures(plant, logs, stopped, t_s, stage, threshold)]
    report = {
        "scenario": scenario.name,
        "fault_time_s": t_s,
        "threshold_m": threshold,
        "runs": runs,
        "verdicts": verdicts(runs, threshold),
        "figures": figures,
        "note": INF_NOTE,
    }
    write_text(stage / "comparison.md", comparison_markdown(report))
    write_json(stage / "comparison.json", dict(report, verdicts=json_ready(report["verdicts"])))
    # everything is written: into place, the report last
    for rel in [r["run_dir"] for r in runs if r["run_dir"] is not None] + figures + ["comparison.md", "comparison.json"]:
        _move_into_place(stage, out_dir, rel)
    return report
