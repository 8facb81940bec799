"""The figures of ``quadsim compare``: per plant, the formation errors of every controller and the
fault-bound estimates û_Δp (15), û_ΔΘ (23) of the compensated ones.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from quadsim.experiments.styles import COMPENSATED_STYLES, controller_colour, controller_style
from quadsim.output.figures import mark_faults, quad_colour, save  # also selects the Agg backend
from quadsim.output.metrics import formation_error

#: controllers with the additive compensation of (15), (23): the ones with û estimates to plot
WITH_BOUND_ESTIMATES = ("ftc", "ftc_practical", "ftc_realloc")


def errors_figure(plant: str, logs: dict[str, dict], stopped: dict[str, str], t_s: float | None, threshold: float, path: Path) -> Path:
    """Formation error norm per quadrotor (one subplot each), every controller overlaid, log y.

    ``stopped`` maps a controller whose run stopped early to how (``crashed``, …): a × where
    its log ends, labelled with that word.
    """
    n = next(iter(logs.values()))["p"].shape[1]
    fig, axes = plt.subplots(n, 1, figsize=(7, 1.9 * n + 0.8), sharex=True, squeeze=False)
    for i, ax in enumerate(axes[:, 0]):
        # the threshold first: a positive value for the log axis even when every error is exactly 0
        ax.axhline(threshold, color="0.5", ls=":", lw=0.9, label=f"{threshold:g} m")
        for controller, log in logs.items():
            err = formation_error(log)[:, i]
            style = {"color": controller_colour(controller), "ls": controller_style(controller), "lw": 1.1}
            # dashed model_based on top: with controller.policy = model it coincides with nominal
            ax.plot(log["t"], err, label=controller, zorder=3 if controller == "model_based" else 2, **style)
            if controller in stopped:
                ax.plot(log["t"][-1], err[-1], "x", color=style["color"], ms=8, mew=2)
                ax.annotate(
                    stopped[controller],
                    (log["t"][-1], err[-1]),
                    xytext=(4, 4),
                    textcoords="offset points",
                    fontsize=6,
                    color=style["color"],
                )
        ax.set_yscale("log")
        mark_faults(ax, [] if t_s is None else [t_s])
        ax.set_ylabel(f"quad {i + 1}\n$\\|p_i - p_0 - \\delta_i\\|$ [m]", color=quad_colour(i))
        ax.grid(alpha=0.3, which="both")
    axes[0, 0].legend(loc="upper right", fontsize=7, ncol=3)
    axes[0, 0].set_title(
        f"Formation errors on the {plant} plant (×: the run stopped there: diverged, crashed, flipped, lost or controller error)"
    )
    axes[-1, 0].set_xlabel("t [s]")
    return save(fig, path)


ESTIMATORS = (
    ("u_hat_position", "\\hat u_{\\Delta p}", ("x", "y", "z")),
    ("u_hat_attitude", "\\hat u_{\\Delta\\Theta}", ("\\phi", "\\theta", "\\psi")),
)


def estimators_figure(plant: str, logs: dict[str, dict], t_s: float | None, path: Path) -> Path:
    """Bound estimates û_Δp (15) and û_ΔΘ (23) of the compensated controllers per quadrotor.

    One column per input channel: logs hold ``(T, N, 3)`` (the paper's single û repeated).
    """
    n_channels = next(iter(logs.values()))["u_hat_position"].shape[2]
    fig, axes = plt.subplots(2, n_channels, figsize=(4 + 3 * n_channels, 5), sharex=True, squeeze=False)
    for row, (key, symbol, channels) in zip(axes, ESTIMATORS):
        for controller, log in logs.items():
            u_hat = log[key]
            for i in range(u_hat.shape[1]):
                style = {"color": quad_colour(i), "ls": COMPENSATED_STYLES[controller], "lw": 1.1}
                for ax, u in zip(row, np.moveaxis(u_hat[:, i], 1, 0)):
                    ax.plot(log["t"], u, label=f"quad {i + 1}, {controller}", **style)
        for ax, channel in zip(row, channels):
            mark_faults(ax, [] if t_s is None else [t_s])
            ax.set_ylabel(f"${symbol}$" + (f" (${channel}$)" if n_channels > 1 else ""))
            ax.grid(alpha=0.3)
    axes[0, 0].legend(loc="upper left", fontsize=7, ncol=2)
    fig.suptitle(f"Fault-bound estimators on the {plant} plant")
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    return save(fig, path)


def plant_figures(
    plant: str, logs: dict[str, dict], stopped: dict[str, str], t_s: float | None, out_dir: Path, threshold: float
) -> list[Path]:
    """The figures of one plant in ``out_dir/figures/``: the errors, and the bound estimates of the
    compensated controllers that flew (none without a log)."""
    if not logs:
        return []
    paths = [errors_figure(plant, logs, stopped, t_s, threshold, out_dir / "figures" / f"errors_{plant}.png")]
    compensated = {c: log for c, log in logs.items() if c in WITH_BOUND_ESTIMATES}
    if compensated:
        paths.append(estimators_figure(plant, compensated, t_s, out_dir / "figures" / f"estimators_{plant}.png"))
    return paths
