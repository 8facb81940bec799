"""A notebook-style script: a four-quadrotor square built as a dict, flown with the Python API,
one of its errors plotted.  Run it from the repository's root: ``python examples/notebook.py``.

Each block below is what a notebook cell would hold.
"""

from __future__ import annotations

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

import quadsim.api as qs  # noqa: E402


def square_scenario(duration: float = 10.0, controller: str = "realloc") -> dict:
    """Four quadrotors on a 3 m square around a leader flying at 1 m/s along x; rotor 1 of quadrotor 2 at 50 %."""
    return {
        "name": "square",
        "duration": duration,
        "team": {"initial_positions": [[2, 2, 1], [-2, 2, 1], [-2, -2, 1], [2, -2, 1]]},
        "leader": {"initial_state": [0, 0, 1.5, 1.0, 0, 0]},
        "graph": {
            "adjacency": [[0, 0, 0, 1], [1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0]],  # a ring: i hears i − 1
            "pin_gains": [1, 0, 0, 0],
        },
        "formation": {"offsets": [[1.5, 1.5, 0], [-1.5, 1.5, 0], [-1.5, -1.5, 0], [1.5, -1.5, 0]]},
        "observer": {"initial_state": "own_offset"},
        "controller": {"name": controller, "policy": "model"},  # the model's LQR: nothing to learn in a notebook
        "faults": [{"quad": 2, "rotor": 1, "effectiveness": 0.5, "time": 4.0}],
    }


def main(out: Path = Path("runs/notebook"), duration: float = 10.0) -> Path:
    # cell 1: a scenario from a dict (every field not given keeps its default)
    scenario = qs.load(square_scenario(duration))

    # cell 2: fly it; nothing is written
    run = qs.run(scenario)
    print("post-fault RMS per quadrotor [m]:", run.metrics["rms_error_post_fault_m"])

    # cell 3: plot quadrotor 2's formation error
    err = run.formation_error()
    fig, ax = plt.subplots(figsize=(6, 3))
    ax.semilogy(run.log["t"], err[:, 1])
    ax.axvline(4.0, color="0.3", ls="--", label="fault")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("quad 2 error [m]")
    ax.legend()
    out.mkdir(parents=True, exist_ok=True)
    fig.savefig(out / "quad2_error.png", dpi=100, bbox_inches="tight")
    plt.close(fig)

    # cell 4: keep it as a normal run folder (what `quadsim run` writes; `quadsim render` works on it)
    run.write(out / "run")
    return out


if __name__ == "__main__":
    main(*(Path(a) for a in sys.argv[1:2]))
