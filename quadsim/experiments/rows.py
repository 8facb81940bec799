"""A sweep point's row: made from its metrics, stored as ``OUT/points/<key>.json``, collected,
and written as ``results.parquet`` and ``results.csv``.

A row holds ``index`` (position in the sweep), ``key``, ``status`` (``ok``, ``diverged``
(stopped early: ``stop_kind`` says how, ``crashed``, ``flipped``, ``lost``,
``controller_error`` or ``diverged``) or ``failed``), one column per swept path (lists and mappings as JSON text), every field
of ``metrics.json`` (a per-quadrotor list ``x`` also as ``worst_x`` (the largest) and
``mean_x``; ``fault_feasibility`` and ``fault_detection`` summarised and as JSON text;
the simulation's own ``wall_time_s`` as ``sim_wall_time_s``), then ``code`` (the code
fingerprint), ``wall_time_s`` (the point, all tries), ``attempts`` and ``error`` (the
traceback's last line of a failed point).  In the CSV, lists are JSON text.
"""

from __future__ import annotations

import csv
import io
import json
import time
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from quadsim.assembly.policy_set import PolicySet
from quadsim.atomic import atomic_path, write_text
from quadsim.experiments.engine import fly_point
from quadsim.experiments.points import Point, is_number
from quadsim.experiments.sweep_file import DEFAULT_RETRIES
from quadsim.scenario import Scenario

#: per-quadrotor metrics of metrics.json (a list, or None): also as worst_* and mean_* columns
PER_QUAD_METRICS = (
    "formation_error_at_fault_m",
    "rms_error_post_fault_m",
    "max_error_post_fault_m",
    "formation_error_at_4s_m",
    "formation_error_final_m",
    "observer_error_final",
    "rotor_command_clipped_fraction",
)
#: row columns that depend on the machine, not on the point (ignore them to compare two sweeps)
TIMING_COLUMNS = ("wall_time_s", "sim_wall_time_s", "real_time_factor")


def _json_text(value: Any) -> str | None:
    return None if value is None else json.dumps(value, sort_keys=True, default=str)


def _per_quad_summary(values: list | None) -> tuple[float | None, float | None]:
    """(largest, mean) of the quadrotors' values that are there; None if none is."""
    present = [float(v) for v in values or [] if v is not None]
    if not present:
        return None, None
    arr = np.array(present)
    return float(np.max(arr)), float(np.mean(arr))


def _number_list(v: Any) -> bool:
    return isinstance(v, list) and any(is_number(x) for x in v) and all(x is None or is_number(x) for x in v)


def flatten_metrics(metrics: dict[str, Any]) -> dict[str, Any]:
    """A ``metrics.json`` dict as flat row columns (see the module's docstring)."""
    row: dict[str, Any] = {}
    for k, v in metrics.items():
        if k == "wall_time_s":
            row["sim_wall_time_s"] = v
        elif k == "fault_feasibility":
            row["fault_all_attainable"] = all(f["attainable"] for f in v) if v else None
            row["fault_min_margin_fraction"] = min(f["margin_fraction"] for f in v) if v else None
            row[k] = _json_text(v)
        elif k == "fault_detection":
            faults = (v or {}).get("faults", [])
            delays = [f.get("detection_delay_s") for f in faults]
            row["detection_all_detected"] = None if v is None else all(f.get("detected") for f in faults)
            row["detection_worst_delay_s"] = max(delays) if delays and None not in delays else None
            row["detection_false_alarms"] = None if v is None else v.get("n_false_detections")
            row[k] = _json_text(v)
        elif k in PER_QUAD_METRICS or _number_list(v):
            row[f"worst_{k}"], row[f"mean_{k}"] = _per_quad_summary(v)
            row[k] = None if v is None else [None if x is None else float(x) for x in v]
        elif isinstance(v, (dict, list)):
            row[k] = _json_text(v)
        else:
            row[k] = v
    return row


def _swept_columns(values: dict[str, Any]) -> dict[str, Any]:
    """Swept values as table cells: scalars as they are, lists and mappings as JSON text."""
    return {k: (v if v is None or isinstance(v, (bool, int, float, str)) else _json_text(v)) for k, v in values.items()}


def _head(point: Point, status: str) -> dict[str, Any]:
    return {"index": point.index, "key": point.key, "status": status, **_swept_columns(point.values)}


def evaluate_point(
    payload: dict[str, Any],
    policies: PolicySet | None,
    point_fn: Callable[[Scenario, PolicySet | None], dict[str, Any]] | None = None,
    retries: int = DEFAULT_RETRIES,
) -> dict[str, Any]:
    """Fly one point (on a worker or in-process) and return its row; tries ``1 + retries`` times.

    Parameters
    ----------
    payload : ``{"point": Point}`` (the point with its scenario)
    policies : the point's policies, or None for the model's (resolved here)
    point_fn : ``(scenario, policies) -> metrics``; default :func:`quadsim.experiments.engine.fly_point`
    retries : how many more times a point that raises is tried

    Returns
    -------
    dict
        The row: status ``ok`` or ``diverged`` with the flattened metrics, or ``failed``
        with ``error`` (the exception's last traceback line, the full traceback in ``traceback``).
    """
    point: Point = payload["point"]
    fn = fly_point if point_fn is None else point_fn
    start = time.perf_counter()
    error = trace = None
    for attempt in range(1, retries + 2):
        try:
            metrics = fn(point.scenario, policies)
        except Exception as exc:  # noqa: BLE001 - any failure of a point is recorded, not raised
            error = f"{type(exc).__name__}: {exc}"
            trace = traceback.format_exc()
            continue
        row = _head(point, "diverged" if metrics.get("diverged") else "ok")
        row.update(flatten_metrics(metrics))
        row["stop_kind"] = row_stop_kind(row)
        row.update(_head(point, row["status"]))  # the point's own columns win over a metric of the same name
        row.update(code=point.code, wall_time_s=time.perf_counter() - start, attempts=attempt, error=None)
        return row
    row = _head(point, "failed")
    row.update(code=point.code, wall_time_s=time.perf_counter() - start, attempts=retries + 1, error=error, traceback=trace)
    return row


def row_stop_kind(row: dict[str, Any]) -> str | None:
    """How a row's run stopped early (``metrics.json``'s ``stop_kind``; ``diverged`` for a row
    written without one), None for a run that flew to the end or a failed point."""
    if row.get("status") != "diverged":
        return None
    return row.get("stop_kind") or "diverged"


def failed_row(point: Point, exc: BaseException) -> dict[str, Any]:
    """The row of a point whose task was lost (its worker kept dying, or Dask gave up)."""
    row = _head(point, "failed")
    row.update(code=point.code, wall_time_s=None, attempts=None, error=f"{type(exc).__name__}: {exc}", traceback=None)
    return row


def point_file(out_dir: Path, key: str) -> Path:
    """``OUT/points/<key>.json``."""
    return Path(out_dir) / "points" / f"{key}.json"


def read_row(path: Path) -> dict[str, Any] | None:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def collect_rows(points: list[Point], out_dir: Path) -> list[dict[str, Any]]:
    """The rows of the points that are on disk, point order; index and swept values are the current sweep's."""
    rows = []
    for p in points:
        row = read_row(point_file(out_dir, p.key))
        if row is None:
            continue
        row.pop("traceback", None)
        row.update(_head(p, row.get("status", "failed")))
        rows.append(row)
    return _uniform_columns(rows)


def _uniform_columns(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Rows whose every column holds one kind of value: a column that mixes JSON text with lists or
    mappings (a metric written as a list in one row, as JSON text in another) becomes JSON text throughout."""
    for col in _columns(rows):
        values = [r[col] for r in rows if r.get(col) is not None]
        if any(isinstance(v, str) for v in values) and any(isinstance(v, (list, dict)) for v in values):
            for r in rows:
                if isinstance(r.get(col), (list, dict)):
                    r[col] = _json_text(r[col])
    return rows


def _columns(rows: list[dict[str, Any]]) -> list[str]:
    cols: dict[str, None] = {}
    for r in rows:
        cols.update(dict.fromkeys(r))
    tail = [c for c in ("wall_time_s", "attempts", "error") if c in cols]
    return [c for c in cols if c not in tail] + tail


def _arrow_column(values: list[Any]):
    import pyarrow as pa

    try:
        return pa.array(values)
    except (pa.ArrowInvalid, pa.ArrowTypeError, TypeError, OverflowError):
        return pa.array([v if v is None or isinstance(v, str) else _json_text(v) for v in values], type=pa.string())


def write_parquet(path: Path, rows: list[dict[str, Any]]) -> None:
    """The rows as a Parquet file (written whole or not at all)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    cols = _columns(rows)
    table = pa.table({c: _arrow_column([r.get(c) for r in rows]) for c in cols}) if cols else pa.table({})
    with atomic_path(path, suffix=".parquet") as tmp:
        pq.write_table(table, str(tmp))


def _csv_cell(v: Any) -> Any:
    if v is None:
        return ""
    if isinstance(v, (list, dict)):
        return _json_text(v)
    if isinstance(v, bool):
        return "true" if v else "false"
    return v


def write_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    """The rows as CSV (lists as JSON text, empty for None)."""
    buf = io.StringIO()
    cols = _columns(rows)
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for r in rows:
        w.writerow([_csv_cell(r.get(c)) for c in cols])
    write_text(path, buf.getvalue())
