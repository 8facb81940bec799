"""``sweep.md``: counts and speed, the best and worst points, a pivot of the worst post-fault
RMS over the first two axes, the failed points and the figures.
"""

from __future__ import annotations

from typing import Any

from quadsim.experiments.cells import RANK_METRIC, cell_verdict, grid_of, group_cells, stop_words
from quadsim.experiments.common import fmt
from quadsim.experiments.points import AxisInfo, Point, value_label
from quadsim.experiments.sweep_file import Sweep


def pivot_lines(axes: list[AxisInfo], points: list[Point], rows: list[dict]) -> list[str]:
    """A Markdown table of the worst post-fault RMS over the first two axes (the worst over the other axes)."""
    a, b, ylabels, xlabels, ylab, xlab = grid_of(axes)
    cells = group_cells({r["index"]: r for r in rows}, points, a, b)
    head = f"{ylab or '-'} \\ {xlab or '-'}"
    lines = ["| " + head + " | " + " | ".join(xlabels) + " |", "|---" * (len(xlabels) + 1) + "|"]
    for i, yl in enumerate(ylabels):
        out = []
        for j in range(len(xlabels)):
            rows_ij = cells.get((i, j), [])
            kind, value = cell_verdict(rows_ij)
            out.append({"div": stop_words(rows_ij), "failed": "failed", "none": "-", "value": fmt(value)}[kind])
        lines.append(f"| {yl} | " + " | ".join(out) + " |")
    return lines


def _point_table(rows: list[dict], paths: list[str]) -> list[str]:
    lines = [
        "| index | " + " | ".join(paths) + " | status | worst post-fault RMS [m] | worst max error [m] | stopped at [s] |",
        "|---" * (len(paths) + 5) + "|",
    ]
    for r in rows:
        vals = " | ".join(value_label(r.get(p), 40) for p in paths)
        lines.append(
            f"| {r['index']} | {vals}{' | ' if paths else ''}{stop_words([r]) or r['status']} | {fmt(r.get(RANK_METRIC))} | "
            f"{fmt(r.get('worst_max_error_post_fault_m'))} | {fmt(r.get('diverged_at_s'), '.3f')} |"
        )
    return lines


def best_and_worst(rows: list[dict], n: int = 5) -> tuple[list[dict], list[dict]]:
    """The ``n`` best (smallest worst post-fault RMS, not stopped) and ``n`` worst points (stopped early first, earliest first)."""
    ranked = sorted((r for r in rows if r["status"] == "ok" and r.get(RANK_METRIC) is not None), key=lambda r: r[RANK_METRIC])
    diverged = sorted((r for r in rows if r["status"] == "diverged"), key=lambda r: r.get("diverged_at_s") or 0.0)
    worst = (diverged + ranked[::-1])[:n]
    return ranked[:n], worst


def stopped_counts(s: dict[str, Any]) -> str:
    """``3 (2 crashed, 1 diverged)``: the stopped points and how they stopped (``0`` for none)."""
    kinds = s.get("stopped_by_kind") or {}
    if not s["diverged"]:
        return "0"
    return f"{s['diverged']} (" + ", ".join(f"{n} {k}" for k, n in kinds.items()) + ")" if kinds else str(s["diverged"])


def sweep_markdown(sweep: Sweep, axes: list[AxisInfo], points: list[Point], rows: list[dict], s: dict[str, Any], figures) -> str:
    """``sweep.md``: counts and speed, the best and worst points, the pivot, failures, figures."""
    paths = [p for a in axes for p in a.paths]
    pps = "-" if s["points_per_second"] is None else f"{s['points_per_second']:.3g}"
    lines = [
        f"# Sweep: {s['name']}",
        "",
        f"Base scenario `{sweep.base}`" + (f" with {', '.join(f'`{x}`' for x in sweep.set)}" if sweep.set else "") + ".",
        "Axes: " + ("; ".join(f"`{a.label}` ({len(a.settings)} values)" for a in axes) if axes else "none (one point)") + ".",
        "",
        "| points | done | ok | stopped early | failed | not done | flown now | reused | wall time [s] | points/s |",
        "|---|---|---|---|---|---|---|---|---|---|",
        f"| {s['points']} | {s['done']} | {s['ok']} | {stopped_counts(s)} | {s['failed']} | {s['missing']} | {s['run_now']} "
        f"| {s['reused']} | {s['wall_time_s']:.1f} | {pps} |",
        "",
        "A point stopped early diverged, crashed, flipped, was lost, or met a controller error (the `stop_kind` column).",
        "",
    ]
    if s["interrupted"]:
        lines += ["**Interrupted**: run the same command again to fly the points not done.", ""]
    best, worst = best_and_worst(rows)
    lines += ["## Best points (smallest worst post-fault RMS)", ""]
    lines += _point_table(best, paths) if best else ["No finished point has a post-fault RMS."]
    lines += ["", "## Worst points (stopped early first)", ""]
    lines += _point_table(worst, paths) if worst else ["No finished point."]
    lines += [
        "",
        "## Worst post-fault RMS [m] over the first two axes",
        "",
        "The largest per-quadrotor RMS over [t_s + 2 s, end]; per cell the worst over the other axes; "
        "a word (`crashed`, `diverged`, …): how the points of the cell that stopped early stopped; `-`: no post-fault window.",
        "",
    ]
    lines += pivot_lines(axes, points, rows)
    failed = [r for r in rows if r["status"] == "failed"]
    if failed:
        lines += ["", "## Failed points", ""]
        lines += [f"- point {r['index']} (`{r['key']}`): {r.get('error')}" for r in failed]
    if figures:
        lines += ["", "## Figures", ""]
        lines += [f"![]({f})" for f in figures]
    return "\n".join(lines) + "\n"
