"""The engine that ``sweep``, ``compare`` and ``envelope`` fly their runs on.

:func:`dispatch` runs a task per point in this process or on Dask (an embedded
``LocalCluster`` or a running scheduler); the policies a point flies are resolved in the
driver and sent to the workers once per distinct set, so no worker learns.
:func:`fly_runs` is the entry of ``compare`` and ``envelope``: it flies a point function
over their runs and returns what it returns, in order; ``sweep`` dispatches
:func:`quadsim.experiments.rows.evaluate_point` to make its rows.
"""

from __future__ import annotations

import logging
import os
import signal
import threading
import time
import uuid
import warnings
from collections.abc import Callable
from functools import partial
from typing import Any

from quadsim.assembly.policy_set import PolicySet
from quadsim.experiments.points import Point, scenario_key
from quadsim.output.metrics import compute_metrics
from quadsim.progress import Progress
from quadsim.run import fly
from quadsim.scenario import Scenario, ScenarioError


def fly_point(scenario: Scenario, policies: PolicySet | None) -> dict[str, Any]:
    """The default point function: fly the scenario (no files written) and return its ``metrics.json``."""
    return compute_metrics(scenario, fly(scenario, policies=policies))


def default_workers() -> int:
    """One worker per core this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def _ignore_sigint() -> None:
    """On a worker: leave Ctrl-C to the driver (it cancels the points and closes the cluster)."""
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)


def _start_client(workers: int | None, scheduler: str | None, n_pending: int):
    """A Dask client: on the scheduler at ``scheduler``, else on an embedded LocalCluster (also returned)."""
    from dask.distributed import Client, LocalCluster

    if scheduler is not None:
        try:
            return Client(scheduler, timeout="20s"), None
        except (OSError, TimeoutError) as exc:
            raise ScenarioError("--scheduler", scheduler, f"cannot connect: {exc}") from None
    n = max(1, min(default_workers() if workers is None else workers, n_pending))
    env = {"MUJOCO_GL": os.environ.get("MUJOCO_GL", "disable")}
    with warnings.catch_warnings():
        # another cluster on this machine holds Dask's default HTTP port: this one takes a free port, silently
        warnings.filterwarnings("ignore", message="Port .* is already in use", category=UserWarning)
        cluster = LocalCluster(
            n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None, silence_logs=logging.ERROR, env=env
        )
    client = Client(cluster)
    try:
        client.run(_ignore_sigint)
    except Exception:  # noqa: BLE001 - only a nicety
        pass
    return client, cluster


class Raised:
    """An exception a point function raised, carried back to the driver as the task's result.

    Returned rather than raised, so that a worker logs no "Compute Failed" traceback: the
    driver raises the exception itself (:func:`fly_runs`), and quadsim's own errors reach the
    user as their message.
    """

    def __init__(self, exc: BaseException):
        self.exc = exc


def call_point(
    payload: dict[str, Any], policies: PolicySet | None, point_fn: Callable[[Scenario, PolicySet | None], Any] | None = None
) -> Any:
    """A task that flies one point with ``point_fn`` (default :func:`fly_point`) and returns what it returns.

    Unlike :func:`quadsim.experiments.rows.evaluate_point` it neither retries nor records a
    failure: an exception comes back as :class:`Raised` and :func:`fly_runs` raises it in the
    driver (as a sequential loop would).
    """
    try:
        return (fly_point if point_fn is None else point_fn)(payload["point"].scenario, policies)
    except Exception as exc:  # noqa: BLE001 - raised again in the driver
        return Raised(exc)


def dispatch(
    jobs: list[Point],
    task: Callable[[dict[str, Any], PolicySet | None], Any],
    record: Callable[[Point, Any], None],
    groups: dict[str, PolicySet] | None = None,
    by_point: dict[int, str | None] | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    *,
    retries: int = 0,
    lost: Callable[[Point, BaseException], Any] | None = None,
    clock: dict[str, float] | None = None,
    name: str = "sweep",
) -> None:
    """The sweep engine: run ``task({"point": p}, policies)`` for every job, in this process or on Dask.

    Parameters
    ----------
    jobs : the points, each with its scenario
    task : ``(payload, policies) -> result``, importable by the workers
        (:func:`quadsim.experiments.rows.evaluate_point` for a sweep's rows, :func:`call_point`
        for a point function's own result)
    record : ``(point, result)``, called in the driver as each point finishes (completion order on Dask)
    groups : policy sets by group name, resolved in the driver; each is sent to the workers once
    by_point : point index → its group, or None for a point that resolves its own (model) policies
    workers : worker processes of an embedded ``LocalCluster`` (one thread each); None: one per
        core (at most one per job); 0: in this process, no Dask
    scheduler : address of a running ``dask scheduler`` (``workers`` is then ignored)
    retries : Dask's retries of a task that raises
    lost : ``(point, exception) -> result`` for a task that raised or was lost (a worker kept
        dying); None: the exception is raised in the driver
    clock : gets ``ready`` (``time.perf_counter()`` once the cluster is up and the policies sent)
    name : the prefix of the Dask task keys

    Raises
    ------
    ScenarioError
        For an unreachable scheduler.
    """
    groups, by_point = groups or {}, by_point or {}
    clock = {} if clock is None else clock

    def policies_of(p: Point):
        group = by_point.get(p.index)
        return None if group is None else groups[group]

    if workers == 0 and scheduler is None:
        clock["ready"] = time.perf_counter()
        for p in jobs:
            record(p, task({"point": p}, policies_of(p)))
        return
    _dispatch_on_dask(jobs, task, record, groups, by_point, workers, scheduler, retries, lost, clock, name)


def _dispatch_on_dask(jobs, task, record, groups, by_point, workers, scheduler, retries, lost, clock, name) -> None:
    from dask.distributed import as_completed

    # Dask's INFO lines reach the terminal through the root logger when another library set one up
    # (absl does): quiet them for the sweep (silence_logs only mutes Dask's own handler)
    dask_logger = logging.getLogger("distributed")
    level = dask_logger.level
    dask_logger.setLevel(logging.ERROR)
    try:
        client, cluster = _start_client(workers, scheduler, len(jobs))
    except BaseException:
        dask_logger.setLevel(level)
        raise
    futures: dict[Any, Point] = {}
    try:
        shared = {g: client.scatter(ps, broadcast=True) for g, ps in groups.items()}
        clock["ready"] = time.perf_counter()
        run = uuid.uuid4().hex[:8]
        for p in jobs:
            group = by_point.get(p.index)
            fut = client.submit(
                task,
                {"point": p},
                None if group is None else shared[group],
                key=f"{name}-{run}-{p.index}-{p.key}",
                pure=False,
                retries=retries,
            )
            futures[fut] = p
        for fut in as_completed(list(futures)):
            p = futures.pop(fut)
            try:
                result = fut.result()
            except Exception as exc:  # a lost task (KilledWorker, …) fails its point only, if `lost` says how
                if lost is None:
                    raise
                result = lost(p, exc)
            # let go of the result at once: a worker that dies later must not make Dask fly this point again
            fut.release()
            record(p, result)
    finally:
        try:
            client.cancel([f for f in futures if not f.done()])
            client.close()
            if cluster is not None:
                cluster.close()
        finally:
            dask_logger.setLevel(level)


def run_point(index: int, scenario: Scenario, values: dict[str, Any] | None = None) -> Point:
    """One run of an experiment as a point of the sweep engine (``values`` label it)."""
    return Point(index, (), dict(values or {}), [], scenario=scenario, key=scenario_key(scenario))


def fly_runs(
    points: list[Point],
    point_fn: Callable[[Scenario, PolicySet | None], Any],
    policies: list[PolicySet | None],
    workers: int | None = 0,
    scheduler: str | None = None,
    progress: bool = False,
    name: str = "runs",
) -> list[Any]:
    """Fly every point on the sweep engine (:func:`dispatch`); return
    ``point_fn(scenario, policies)`` of each, in point order.

    Parameters
    ----------
    points : the runs, indexed 0 … n-1 (:func:`run_point`)
    point_fn : what flies one run, importable by the workers
    policies : per point, its policies (resolved in the driver) or None (the run resolves its own);
        each distinct policy set is sent to the workers once
    workers : worker processes of an embedded Dask cluster; None: one per core; 0: in this process
    scheduler : address of a running ``dask scheduler`` instead
    progress : a progress bar over the runs
    name : the bar's label

    Raises
    ------
    Exception
        The first exception a run raises (the runs still in flight are cancelled).
    """
    groups: dict[str, PolicySet] = {}
    by_point: dict[int, str | None] = {}
    for p, ps in zip(points, policies):
        if ps is None:
            by_point[p.index] = None
            continue
        group = next((g for g, known in groups.items() if known is ps), f"policies-{len(groups)}")
        groups[group] = ps
        by_point[p.index] = group
    results: list[Any] = [None] * len(points)
    with Progress(len(points), name, "run", enabled=progress, leave=True) as bar:

        def record(p: Point, result: Any) -> None:
            if isinstance(result, Raised):
                raise result.exc
            results[p.index] = result
            bar.update()

        dispatch(points, partial(call_point, point_fn=point_fn), record, groups, by_point, workers, scheduler, name=name)
    return results
