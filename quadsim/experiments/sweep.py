"""Parameter sweeps: one base scenario, many overridden points, flown in parallel on Dask.

The sweep file and its schema are :mod:`quadsim.experiments.sweep_file`; its points and
their keys :mod:`quadsim.experiments.points`; a point's row
:mod:`quadsim.experiments.rows`; the engine the points fly on
:mod:`quadsim.experiments.engine`.  This module runs a sweep: every point not yet on disk,
then the tables, ``sweep.md`` and the figures.  Outputs in ``OUT/``:

- ``points/<key>.json``: one row per point, written whole as soon as the point is done.
  A re-run skips every point whose file exists (a failed point is tried again), so an
  interrupted sweep resumes where it stopped; ``force`` (``--force``) flies every point
  again.  The key covers the code, the model files and a plug-in controller's sources.
- ``results.parquet``, ``results.csv``: every row (in the CSV, lists are JSON text).
- ``sweep.md``: counts, wall time, the best and worst points, a pivot of the worst
  post-fault RMS over the first two axes.
- ``figures/``: ``heatmap_worst_rms.png``, ``curves_worst_rms.png``, ``divergence.png``.
- ``sweep.yaml``: the sweep as read (base, set, axes and seed).

Learned policies are resolved in the driver, once per learning configuration
(:mod:`quadsim.experiments.policy_groups`), before any point is dispatched.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any

from quadsim.atomic import write_json, write_text, write_yaml
from quadsim.experiments.cells import stop_words
from quadsim.experiments.engine import dispatch
from quadsim.experiments.points import AxisInfo, Point, build_points, expand_axes
from quadsim.experiments.policy_groups import policy_groups
from quadsim.experiments.rows import (
    collect_rows,
    evaluate_point,
    failed_row,
    point_file,
    read_row,
    write_csv,
    write_parquet,
)
from quadsim.experiments.sweep_figures import curves_figure, divergence_figure, heatmap_figure
from quadsim.experiments.sweep_file import Sweep, parse_sweep, read_sweep
from quadsim.experiments.sweep_markdown import sweep_markdown
from quadsim.progress import Progress
from quadsim.scenario import Scenario, ScenarioError

if TYPE_CHECKING:
    from quadsim.assembly.policy_set import PolicySet
    from quadsim.learning.cache import CacheSettings


def run_sweep(
    sweep_path_or_dict: str | Path | dict,
    out_dir: str | Path,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: bool = True,
    cache: CacheSettings | None = None,
    *,
    point_fn: Callable[[Scenario, PolicySet | None], dict[str, Any]] | None = None,
    figures: bool = True,
    force: bool = False,
    overrides: list[str] | tuple[str, ...] = (),
) -> dict[str, Any]:
    """Run a sweep: every point not yet on disk, then the tables, ``sweep.md`` and figures.

    Parameters
    ----------
    sweep_path_or_dict : a sweep file (a path, or a shipped sweep's name) or its dict
    out_dir : OUT; point rows go to ``OUT/points/<key>.json``
    workers : worker processes of an embedded Dask ``LocalCluster`` (one thread each);
        None: one per core; 0: in this process, no Dask (for debugging)
    scheduler : address of a running ``dask scheduler`` to use instead (``workers`` is then ignored)
    progress : a progress bar over the points (and learning's)
    cache : where learned policies are cached (default :class:`~quadsim.learning.cache.CacheSettings`)
    point_fn : ``(scenario, policies) -> metrics dict`` flown per point (default
        :func:`quadsim.experiments.engine.fly_point`); it must be importable by the workers
    figures : write the summary figures (``OUT/figures/``)
    force : fly every point again, even those whose row is on disk (the rows are replaced)
    overrides : ``key.path=value`` overrides after the file's own ``set`` (``quadsim sweep --set``)

    Returns
    -------
    dict
        ``name``, ``out_dir``, ``points`` (how many), ``done`` (finished: ``ok`` + ``diverged``),
        ``ok``, ``diverged`` (stopped early), ``stopped_by_kind`` (how many crashed, diverged, …),
        ``failed``, ``run_now`` (points flown by this call), ``reused``
        (found on disk), ``missing`` (not done when interrupted), ``interrupted``,
        ``wall_time_s`` (this call), ``startup_s`` (starting the Dask cluster), ``dispatch_s``
        (flying the points), ``points_per_second`` (``run_now / dispatch_s``), ``rows`` (as in
        the tables, point order), ``files``, ``summary`` (the one-line summary).

    Raises
    ------
    ScenarioError
        For a bad sweep file, base scenario or point (nothing is written), or an unreachable scheduler.
    """
    start = time.perf_counter()
    sweep, source, folder = read_sweep(sweep_path_or_dict)
    if overrides:
        sweep = parse_sweep({**sweep.model_dump(mode="json", exclude_unset=True), "set": [*sweep.set, *overrides]}, source)
    if workers is not None and workers < 0:
        raise ScenarioError(source, "--workers", f"must be ≥ 0 (0: in this process), got {workers}")
    axes = expand_axes(sweep)
    points = build_points(sweep, source, folder, axes)
    out_dir = Path(out_dir)
    unique: dict[str, Point] = {}
    for p in points:
        unique.setdefault(p.key, p)
    todo = []
    for key, p in unique.items():
        row = read_row(point_file(out_dir, key)) if point_file(out_dir, key).is_file() else None
        if force or row is None or row.get("status") == "failed" or row.get("code") != p.code:
            todo.append(p)
    groups, by_point = policy_groups(todo, progress=progress, cache=cache)

    counter = {"run_now": 0}
    clock = {"start": time.perf_counter()}
    interrupted = False
    with Progress(len(todo), f"sweep {sweep.name}", "point", enabled=progress, leave=True) as bar:

        def record(p: Point, row: dict[str, Any]) -> None:
            write_json(point_file(out_dir, p.key), row)
            counter["run_now"] += 1
            bar.update()

        try:
            if todo:
                task = partial(evaluate_point, point_fn=point_fn, retries=sweep.retries)
                dispatch(
                    todo,
                    task,
                    record,
                    groups,
                    by_point,
                    workers,
                    scheduler,
                    retries=sweep.retries,
                    lost=failed_row,
                    clock=clock,
                    name="sweep",
                )
        except KeyboardInterrupt:
            interrupted = True
    end = time.perf_counter()
    ready = clock.get("ready", clock["start"])
    timing = {"startup_s": ready - clock["start"], "dispatch_s": end - ready}

    rows = collect_rows(points, out_dir)
    summary = _summary(sweep, out_dir, points, rows, counter["run_now"], len(unique) - len(todo), interrupted, timing)
    summary["files"] = write_results(sweep, axes, points, rows, summary, out_dir, start, figures)
    summary["wall_time_s"] = time.perf_counter() - start
    summary["summary"] = summary_line(summary)
    return summary


def _summary(sweep, out_dir, points, rows, run_now, reused, interrupted, timing) -> dict[str, Any]:
    count = {s: sum(r["status"] == s for r in rows) for s in ("ok", "diverged", "failed")}
    by_kind: dict[str, int] = {}
    for r in rows:
        if r["status"] == "diverged":
            by_kind[stop_words([r])] = by_kind.get(stop_words([r]), 0) + 1
    return {
        "name": sweep.name or "sweep",
        "out_dir": str(out_dir),
        "points": len(points),
        "done": count["ok"] + count["diverged"],
        **count,
        "stopped_by_kind": dict(sorted(by_kind.items())),
        "run_now": run_now,
        "reused": reused,
        "missing": len(points) - len(rows),
        "interrupted": interrupted,
        "wall_time_s": None,
        **timing,
        "points_per_second": run_now / timing["dispatch_s"] if run_now and timing["dispatch_s"] > 0 else None,
        "rows": rows,
    }


def summary_line(s: dict[str, Any]) -> str:
    """``sweep NAME: 44/44 points done (1 crashed, 2 diverged), 0 failed; 40 flown, 4 reused; 61.2 s, 0.71 points/s``."""
    pps = "-" if s["points_per_second"] is None else f"{s['points_per_second']:.3g}"
    kinds = s.get("stopped_by_kind") or {}
    stopped = ", ".join(f"{n} {k}" for k, n in kinds.items()) if kinds else f"{s['diverged']} stopped early"
    text = (
        f"sweep {s['name']}: {s['done']}/{s['points']} points done ({stopped}), {s['failed']} failed; "
        f"{s['run_now']} flown, {s['reused']} reused; {s['wall_time_s']:.1f} s, {pps} points/s"
    )
    if s["interrupted"]:
        text += f"; INTERRUPTED with {s['missing']} not done (run it again to resume)"
    return text


def write_results(
    sweep: Sweep,
    axes: list[AxisInfo],
    points: list[Point],
    rows: list[dict],
    s: dict,
    out_dir: Path,
    start: float,
    figures: bool = True,
) -> dict[str, str]:
    """Write ``results.parquet``, ``results.csv``, ``sweep.yaml``, the figures and ``sweep.md``; return their paths.

    ``start`` is when the sweep began (``time.perf_counter()``): ``sweep.md`` gives the wall time up to itself.
    """
    out_dir = Path(out_dir)
    files = {}
    write_parquet(out_dir / "results.parquet", rows)
    write_csv(out_dir / "results.csv", rows)
    write_yaml(out_dir / "sweep.yaml", sweep.model_dump(mode="json"))
    written = []
    if rows and figures:
        for name, fn in (("heatmap", heatmap_figure), ("curves", curves_figure), ("divergence", divergence_figure)):
            leaf = {"heatmap": "heatmap_worst_rms.png", "curves": "curves_worst_rms.png", "divergence": "divergence.png"}[name]
            fn(axes, points, rows, out_dir / "figures" / leaf)
            written.append(f"figures/{leaf}")
            files[name] = str(out_dir / "figures" / leaf)
    s = dict(s, wall_time_s=time.perf_counter() - start)
    write_text(out_dir / "sweep.md", sweep_markdown(sweep, axes, points, rows, s, written))
    files.update(
        parquet=str(out_dir / "results.parquet"),
        csv=str(out_dir / "results.csv"),
        markdown=str(out_dir / "sweep.md"),
        sweep=str(out_dir / "sweep.yaml"),
        points=str(out_dir / "points"),
    )
    return files
