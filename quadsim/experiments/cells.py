"""A sweep's points as cells over its first two axes, and each cell's verdict: what
``sweep.md``'s pivot and the sweep figures show.
"""

from __future__ import annotations

from quadsim.experiments.common import STOP_WORDS
from quadsim.experiments.points import AxisInfo, Point

#: the metric the tables and figures rank points by
RANK_METRIC = "worst_rms_error_post_fault_m"


def group_cells(rows_by_index: dict[int, dict], points: list[Point], a: int | None, b: int | None):
    """Points grouped by their positions on axes a and b (None: one group)."""
    cells: dict[tuple[int, int], list[dict]] = {}
    for p in points:
        row = rows_by_index.get(p.index)
        if row is None:
            continue
        i = p.axis_index[a] if a is not None else 0
        j = p.axis_index[b] if b is not None else 0
        cells.setdefault((i, j), []).append(row)
    return cells


def cell_verdict(rows: list[dict]) -> tuple[str, float | None]:
    """A cell's verdict: ``div`` (any stopped early: :func:`stop_words` says how), ``failed`` (any
    failed), ``value`` (the worst RMS), ``none``."""
    if any(r["status"] == "diverged" for r in rows):
        return "div", None
    values = [r.get(RANK_METRIC) for r in rows if r["status"] == "ok" and r.get(RANK_METRIC) is not None]
    if values:
        return "value", float(max(values))
    return ("failed" if any(r["status"] == "failed" for r in rows) else "none"), None


def stop_words(rows: list[dict]) -> str:
    """How the stopped points among ``rows`` stopped: their words, ``/``-joined, each once (``crashed/diverged``)."""
    kinds = dict.fromkeys((r.get("stop_kind") or "diverged") for r in rows if r["status"] == "diverged")
    return "/".join(STOP_WORDS.get(k, k) for k in kinds)


def grid_of(axes: list[AxisInfo]) -> tuple[int | None, int | None, list[str], list[str], str, str]:
    """The two axes of the grid (None where there is none): ``(a, b, row labels, column labels,
    row axis label, column axis label)``."""
    a = 0 if len(axes) > 0 else None
    b = 1 if len(axes) > 1 else None
    ylabels = axes[0].labels if a is not None else ["all"]
    xlabels = axes[1].labels if b is not None else ["all"]
    return a, b, ylabels, xlabels, axes[0].label if a is not None else "", axes[1].label if b is not None else ""


def matrix(axes: list[AxisInfo], points: list[Point], rows: list[dict]):
    """The cells of the grid (:func:`group_cells`) with its labels: ``(cells, row labels, column
    labels, row axis label, column axis label)``."""
    a, b, ylabels, xlabels, ylab, xlab = grid_of(axes)
    cells = group_cells({r["index"]: r for r in rows}, points, a, b)
    return cells, ylabels, xlabels, ylab, xlab
