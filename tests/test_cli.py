"""The command line, in-process through ``quadsim.cli.main`` (and once as a real process).

Exit codes (cli.py): 0 success, 2 bad input with nothing written, 3 diverged (outputs
written and marked).  Metrics are recomputed here from ``log.npz`` against the true
reference ``p_0(0) + dp_0 t + δ_i`` (δ_i of docs/decisions.md E6).
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest
import yaml

from quadsim.cli import main
from quadsim.scenario import load_scenario
from quadsim.sim.controller import OPTIONAL_SIGNALS
from quadsim.sim.log import LOG_FIELDS, read_log

REPO = Path(__file__).resolve().parent.parent
PAPER = str(REPO / "scenarios" / "paper_triangle.yaml")
E6 = np.array([[1.5, 1.0, 0.0], [-1.5, 1.75, 0.0], [0.0, -2.75, 0.0]])
REQUIRED_METRICS = (
    "scenario plant controller duration_s diverged diverged_at_s diverged_quad fault_time_s "
    "formation_error_at_fault_m rms_error_post_fault_m max_error_post_fault_m observer_error_final "
    "wall_time_s real_time_factor"
).split()
T_S = 0.25  # fault time of the good run: early, while the observer still errs by ~1e-2 m
GOOD = [
    "--quiet",
    "--set",
    "controller.policy=model",
    "--set",
    "duration=3",
    "--set",
    f"faults=[{{quad: 1, rotor: 1, effectiveness: 0.8, time: {T_S}}}]",
]
DIVERGING = [
    "--quiet",
    "--set",
    "controller.name=model_based",
    "--set",
    "duration=3",
    "--set",
    "faults=[{quad: 2, rotor: 1, effectiveness: 0.05, time: 0.5}]",
]


def true_reference(t, leader0):
    x0 = np.asarray(leader0, float)
    return x0[None, None, :3] + t[:, None, None] * x0[None, None, 3:] + E6[None]


# --- bad input ------------------------------------------------------------------------


@pytest.mark.parametrize(
    "mutate, overrides, field",
    [
        (lambda d: d["physics"].update(timstep=0.001), [], "physics.timstep"),
        (lambda d: d["faults"][0].update(effectiveness=1.5), [], "faults.1.effectiveness"),
        (None, ["--set", "graph.pin_gains=[0, 0, 0]"], "graph"),
        (None, ["--set", "rates.attitude=300"], "rates.attitude"),
    ],
)
def test_bad_scenario_exits_2_and_writes_nothing(tmp_path, capsys, paper_raw, write_scenario, mutate, overrides, field):
    if mutate:
        mutate(paper_raw)
    path = write_scenario(paper_raw)
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out), "--quiet", *overrides]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err  # one message
    assert str(path) in err and field in err, err
    assert not out.exists() or not any(out.iterdir())


def test_missing_scenario_file_exits_2(tmp_path, capsys):
    assert main(["run", str(tmp_path / "nope.yaml"), "--out", str(tmp_path / "out")]) == 2
    assert "nope.yaml" in capsys.readouterr().err and not (tmp_path / "out").exists()


def test_bad_input_exit_code_of_the_process(tmp_path):
    out = tmp_path / "out"
    proc = subprocess.run(
        [sys.executable, "-m", "quadsim.cli", "run", PAPER, "--out", str(out), "--set", "plant=gazebo"],
        capture_output=True,
        text=True,
        cwd=REPO,
        timeout=120,
    )
    assert proc.returncode == 2, proc.stderr
    assert "plant" in proc.stderr and PAPER in proc.stderr and not out.exists()


def test_singular_input_weight_exits_2(tmp_path, capsys):
    out = tmp_path / "out"
    rc = main(
        [
            "run",
            PAPER,
            "--out",
            str(out),
            "--quiet",
            "--set",
            "controller.policy=model",
            "--set",
            "duration=1",
            "--set",
            "faults=[]",
            "--set",
            "controller.position.R=[0, 1, 1]",
        ]
    )
    assert rc == 2 and "controller.position.R" in capsys.readouterr().err and not out.exists()


# --- a good run -------------------------------------------------------------------------


@pytest.fixture(scope="module")
def good_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("good") / "run"
    rc = main(["run", PAPER, "--out", str(out), *GOOD])
    scenario = load_scenario(PAPER, [a for a in GOOD if a not in ("--quiet", "--set")])
    return rc, out, scenario


def test_good_run_exit_code_and_files(good_run):
    rc, out, _ = good_run
    assert rc == 0
    for name in ("scenario.yaml", "team.xml", "log.npz", "metrics.json"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    pngs = sorted((out / "figures").glob("*.png"))
    assert pngs
    for png in pngs:
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", png


def test_no_figures_writes_everything_but_figures(tmp_path):
    out = tmp_path / "run"
    assert main(["run", PAPER, "--out", str(out), "--no-figures", *GOOD]) == 0
    assert (out / "log.npz").is_file() and (out / "metrics.json").is_file()
    assert not list(out.glob("figures/*.png"))


def test_warmup_is_a_command():
    from quadsim.cli import build_parser

    args = build_parser().parse_args(["warmup"])
    assert args.func.__name__ == "cmd_warmup" and args.scenario == "paper_triangle"


def test_written_scenario_reloads_equal(good_run):
    _, out, scenario = good_run
    again = load_scenario(out / "scenario.yaml")
    assert again.resolved() == scenario.resolved()
    written = yaml.safe_load((out / "scenario.yaml").read_text())["formation"]["offsets"]
    np.testing.assert_allclose(written, E6, atol=1e-12)  # δ_i resolved in the file (lstsq round-off)


def test_written_team_xml_loads(good_run):
    _, out, scenario = good_run
    model = mujoco.MjModel.from_xml_string((out / "team.xml").read_text())
    assert (model.nq, model.nu) == (7 * scenario.n_quads, 4 * scenario.n_quads)


def test_read_log_gives_the_written_arrays_and_refuses_what_is_not_a_log(good_run, tmp_path):
    _, out, _ = good_run
    log = read_log(out / "log.npz")
    with np.load(out / "log.npz") as written:
        assert set(log) == set(written.files)
        for key in written.files:
            np.testing.assert_array_equal(log[key], written[key], err_msg=key)
    damaged = tmp_path / "damaged.npz"
    damaged.write_bytes((out / "log.npz").read_bytes()[:200])
    with pytest.raises(ValueError, match="not a readable log"):
        read_log(damaged)
    partial = tmp_path / "partial.npz"
    np.savez(partial, **{k: v for k, v in log.items() if k != "p_ref"})
    with pytest.raises(ValueError, match="missing p_ref"):
        read_log(partial)


def test_log_has_every_documented_field_and_shape(good_run):
    _, out, scenario = good_run
    log = np.load(out / "log.npz")
    assert set(log.files) == set(LOG_FIELDS)
    T = log["t"].size
    assert T == round(scenario.duration * scenario.rates.attitude) + 1
    np.testing.assert_allclose(log["t"], np.arange(T) / scenario.rates.attitude, atol=1e-12)
    sizes = {"T": T, "N": scenario.n_quads}
    for key, (shape, _, _) in LOG_FIELDS.items():
        expected = tuple(sizes[d] if d in sizes else int(d) for d in shape.strip("()").replace(" ", "").split(",") if d)
        assert log[key].shape == expected, (key, log[key].shape, shape)
        if key in OPTIONAL_SIGNALS:  # NaN by definition for a controller without an estimator
            assert np.isnan(log[key]).all(), key
        else:
            assert np.isfinite(log[key]).all(), key


def test_metrics_are_against_the_true_reference(good_run):
    _, out, scenario = good_run
    m = json.loads((out / "metrics.json").read_text())
    assert set(REQUIRED_METRICS) <= set(m)
    assert (m["scenario"], m["plant"], m["controller"], m["duration_s"]) == ("paper_triangle", "mujoco", "ftc", 3.0)
    assert (m["diverged"], m["diverged_at_s"], m["diverged_quad"], m["fault_time_s"]) == (False, None, None, T_S)
    assert m["wall_time_s"] > 0 and m["real_time_factor"] == pytest.approx(3.0 / m["wall_time_s"], rel=1e-9)

    log = np.load(out / "log.npz")
    t = log["t"]
    ref = true_reference(t, scenario.leader.initial_state)
    np.testing.assert_allclose(log["p_ref"], ref, atol=1e-12)
    err = np.linalg.norm(log["p"] - ref, axis=2)
    before = np.flatnonzero(t < T_S - 1e-9)[-1]  # last sample before the fault
    # recomputed in float64 from the same arrays: equal to round-off
    np.testing.assert_allclose(m["formation_error_at_fault_m"], err[before], rtol=1e-12)
    np.testing.assert_allclose(m["rms_error_post_fault_m"], np.sqrt((err[t >= T_S + 2 - 1e-9] ** 2).mean(axis=0)), rtol=1e-12)
    np.testing.assert_allclose(m["max_error_post_fault_m"], err[t >= T_S - 1e-9].max(axis=0), rtol=1e-12)
    np.testing.assert_allclose(m["observer_error_final"], np.linalg.norm(log["observer_error"][-1], axis=1), rtol=1e-12)
    # the observer's estimate is not the reference: at the fault it still errs by far more than
    # the 1e-12 agreement above, so metrics taken against p_ref_hat would have failed
    est = np.linalg.norm(log["p"] - log["p_ref_hat"], axis=2)
    assert np.abs(est[before] - err[before]).max() > 1e-6
    np.testing.assert_allclose(log["p_ref_hat"] - log["p_ref"], log["observer_error"][..., :3], atol=1e-12)


# --- a diverging run ----------------------------------------------------------------------


def test_diverging_run(tmp_path, capsys):
    out = tmp_path / "div"
    assert main(["run", PAPER, "--out", str(out), *DIVERGING]) == 3
    assert "DIVERGED" in capsys.readouterr().out
    m = json.loads((out / "metrics.json").read_text())
    log = np.load(out / "log.npz")
    t = log["t"]
    assert m["diverged"] is True
    assert m["diverged_quad"] == 2  # 1-based: the only faulted quadrotor (observers do not see plant states)
    assert 0.5 < m["diverged_at_s"] < 3.0
    # the log ends at the last trustworthy sample, one attitude period before the failing check
    assert t[-1] < m["diverged_at_s"] <= t[-1] + 0.005 + 1e-9
    assert {log[k].shape[0] for k in log.files} == {t.size}
    for key in set(log.files) - set(OPTIONAL_SIGNALS):
        assert np.isfinite(log[key]).all(), key
    assert m["simulated_s"] == pytest.approx(t[-1])


def test_broken_gl_stack_exits_4_with_what_to_install(tmp_path):
    """With MUJOCO_GL naming a backend whose library is missing, `import mujoco` itself fails
    inside PyOpenGL; the CLI says what to install and exits 4 instead of a traceback."""
    env = dict(os.environ, MUJOCO_GL="osmesa")
    env.pop("PYOPENGL_PLATFORM", None)  # let MUJOCO_GL choose, as in a fresh shell
    probe = subprocess.run([sys.executable, "-c", "import mujoco"], env=env, capture_output=True, timeout=60)
    if probe.returncode == 0:
        pytest.skip("this machine has OSMesa: the broken-GL case cannot be produced here")
    proc = subprocess.run(
        [sys.executable, "-m", "quadsim.cli", "render", str(tmp_path)], env=env, capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 4
    assert "libosmesa6" in proc.stderr and "Traceback" not in proc.stderr
