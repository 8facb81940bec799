"""A networked run's report: its metrics (message ages, cut-off time) and its figure (message ages, observer errors).

Only a run with a ``network`` section has them (its log holds ``message_age``, ``message_links``:
:data:`quadsim.assembly.network_build.NETWORK_LOG_FIELDS`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from quadsim.assembly.network_build import run_cut_offs
from quadsim.assembly.spec import RunSpec
from quadsim.output.figures import new_figure, quad_colour, save
from quadsim.sim.partition import cut_off_seconds


def network_metrics(spec: RunSpec, log: dict[str, np.ndarray]) -> dict[str, Any]:
    """``{"network": …}`` for ``metrics.json`` ({} without a network): per link its mean and largest
    message age and the share of samples it held none; each cut-off interval; each quadrotor's time cut off."""
    if spec.network is None:
        return {}
    cuts = run_cut_offs(spec)
    ages = log["message_age"]
    held = np.isfinite(ages)
    mean = [float(a[h].mean()) if h.any() else None for a, h in zip(ages.T, held.T)]
    worst = [float(a[h].max()) if h.any() else None for a, h in zip(ages.T, held.T)]
    return {
        "network": {
            "links": log["message_links"].tolist(),
            "message_age_mean_s": mean,
            "message_age_max_s": worst,
            "no_message_fraction": [float(1.0 - h.mean()) for h in held.T],
            "cut_off": [{"quads": [q + 1 for q in c.quads], "from_s": c.start, "to_s": c.end} for c in cuts],
            "cut_off_s": cut_off_seconds(spec.n_quads, cuts),
        }
    }


def network_figure(log: dict[str, np.ndarray], path: Path, fault_times: list[float] = ()) -> Path:
    """Each link's message age (top) and each quadrotor's observer position error ‖p̂_ri − p_ri‖ (bottom, log scale)."""
    t, ages, links = log["t"], log["message_age"], log["message_links"]
    fig = new_figure((7, 6))
    top, bottom = fig.subplots(2, 1, sharex=True)
    for e, (j, i) in enumerate(links):
        colour = "0.2" if j == 0 else quad_colour(int(j) - 1)
        style = "-" if j == 0 else ("-", "--", ":", "-.")[e % 4]
        top.step(t, 1e3 * ages[:, e], where="post", color=colour, ls=style, lw=1.0, label=f"{'L' if j == 0 else j} → {i}")
    top.set_ylabel("message age [ms]")
    top.set_title("Network: age of the message each link holds; observer errors", y=1.0)
    if len(links) <= 12:
        top.legend(loc="upper right", fontsize=7, ncol=2)
    top.grid(alpha=0.3)
    err = np.linalg.norm(log["observer_error"][:, :, :3], axis=2)
    for q in range(err.shape[1]):
        bottom.semilogy(t, np.maximum(err[:, q], 1e-9), color=quad_colour(q), lw=1.0, label=f"quad {q + 1}")
    for ts in sorted(set(fault_times)):
        for ax in (top, bottom):
            ax.axvline(ts, color="0.25", ls="--", lw=0.9, alpha=0.8)
    bottom.set_ylabel("‖p̂_ri − p_ri‖ [m]")
    bottom.set_xlabel("t [s]")
    if err.shape[1] <= 12:
        bottom.legend(loc="upper right", fontsize=7)
    bottom.grid(alpha=0.3)
    fig.text(0.99, 0.005, "a sawtooth rises by one period per step and drops when a message arrives", ha="right", fontsize=7, alpha=0.7)
    return save(fig, path)
