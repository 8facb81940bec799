"""A run stops early for a crash, a flip, a lost vehicle or a failing controller (issue 24).

The safety rule (quadsim.sim.safety) stops the same sample in the Python and the compiled loop;
a plug-in that rolls over stops "flipped" or "crashed" with exit 3; one that returns NaN or
raises at a set time stops "controller_error" with its log written up to that step; a plug-in's
extra signals reach log.npz as ``plugin.<name>``.
"""

from __future__ import annotations

import json
import textwrap

import numpy as np
import pytest

import quadsim.api as qs
from quadsim.assembly.spec import run_spec
from quadsim.cli import main
from quadsim.run import fly
from quadsim.sim.log import read_log
from quadsim.sim.recorder import LogRecorder
from quadsim.sim.safety import SafetyLimits, SafetyRule

PLUGINS = '''
import numpy as np


class Hover:
    def __init__(self, context):
        self.n = context.n_quads
        self.per_rotor = context.airframe.hover_command_per_rotor
        self.signals = {}

    def reset(self):
        pass

    def commands(self, t):
        return np.full((self.n, 4), self.per_rotor)

    def step(self, t, meas, leader_state):
        return self.commands(t)


class Roll(Hover):
    """A constant roll torque on quadrotor 1 (rotor 2 pushes harder than rotor 4): it rolls over."""

    def commands(self, t):
        out = np.full((self.n, 4), self.per_rotor)
        out[0, 1] *= 1.3
        out[0, 3] *= 0.7
        return out


class Sink(Hover):
    def commands(self, t):
        return np.full((self.n, 4), 0.9 * self.per_rotor)


class NaNAt(Hover):
    def commands(self, t):
        out = np.full((self.n, 4), self.per_rotor)
        if t >= 0.3:
            out[2, 1] = np.nan
        return out


class RaisesAt(Hover):
    def commands(self, t):
        if t >= 0.3:
            raise ZeroDivisionError("the rate integrator divided by zero")
        return np.full((self.n, 4), self.per_rotor)


class Extra(Hover):
    def step(self, t, meas, leader_state):
        self.signals = {"u_p": np.zeros((self.n, 3)), "rate_integrator": meas.body_rate * t, "gain": 2.0}
        return self.commands(t)
'''


@pytest.fixture
def plugins(tmp_path, monkeypatch):
    """A module of plug-ins, importable as ``stop_plugins`` from the working folder."""
    (tmp_path / "stop_plugins.py").write_text(textwrap.dedent(PLUGINS))
    monkeypatch.chdir(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))
    return tmp_path


def _run_cli(tmp_path, name, *sets):
    out = tmp_path / name
    args = ["run", "paper_triangle", "--out", str(out), "--quiet", "--set", f"controller.name=stop_plugins:{name}", "--set", "faults=[]"]
    for s in sets:
        args += ["--set", s]
    code = main(args)
    return code, out, json.loads((out / "metrics.json").read_text())


def test_a_plugin_that_rolls_over_stops_with_exit_3(plugins, capsys):
    code, out, m = _run_cli(plugins, "Roll", "duration=6")
    assert code == 3 and m["diverged"] and m["stop_kind"] in ("flipped", "crashed")
    assert m["diverged_quad"] == 1 and m["simulated_s"] < 3.0
    assert m["stop_kind"] + ":" in m["divergence_reason"]
    log = np.load(out / "log.npz")
    assert log["t"][-1] == pytest.approx(m["diverged_at_s"])
    assert m["stop_kind"].upper() in capsys.readouterr().out


def test_the_floor_counts_with_contacts_off(plugins):
    """Each rotor at the airframe's hover command holds the F450 (statics); 90 % of it sinks the team through
    the floor of a world without contacts, and it crashes."""
    start = "team.initial_positions=[[0,0,1],[1,0,1],[0,1,1]]"
    code, out, m = _run_cli(plugins, "Hover", "duration=2", "airframe=models/f450/f450.xml", start)
    assert code == 0 and not m["diverged"] and m["stop_kind"] is None
    assert np.abs(np.load(out / "log.npz")["p"][:, :, 2] - 1.0).max() < 1e-6  # thrust 4 k c_hover = m g: it stays
    code, out, m = _run_cli(plugins, "Sink", "duration=4", "airframe=models/f450/f450.xml", start)
    assert code == 3 and m["stop_kind"] == "crashed" and "below the floor's -0.5 m" in m["divergence_reason"]
    z = np.load(out / "log.npz")["p"][:, :, 2]
    assert z[-1].min() < -0.5 <= z[:-1].min()  # the sample it crossed the floor is the last


def test_a_plugin_that_returns_nan_stops_with_its_log(plugins):
    code, out, m = _run_cli(plugins, "NaNAt", "duration=2")
    assert code == 3 and m["stop_kind"] == "controller_error" and m["diverged_quad"] == 3
    assert "NaNAt" in m["divergence_reason"] and "t = 0.300 s" in m["divergence_reason"]
    log = np.load(out / "log.npz")
    assert log["t"][-1] == pytest.approx(0.3) and m["diverged_at_s"] == pytest.approx(0.3)
    assert np.isfinite(log["p"]).all() and np.isnan(log["rotor_cmd"][-1, 2, 1]) and np.isfinite(log["rotor_cmd"][:-1]).all()


def test_a_plugin_that_raises_stops_naming_the_exception(plugins):
    code, out, m = _run_cli(plugins, "RaisesAt", "duration=2")
    assert code == 3 and m["stop_kind"] == "controller_error" and m["diverged_quad"] is None
    assert "ZeroDivisionError: the rate integrator divided by zero" in m["divergence_reason"]
    assert "stop_plugins.py" in m["divergence_reason"]
    log = np.load(out / "log.npz")
    assert log["t"][-1] == pytest.approx(0.3) and np.isnan(log["rotor_cmd"][-1]).all()


def test_a_plugins_extra_signals_reach_the_log(plugins):
    code, out, m = _run_cli(plugins, "Extra", "duration=1")
    assert code == 0
    log = np.load(out / "log.npz")
    t = log["t"]
    assert log["plugin.rate_integrator"].shape == (t.size, 3, 3) and log["plugin.gain"].shape == (t.size,)
    assert np.allclose(log["plugin.gain"], 2.0) and "plugin.u_p" not in log.files
    assert np.array_equal(read_log(out / "log.npz")["plugin.rate_integrator"], log["plugin.rate_integrator"])


def _paper(*sets):
    return qs.load("paper_triangle", set=["controller.name=model_based", "duration=6", *sets])


@pytest.mark.parametrize(
    "sets, kind",
    [
        (["safety.tilt_hold=0.05"], "flipped"),  # the faults roll the LQR over before the state is untrustworthy
        (["safety.max_formation_error_m=3.0", "safety.max_tilt_deg=null"], "lost"),
        (["safety.max_speed_m_s=3.0"], "lost"),
    ],
)
def test_both_loops_stop_at_the_same_sample(sets, kind):
    scenario = _paper(*sets)
    fast, slow = fly(scenario, compiled=True), fly(scenario, compiled=False)
    assert fast.loop == "compiled" and slow.loop == "python"
    assert fast.stop_kind == slow.stop_kind == kind
    assert fast.divergence == slow.divergence
    assert fast.log.keys() == slow.log.keys()
    for key in fast.log:
        assert np.array_equal(fast.log[key], slow.log[key], equal_nan=True), key
    assert fast.log["t"][-1] == fast.divergence.time and fast.log["t"].size % 200 not in (0, 1)  # inside a compiled stretch


def test_the_default_rule_leaves_the_diverging_runs_alone():
    """model_based diverges after the paper's faults (D9); the safety rule does not stop it earlier."""
    run = fly(_paper())
    assert run.stop_kind == "diverged"
    off = fly(_paper("safety.floor_z=null", "safety.max_tilt_deg=null", "safety.max_formation_error_m=null", "safety.max_speed_m_s=null"))
    assert off.divergence == run.divergence and np.array_equal(off.log["p"], run.log["p"])


def test_the_tilt_must_hold():
    """A tilt beyond the limit for hold samples is not a flip; one sample more is."""
    n, rows = 2, 8
    recorder = LogRecorder(rows, n)
    log = recorder.log
    log["t"][:] = np.arange(rows) * 0.005
    log["p"][:], log["v"][:], log["euler"][:], log["leader"][:] = 1.0, 0.0, 0.0, 0.0
    log["euler"][2:5, 1, 0] = 2.0  # quadrotor 2 upside down for 3 samples
    offsets = np.ones((n, 3))
    assert SafetyRule(SafetyLimits(tilt_hold_steps=3), offsets, recorder).check_rows(0, rows - 1) is None
    k, stop = SafetyRule(SafetyLimits(tilt_hold_steps=2), offsets, recorder).check_rows(0, rows - 1)
    assert (k, stop.quad, stop.kind) == (4, 1, "flipped")
    rule = SafetyRule(SafetyLimits(tilt_hold_steps=2), offsets, recorder)  # row by row, as the Python loop reads it
    found = [rule.check_rows(r, r) for r in range(rows)]
    assert [f is not None for f in found] == [False] * 4 + [True] + [False] * 3 and found[4][1] == stop
    log["p"][6, 0, 2] = -0.6
    assert SafetyRule(SafetyLimits(), offsets, recorder).check_rows(5, 7)[1].kind == "crashed"
    log["v"][7, 1] = [0.0, 0.0, 25.0]
    assert SafetyRule(SafetyLimits(), offsets, recorder).check_rows(7, 7)[1].message == "lost: speed 25 m/s beyond 20 m/s"


def test_the_spec_reads_the_safety_section():
    spec = run_spec(_paper("safety.tilt_hold=0.25", "safety.max_tilt_deg=60"))
    assert spec.safety.tilt_hold_steps == 50 and spec.safety.max_tilt == pytest.approx(np.pi / 3)
    assert run_spec(_paper()).safety == SafetyLimits(floor_z=-0.5, max_tilt=np.pi / 2, tilt_hold_steps=100)
