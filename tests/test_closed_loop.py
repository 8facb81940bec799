"""End-to-end closed loop: formation accuracy on both plants, step-size independence,
determinism, and every scenario file stepped without a MuJoCo warning.

Formation errors are recomputed here from the logged positions against the true reference
``p_0(0) + dp_0 t + δ_i`` (constant-velocity leader, δ_i of docs/decisions.md E6), not taken from the
run's own metrics.
"""

import os
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest
import yaml

from quadsim.assembly import build
from quadsim.assembly.spec import run_spec
from quadsim.output.metrics import compute_metrics
from quadsim.run import fly, resolve_policies
from quadsim.scenario import load_scenario
from quadsim.sim.loop import fly_loop

REPO = Path(__file__).resolve().parent.parent
E6 = np.array([[1.5, 1.0, 0.0], [-1.5, 1.75, 0.0], [0.0, -2.75, 0.0]])
# The paper's faults (ρ = 0.1, 0.3, 0.1) make the plain model_based controller diverge at
# t ≈ 5 s (it has no compensation); the step-size test uses this milder fault instead.
MILD_FAULT = "faults=[{quad: 1, rotor: 1, effectiveness: 0.8, time: 4.0}]"


def true_formation_error(scenario, log):
    x0 = np.asarray(scenario.leader.initial_state)
    t = log["t"]
    ref = x0[None, None, :3] + t[:, None, None] * x0[None, None, 3:] + E6[None]
    return np.linalg.norm(log["p"] - ref, axis=2)  # (T, N)


def at(log, time):
    k = int(np.argmin(np.abs(log["t"] - time)))
    assert abs(log["t"][k] - time) < 1e-9
    return k


@pytest.mark.parametrize("plant", ["mujoco", "paper"])
def test_model_based_formation_accuracy(load_paper, plant):
    """Acceptance: ‖p − p_ref‖ < 5 cm at t = 4 s and < 1 cm at the end of the 20 s run, every quad."""
    s = load_paper(f"plant={plant}", "controller.name=model_based", "faults=[]")
    assert s.duration == 20.0
    result = fly(s)
    assert not result.diverged, result.divergence
    log = result.log
    assert log["t"][-1] == pytest.approx(20.0)
    err = true_formation_error(s, log)
    assert err[0].min() > 0.5  # it starts far from the formation (docs/paper-notes.md §4)
    assert (err[at(log, 4.0)] < 0.05).all(), err[at(log, 4.0)]
    assert (err[-1] < 0.01).all(), err[-1]
    # the logged reference is the true one
    np.testing.assert_allclose(np.linalg.norm(log["p"] - log["p_ref"], axis=2), err, atol=1e-9)


def test_halving_the_physics_step(load_paper):
    """Formation errors change by < 5 % or 1 mm (whichever is larger) when the step is halved."""
    metrics = {}
    for dt in (0.001, 0.0005):
        s = load_paper("controller.name=model_based", MILD_FAULT, f"physics.timestep={dt}", "duration=10")
        assert s.steps_per_attitude() == round(0.005 / dt)
        result = fly(s)
        assert not result.diverged, result.divergence
        metrics[dt] = compute_metrics(s, result)
    for key in ("formation_error_at_4s_m", "rms_error_post_fault_m", "max_error_post_fault_m"):
        a, b = np.array(metrics[0.001][key]), np.array(metrics[0.0005][key])
        assert (np.abs(a - b) <= np.maximum(0.05 * np.abs(b), 1e-3)).all(), (key, a, b)
    # the fault is felt: quadrotor 1's post-fault error is well above the others'
    rms = metrics[0.001]["rms_error_post_fault_m"]
    assert rms[0] > 10 * max(rms[1:])


@pytest.mark.parametrize("plant", ["mujoco", "paper"])
def test_two_runs_are_bitwise_identical(load_paper, plant):
    s = load_paper(f"plant={plant}", "controller.name=model_based", MILD_FAULT.replace("4.0", "0.5"), "duration=1.5")
    a, b = fly(s).log, fly(s).log
    assert a.keys() == b.keys()
    for key in a:
        assert a[key].shape == b[key].shape and a[key].tobytes() == b[key].tobytes(), key


ONE_RUN = """
import sys
import numpy as np
from quadsim.scenario import load_scenario
from quadsim.run import fly
s = load_scenario(sys.argv[1], sys.argv[3:])
np.savez(sys.argv[2], **fly(s).log)
"""


def test_one_blas_thread_or_many_the_same_numbers(tmp_path):
    """A process with one BLAS thread (as a Dask worker starts) flies the bits of one with every core.

    OpenBLAS may split a factorisation over threads and sum in another order: on an AMD EPYC
    scipy's ``expm`` of the observer matrix differed in its last bit, and the log by 1e-15 m,
    before the matrices of a run were built on one thread (``quadsim.sim.blas_threads``).
    """
    overrides = ["controller.policy=model", "controller.name=nominal", "duration=1", MILD_FAULT.replace("4.0", "0.2")]
    logs = []
    for threads in ("1", "2"):
        env = {**os.environ, "OPENBLAS_NUM_THREADS": threads, "OMP_NUM_THREADS": threads, "MUJOCO_GL": "egl"}
        out = tmp_path / f"log{threads}.npz"
        command = [sys.executable, "-c", ONE_RUN, str(REPO / "scenarios/paper_triangle.yaml"), str(out), *overrides]
        done = subprocess.run(command, env=env, capture_output=True, text=True)
        assert done.returncode == 0, done.stderr
        logs.append(np.load(out))
    assert logs[0].files == logs[1].files
    for key in logs[0].files:
        assert logs[0][key].tobytes() == logs[1][key].tobytes(), key


SCENARIOS = sorted((REPO / "scenarios").glob("*.yaml"))


def fly_short(s):
    plant = build.build_plant(run_spec(s))
    controller = build.build_controller(run_spec(s), resolve_policies(s))
    result = fly_loop(
        plant,
        controller,
        build.build_leader(run_spec(s)),
        build.initial_state(run_spec(s)),
        s.offsets(),
        s.duration,
        1.0 / s.rates.attitude,
        s.steps_per_attitude(),
    )
    warnings = {mujoco.mjtWarning(i).name: plant.data.warning[i].number for i in range(len(plant.data.warning))}
    return plant, result, warnings


@pytest.mark.parametrize("path", SCENARIOS, ids=[p.name for p in SCENARIOS])
def test_every_scenario_steps_without_mujoco_warnings(path):
    # 1 s of each scenario on MuJoCo, healthy ...
    s = load_scenario(path, ["controller.policy=model", "plant=mujoco", "duration=1.0", "faults=[]"])
    plant, result, warnings = fly_short(s)
    assert not result.diverged, result.divergence
    assert not any(warnings.values()), warnings
    assert plant.data.time == pytest.approx(1.0) and np.isfinite(result.log["p"]).all()
    # ... and with its faults, if any, moved to t = 0.5 s: no MuJoCo warning while it flies (the
    # controller may lose the vehicle — the plant's own sanity check then stops the run)
    n_faults = len((yaml.safe_load(path.read_text()) or {}).get("faults") or [])
    if n_faults:
        moved = [f"faults.{k + 1}.time=0.5" for k in range(n_faults)]  # list positions count from 1
        s = load_scenario(path, ["controller.policy=model", "plant=mujoco", "duration=1.0", *moved])
        plant, result, warnings = fly_short(s)
        assert not any(warnings.values()), warnings
        assert result.log["t"][-1] > 0.5 and (result.log["effectiveness"][-1] < 1).any()
