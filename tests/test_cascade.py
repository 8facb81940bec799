"""The cascade plug-in (examples/cascade.py): its mixer against the airframe's allocation, its hover
command against MuJoCo's statics, and a short flight in MuJoCo.

The mixer is the inverse of ``context.airframe.allocation`` (commands → torques and thrust), so
``allocation · mix(τ, T) = [τ; T]`` inside the rotors' range, to the round-off of a 4 × 4 solve
(``cond(A) · eps``); held against ``numpy.linalg.solve`` and for a layout turned 45° (an X frame),
which the paper's G_M does not describe.  At rest on its reference the cascade asks each rotor for
``m g / (4 k)``, and MuJoCo's forward dynamics give zero acceleration for that command.
"""

from __future__ import annotations

import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest

import quadsim.api as qs
from quadsim.assembly.plugin_context import context_of
from quadsim.assembly.spec import run_spec
from quadsim.sim.plants.base import TeamState

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # `examples` importable, as from the repository's root
from examples.cascade import PROFILES, Cascade, mix, mixer_matrix  # noqa: E402

AIRFRAMES = ["models/paper_quad/paper_quad.xml", "models/f450/f450.xml"]
NAME = "controller.name=examples.cascade:Cascade"


def context(airframe: str, *sets: str):
    spec = run_spec(qs.load("paper_triangle", set=[f"airframe={airframe}", NAME, *sets]))
    return spec, context_of(spec)


def x_layout(allocation: np.ndarray) -> np.ndarray:
    """The allocation of the same rotors turned 45° about z: torques about x, y mix two arms each."""
    c = np.cos(np.pi / 4)
    turn = np.array([[c, c, 0, 0], [-c, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]])
    return turn @ allocation


@pytest.mark.parametrize("airframe", AIRFRAMES)
def test_mixer_inverts_the_airframes_allocation(airframe):
    _, ctx = context(airframe)
    a = np.asarray(ctx.airframe.allocation)
    rng = np.random.default_rng(7)
    for alloc in (a, x_layout(a)):
        mixer = mixer_matrix(alloc)
        tol = np.linalg.cond(alloc) * 64 * np.finfo(float).eps  # a 4 × 4 inverse: a few eps, times the condition number
        assert np.allclose(mixer @ alloc, np.eye(4), rtol=0, atol=tol)
        hover = ctx.airframe.hover_command_per_rotor
        # wrenches around hover, small enough that no rotor leaves its range
        commands = hover * (1 + rng.uniform(-0.2, 0.2, (5, 4)))
        wrench = commands @ alloc.T
        out, saturated = mix(mixer, wrench[:, :3], wrench[:, 3], *ctx.airframe.rotor_range)
        assert not saturated.any()
        assert np.allclose(out, np.linalg.solve(alloc, wrench.T).T, rtol=tol, atol=0)
        assert np.allclose(out @ alloc.T, wrench, rtol=tol, atol=tol * np.abs(wrench).max())


def test_mixer_gives_up_yaw_first():
    """A yaw torque the range cannot make is cut down; roll, pitch and thrust are made exactly."""
    _, ctx = context(AIRFRAMES[1])
    a = np.asarray(ctx.airframe.allocation)
    low, high = ctx.airframe.rotor_range
    mixer = mixer_matrix(a)
    thrust = np.array([0.9 * 4 * high * ctx.airframe.thrust_coeff])  # 90 % of full thrust
    torque = np.array([[0.05, -0.03, 0.5]])  # N m: the yaw part alone would need rotors beyond full
    raw = mixer @ np.append(torque[0], thrust)
    assert raw.max() > high  # positive control: unmixed, it saturates
    out, saturated = mix(mixer, torque, thrust, low, high)
    made = a @ out[0]
    assert saturated[0] and low <= out.min() and out.max() <= high
    assert np.allclose(made[[0, 1, 3]], [0.05, -0.03, thrust[0]], rtol=1e-12, atol=1e-12)
    assert 0 < made[2] < 0.5
    with pytest.raises(ValueError, match="invertible"):
        mixer_matrix(np.ones((4, 4)))


@pytest.mark.parametrize("airframe", AIRFRAMES)
def test_hover_command_is_mujoco_statics(airframe):
    """At rest on its reference, level: m g / (4 k) on every rotor, and MuJoCo's qacc for it is zero."""
    spec, ctx = context(airframe)
    ctrl = Cascade(ctx)
    assert ctrl.gains == PROFILES[ctx.airframe.name]  # profile auto: the airframe's own gains
    ctrl.reset()
    n = ctx.n_quads
    p = np.array(spec.initial_p, dtype=float)
    ctrl.zeta = np.column_stack([p, np.zeros((n, 3))])  # reference at rest where the team is
    meas = TeamState(p, np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3)))
    commands = ctrl.step(0.0, meas, np.zeros(6))
    a = ctx.airframe
    expected = a.mass * a.gravity / (4 * a.thrust_coeff)
    np.testing.assert_allclose(commands, expected, rtol=1e-12)
    model = mujoco.MjModel.from_xml_path(str(spec.airframe_path))
    data = mujoco.MjData(model)
    data.ctrl[:] = commands[0]
    mujoco.mj_forward(model, data)
    # thrust = weight to round-off: |qacc| ~ g · 1e-12 at most (the command's relative error)
    np.testing.assert_allclose(data.qacc, 0.0, atol=1e-10)


def test_bad_params_are_refused():
    with pytest.raises(Exception, match="kp_rate"):
        Cascade.Params.model_validate({"kp_rate": -1.0})
    with pytest.raises(Exception, match="profile"):
        Cascade.Params.model_validate({"profile": "f451"})


@pytest.mark.parametrize("scenario", ["paper_triangle", "realistic_triangle"])
def test_flies_to_its_slot_in_mujoco(scenario):
    """3 s without faults from the paper's start, with the shipped gains: no stop, and the error shrinks.

    The team starts 0.9–1.8 m from its slots (peaks of the first second).  A converging loop takes
    every quadrotor's error over (2.5, 3] s below its mean over (1, 1.5] s, and the last one below a
    tenth of the peak: 0.09–0.18 m, which the sensor noise (1 cm) and the wind of realistic_triangle
    do not reach, while a loop that oscillates or has not converged stays above it.
    """
    run = qs.run(qs.load(scenario, set=[NAME, "plant=mujoco", "faults=[]", "duration=3.0"]))
    assert run.metrics.get("stop_kind") is None and not run.metrics["diverged"]
    err, t = run.formation_error(), run.log["t"]
    peak = err[t <= 1.0].max(axis=0)
    assert (peak > 0.5).all()  # positive control: there is an error to remove
    assert (err[t > 2.5].mean(axis=0) < err[(t > 1.0) & (t <= 1.5)].mean(axis=0)).all()
    assert (err[-1] < 0.1 * peak).all()
