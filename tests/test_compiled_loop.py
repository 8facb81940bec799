"""The compiled loop (``quadsim.sim.compiled_loop``) flies the very steps of the Python loop.

The Python loop is the reference: each of its pieces is checked elsewhere against numpy, scipy
and MuJoCo (the chains in test_formation_kernels, the rotor forces against ``mj_applyFT`` and
the actuators, the measurement against scipy's rotations).  The compiled loop calls the same
kernels in the same order on the same numbers and MuJoCo's own ``mj_step``, so the two logs must
agree to the last bit (``np.array_equal``, NaN where NaN), and a run that stops must stop at the
same step for the same reason.  Each case below drives one of the paths where the compiled loop
hands back to Python: a fault event inside or at the end of an attitude step's physics, the
fault-aware allocation's fallback, a failed screen, a divergence, a non-finite command.
"""

import dataclasses

import numpy as np
import pytest
from conftest import REPO

from quadsim.assembly import build
from quadsim.assembly.spec import run_spec
from quadsim.run import resolve_policies
from quadsim.scenario import load_scenario
from quadsim.sim.compiled_loop import _fly, why_not_compiled
from quadsim.sim.loop import fly_loop
from quadsim.sim.plants.base import screen_limits


def fly(scenario, compiled, tweak=None, policies=None):
    """Fly ``scenario`` with one loop; ``tweak(plant, controller)`` may change both before the run."""
    controller = build.build_controller(run_spec(scenario), policies or resolve_policies(scenario))
    plant = build.build_plant(run_spec(scenario))
    if tweak is not None:
        tweak(plant, controller)
    return fly_loop(
        plant, controller, build.build_leader(run_spec(scenario)), build.initial_state(run_spec(scenario)), scenario.offsets(),
        scenario.duration, 1.0 / scenario.rates.attitude, scenario.steps_per_attitude(), compiled=compiled,
    )  # fmt: skip


def assert_same_run(scenario, tweak=None):
    """Both loops on ``scenario``: the compiled one really flew, and the logs and endings are identical."""
    policies = resolve_policies(scenario)
    python, fast = fly(scenario, False, tweak, policies), fly(scenario, True, tweak, policies)
    assert (python.loop, fast.loop) == ("python", "compiled")
    assert python.log.keys() == fast.log.keys()
    differ = [key for key in python.log if not np.array_equal(python.log[key], fast.log[key], equal_nan=True)]
    assert not differ, differ
    assert python.divergence == fast.divergence
    return fast


@pytest.mark.parametrize("controller", ["model_based", "nominal", "ftc", "ftc_practical", "realloc"])
def test_the_paper_scenario_flies_the_same_steps(load_paper, controller):
    """The site actuators, the dense observer, the paper's faults at 4 s (the end of a step's physics).
    Without compensation, and with the paper's own laws, the team diverges after the faults:
    the compiled loop stops at the same step with the same message."""
    result = assert_same_run(load_paper(f"controller.name={controller}", "duration=6"))
    assert result.log["t"][-1] > 4.0
    if controller in ("model_based", "nominal", "ftc"):
        assert result.divergence is not None and result.divergence.time > 4.0
    else:
        assert result.divergence is None


def test_rotor_forces_and_a_fault_inside_a_steps_physics(load_paper):
    """The rotor forces, a fault at a physics step inside an attitude step (plant.step applies it there)."""
    s = load_paper(
        "controller.name=realloc", "physics.actuation=forces", "duration=3",
        "faults=[{quad: 2, rotor: 3, effectiveness: 0.4, time: 1.003}, {quad: 1, rotor: 1, effectiveness: 0.7, time: 2.0}]",
    )  # fmt: skip
    assert round(1.003 / s.physics.timestep) % s.steps_per_attitude() != 0
    result = assert_same_run(s)
    assert result.divergence is None and (result.log["effectiveness"][-1, 1, 2] == 0.4)


def test_a_hundred_on_a_sparse_graph(tmp_path):
    """swarm100: the rotor forces, the factored observer, realloc, faults on ten of them."""
    s = load_scenario(REPO / "scenarios" / "swarm100.yaml", ["duration=4.5"])
    result = assert_same_run(s)
    assert result.divergence is None and (result.log["effectiveness"][-1] < 1).sum() == 10


def test_the_fallback_of_the_fault_aware_allocation(load_paper):
    """A rotor range cut to 1.3 × hover makes the attainable case fail at many steps (each time
    the loop allocates in Python, as the controller does): still the same log."""
    from quadsim.controllers import formation

    calls = []
    original = formation.CompiledPlan.fallback_allocation

    def counted(plan):
        calls.append(1)
        return original(plan)

    def narrow(plant, controller):
        e = controller.config.effectiveness
        hover = float(np.mean(controller.config.hover_command)) / 4
        controller.config.effectiveness = dataclasses.replace(e, rotor_range=(e.rotor_range[0], 1.3 * hover))

    s = load_paper("controller.name=realloc", "duration=4.5")
    formation.CompiledPlan.fallback_allocation = counted
    try:
        assert_same_run(s, narrow)
    finally:
        formation.CompiledPlan.fallback_allocation = original
    assert len(calls) > 50


def test_a_screen_that_fails_where_the_exact_test_passes(load_paper):
    """A screen of 0.5 m per position component fails at nearly every step; the plant's exact
    test (the sane bounds) passes each time, and both loops fly on."""

    def strict(plant, controller):
        plant._screen = screen_limits(0.5 * np.sqrt(3.0), 1e3, 1e3)

    result = assert_same_run(load_paper("controller.name=ftc_practical", "duration=1", "faults=[]"), strict)
    assert result.divergence is None and np.abs(result.log["p"]).max() > 0.5


@pytest.mark.parametrize("actuation", ["actuators", "forces"])
def test_a_wild_command_stops_both_at_the_same_step(load_paper, actuation):
    """An attitude policy offset of 1e20 saturates quadrotor 2's rotors (clipped to their range, as
    MuJoCo clips ``ctrl``): it spins up beyond the sane rate within two steps, on either rotor path."""

    def wild(plant, controller):
        controller.config.attitude_policy._const[1, 0] = 1e20

    result = assert_same_run(load_paper("controller.name=model_based", f"physics.actuation={actuation}", "duration=1", "faults=[]"), wild)
    assert result.divergence is not None and result.divergence.quad == 1 and result.divergence.time <= 0.01


def test_a_nan_command_is_named_by_both(load_paper):
    """A NaN command stops both loops at the first step, the same log and the same reason naming the quadrotor."""

    def nan(plant, controller):
        controller.config.attitude_policy._const[2, 1] = np.nan

    result = assert_same_run(load_paper("controller.name=model_based", "duration=1", "faults=[]"), nan)
    stop = result.divergence
    assert stop.kind == "controller_error" and stop.quad == 2 and "quadrotor 3" in stop.message and result.log["t"].size == 1


def test_what_the_compiled_loop_leaves_to_python(load_paper):
    """The paper plant, the physics effects, contacts: the Python loop, and the reason."""
    cases = {
        "plant=paper": "the plant is",
        "physics.effects.motor_lag.enabled=true": "physics effects",
        "physics.contacts=true": "contacts",
    }
    for override, reason in cases.items():
        s = load_paper("controller.name=model_based", "faults=[]", "duration=0.05", override)
        plant, controller = build.build_plant(run_spec(s)), build.build_controller(run_spec(s), resolve_policies(s))
        assert reason in why_not_compiled(plant, controller)
        assert fly(s, True).loop == "python"


def test_one_compilation_serves_every_controller_and_rotor_path(load_paper):
    """Empty stand-ins give every argument one type: with and without the estimator, actuators or
    forces, dense, factored or networked observer, numba compiles the loop once."""
    network = ("network={rate: 50.0, latency: 0.02}",)
    for overrides in (
        ("controller.name=realloc",),
        ("controller.name=ftc", "physics.actuation=forces"),
        ("controller.name=realloc", *network),
    ):
        assert fly(load_paper(*overrides, "duration=0.1", "faults=[]"), True).loop == "compiled"
    assert len(_fly.signatures) == 1, _fly.signatures


def test_the_controller_is_handed_back_as_the_python_loop_leaves_it(load_paper):
    """After a run, the controller's step count, estimator count and signals are the Python loop's
    (the compiled loop flies the controller's own plan; :meth:`CompiledPlan.finish` hands back the rest)."""
    s = load_paper("controller.name=realloc", "duration=0.5", "faults=[]")
    policies, spec = resolve_policies(s), run_spec(s)
    after = []
    for compiled in (False, True):
        controller = build.build_controller(spec, policies)
        result = fly_loop(
            build.build_plant(spec), controller, build.build_leader(spec), build.initial_state(spec), s.offsets(), s.duration,
            1.0 / s.rates.attitude, s.steps_per_attitude(), compiled=compiled,
        )  # fmt: skip
        signals = {key: np.array(value, dtype=float) for key, value in controller.signals.items()}
        after.append((result.loop, controller.k, controller.estimator.samples, signals))
    (python, k0, n0, s0), (fast, k1, n1, s1) = after
    assert (python, fast) == ("python", "compiled") and (k0, n0) == (k1, n1)
    assert s0.keys() == s1.keys()
    for key in s0:
        np.testing.assert_array_equal(s0[key], s1[key], err_msg=key)
