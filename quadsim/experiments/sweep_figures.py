"""The sweep's figures: the worst post-fault RMS as a heat map and as curves, and the
fraction of points stopped early (diverged, crashed, flipped, lost, controller error), over
the first axes.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from quadsim.experiments.cells import cell_verdict, group_cells, matrix, stop_words
from quadsim.experiments.points import AxisInfo, Point
from quadsim.experiments.styles import CONTROLLER_COLOURS
from quadsim.output.figures import save  # selects Agg


def heatmap_figure(axes: list[AxisInfo], points: list[Point], rows: list[dict], path: Path) -> Path:
    """Worst post-fault RMS over the first two axes, log colour scale; × = stopped early (labelled
    how), ! = failed, blank = none."""
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm

    cells, ylabels, xlabels, ylab, xlab = matrix(axes, points, rows)
    data = np.full((len(ylabels), len(xlabels)), np.nan)
    marks, words = {}, {}
    for (i, j), rs in cells.items():
        kind, value = cell_verdict(rs)
        if kind == "value":
            data[i, j] = value
        else:
            marks[(i, j)] = {"div": "×", "failed": "!", "none": ""}[kind]
            words[(i, j)] = stop_words(rs) if kind == "div" else ""
    positive = data[np.isfinite(data) & (data > 0)]
    fig, ax = plt.subplots(figsize=(max(4.5, 0.7 * len(xlabels) + 2.5), max(3.0, 0.45 * len(ylabels) + 1.5)))
    norm = LogNorm(vmin=positive.min(), vmax=max(positive.max(), positive.min() * 1.0001)) if positive.size else None
    masked = np.ma.masked_invalid(np.where(data > 0, data, np.nan))
    im = ax.imshow(masked, norm=norm, cmap="viridis", aspect="auto", origin="upper")
    for (i, j), m in marks.items():
        if m:
            ax.add_patch(plt.Rectangle((j - 0.5, i - 0.5), 1, 1, color="0.75" if m == "×" else "mistyrose"))
            ax.text(j, i, m, ha="center", va="center", color="tab:red", fontsize=13, fontweight="bold")
            if words[(i, j)]:
                ax.text(j, i + 0.3, words[(i, j)], ha="center", va="center", color="tab:red", fontsize=6)
    if data.size <= 200 and norm is not None:
        for i, j in zip(*np.nonzero(np.isfinite(data) & (data > 0))):
            dark = norm(data[i, j]) < 0.6  # viridis: light text on the dark end
            ax.text(j, i, f"{data[i, j]:.2g}", ha="center", va="center", fontsize=7, color="white" if dark else "black")
    if norm is not None:
        fig.colorbar(im, ax=ax, label="worst post-fault RMS [m]")
    _label_grid(ax, xlabels, ylabels, xlab, ylab)
    ax.set_title("Worst post-fault RMS (×: stopped early, !: failed)", fontsize=10)
    return save(fig, path)


def _label_grid(ax, xlabels: list[str], ylabels: list[str], xlab: str, ylab: str) -> None:
    """Ticks and axis names of a map over two axes (long value lists slanted)."""
    slant = len(xlabels) > 4
    ax.set_xticks(range(len(xlabels)), xlabels, rotation=45 if slant else 0, ha="right" if slant else "center")
    ax.set_yticks(range(len(ylabels)), ylabels)
    ax.set_xlabel(xlab)
    ax.set_ylabel(ylab)


def _group_axis(axes: list[AxisInfo]) -> int | None:
    """The axis whose values are the curves: a ``controller.name`` axis, else the second axis (up to 8 values)."""
    for k, a in enumerate(axes[1:], start=1):
        if "controller.name" in a.paths:
            return k
    return 1 if len(axes) > 1 and len(axes[1].settings) <= 8 else None


def curves_figure(axes: list[AxisInfo], points: list[Point], rows: list[dict], path: Path) -> Path:
    """Worst post-fault RMS against the first axis, one line per value of the group axis; × on top = diverged."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5))
    if not axes:
        ax.text(0.5, 0.5, "no axes: one point", ha="center", va="center", transform=ax.transAxes)
        return save(fig, path)
    g = _group_axis(axes)
    first = axes[0]
    xs = first.numeric if first.numeric is not None else list(range(len(first.settings)))
    cells = group_cells({r["index"]: r for r in rows}, points, 0, g)
    n_groups = len(axes[g].settings) if g is not None else 1
    top = ax.get_xaxis_transform()
    plotted = False
    for j in range(n_groups):
        label = axes[g].labels[j] if g is not None else "worst over all points"
        colour = CONTROLLER_COLOURS.get(label) if g is not None and "controller.name" in axes[g].paths else None
        x_ok, y_ok, x_div = [], [], []
        for i, x in enumerate(xs):
            kind, value = cell_verdict(cells.get((i, j), []))
            if kind == "value" and value > 0:
                x_ok.append(x)
                y_ok.append(value)
            elif kind == "div":
                x_div.append(x)
        (line,) = ax.plot(x_ok, y_ok, marker="o", ms=4, lw=1.2, color=colour, label=label)
        # stacked, so that two curves diverging at the same x both show
        ax.plot(x_div, np.full(len(x_div), 0.96 - 0.04 * j), "x", color=line.get_color(), ms=8, mew=2, transform=top)
        plotted = plotted or bool(y_ok)
    if plotted:
        ax.set_yscale("log")
    if first.numeric is None:
        ax.set_xticks(xs, first.labels, rotation=30, ha="right")
    ax.set_xlabel(first.label)
    ax.set_ylabel("worst post-fault RMS error [m]")
    ax.set_title("Worst post-fault RMS (× on top: stopped early)" + (f"; lines: {axes[g].label}" if g is not None else ""), fontsize=10)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8, loc="best")
    return save(fig, path)


def divergence_figure(axes: list[AxisInfo], points: list[Point], rows: list[dict], path: Path) -> Path:
    """The fraction of points stopped early per cell of the first two axes (text: stopped/finished,
    the earliest stop time and how they stopped; ! = a point failed)."""
    import matplotlib.pyplot as plt

    cells, ylabels, xlabels, ylab, xlab = matrix(axes, points, rows)
    frac = np.full((len(ylabels), len(xlabels)), np.nan)
    fig, ax = plt.subplots(figsize=(max(4.5, 0.7 * len(xlabels) + 2.5), max(3.0, 0.45 * len(ylabels) + 1.5)))
    for (i, j), rs in cells.items():
        finished = [r for r in rs if r["status"] != "failed"]
        n_div = sum(r["status"] == "diverged" for r in finished)
        if finished:
            frac[i, j] = n_div / len(finished)
        text = f"{n_div}/{len(finished)}" + ("!" if len(finished) < len(rs) else "")
        times = [r["diverged_at_s"] for r in finished if r["status"] == "diverged" and r.get("diverged_at_s") is not None]
        if times:
            text += f"\nfrom {min(times):.3g} s\n{stop_words(finished)}"
        dark = finished and n_div / len(finished) > 0.5
        ax.text(j, i, text, ha="center", va="center", fontsize=7, color="white" if dark else "black")
    im = ax.imshow(np.ma.masked_invalid(frac), cmap="Reds", vmin=0.0, vmax=1.0, aspect="auto", origin="upper")
    fig.colorbar(im, ax=ax, label="fraction stopped early")
    _label_grid(ax, xlabels, ylabels, xlab, ylab)
    ax.set_title("Points stopped early (stopped/finished, earliest time, how; !: a point failed)", fontsize=10)
    return save(fig, path)
