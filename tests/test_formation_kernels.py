"""The compiled chains of the formation controller (controllers/formation_kernels.py) against the numpy reference.

The reference is the documented maths: :func:`limit_thrust_vector`, :func:`exact_attitude_reference`,
:func:`paper_attitude_reference`, :func:`angles_near`, the :class:`Compensator` laws (checked
against (14)/(15) in tests/test_kernels.py) and :func:`allocate_with_effectiveness`; and the
controller's own numpy path (``fused=False``), flown side by side with the fused one.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from quadsim.controllers.allocation import G_M_INV, allocate
from quadsim.controllers.attitude_reference import exact_attitude_reference, limit_thrust_vector, paper_attitude_reference
from quadsim.controllers.formation import EffectivenessConfig, FormationConfig, FormationController
from quadsim.controllers.formation_kernels import attitude_chain, position_chain
from quadsim.controllers.formation_plan import AttitudeLaw, PositionLaw, PositionState, no_compensation
from quadsim.controllers.ftc import CompensatorConfig
from quadsim.controllers.observer import DistributedObserver
from quadsim.controllers.policy import PolynomialPolicy
from quadsim.controllers.tracking import angles_near

N, HOVER = 3, 9.81


@pytest.mark.parametrize("exact", [True, False])
@pytest.mark.parametrize("limit", [True, False])
def test_position_chain_is_limit_then_attitude_reference(exact, limit):
    rng = np.random.default_rng(3)
    max_tilt, low, high = 0.5, 2.0, 30.0
    for _ in range(50):
        u_req = rng.normal([0, 0, HOVER], [8.0, 8.0, 10.0], (N, 3))
        euler = rng.uniform([-0.6, -0.6, -np.pi], [0.6, 0.6, np.pi], (N, 3))
        hover = np.full(N, HOVER)
        const = u_req - hover[:, None] * [0, 0, 1]  # a constant policy: u* = u_req
        lin = np.zeros((N, 12, 3))
        state = PositionState(np.empty((N, 3)), np.empty(N), np.zeros((N, 3)), np.empty((N, 3)), np.empty(N, bool))
        u_p, u_z, ref, rate, limited = state[:5]
        comp, hat = no_compensation(N, 0.02)
        law = PositionLaw(
            lin, const, hover, np.zeros((N, 3)), True, comp, limit, low * np.cos(max_tilt), high, np.tan(max_tilt), high, exact,
            0.3, False, 0.0, 0.02,
        )  # fmt: skip
        position_chain(law, state, hat, rng.normal(size=(N, 3)), rng.normal(size=(N, 3)), rng.normal(size=(N, 6)), euler, 1.0, True)
        want, want_limited = limit_thrust_vector(u_req, max_tilt, low, high) if limit else (u_req, np.zeros(N, bool))
        np.testing.assert_allclose(u_p, want, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(limited, want_limited)
        uz, phi, theta = exact_attitude_reference(want, euler[:, 2]) if exact else paper_attitude_reference(want, euler)
        np.testing.assert_allclose(u_z, uz, rtol=1e-13, atol=1e-12)
        np.testing.assert_allclose(ref, np.stack([phi, theta, np.full(N, 0.3)], axis=1), rtol=0, atol=1e-12)
        np.testing.assert_array_equal(rate, 0.0)  # the first step


def test_attitude_chain_wraps_near_the_reference_then_allocates():
    rng = np.random.default_rng(4)
    gain = rng.normal(size=(N, 3, 12))
    policy = PolynomialPolicy.linear(gain, rng.normal(size=(N, 3)))
    for _ in range(50):
        euler = rng.uniform(-np.pi, np.pi, (N, 3))
        ref = rng.uniform(-3.2, 3.2, (N, 3))
        rate, ref_rate = rng.normal(size=(N, 3)), rng.normal(size=(N, 3))
        u_z = rng.uniform(5, 15, N)
        u_tau, commands = np.empty((N, 3)), np.empty((N, 4))
        comp, hat = no_compensation(N, 0.005)
        law = AttitudeLaw(policy._lin, policy._const, comp, True, G_M_INV, actuated=False, decay=0.0, velocity=False)
        attitude_chain(law, hat, u_tau, commands, np.zeros((N, 3)), np.zeros((N, 3)), euler, rate, ref, ref_rate, u_z, 1.0)
        X = np.concatenate([angles_near(euler, ref), rate, ref, ref_rate], axis=1)
        want = np.einsum("nmk,nk->nm", policy.gains(), -X) + policy._const
        np.testing.assert_allclose(u_tau, want, rtol=1e-13, atol=1e-12)
        np.testing.assert_allclose(commands, allocate(want, u_z), rtol=1e-13, atol=1e-12)


def _config(compensation: str, gravity: str, reference: str, limits: bool, realloc: str | None) -> FormationConfig:
    rng = np.random.default_rng(7)
    Kp = np.hstack([4 * np.eye(3), 3 * np.eye(3), -4 * np.eye(3), -3 * np.eye(3)])
    Ka = np.hstack([60 * np.eye(3), 12 * np.eye(3), -60 * np.eye(3), -12 * np.eye(3)])
    pos = PolynomialPolicy.linear(Kp + 0.1 * rng.normal(size=(N, 3, 12)), 0.1 * rng.normal(size=(N, 3)))
    att = PolynomialPolicy.linear(Ka + 0.5 * rng.normal(size=(N, 3, 12)), 0.01 * rng.normal(size=(N, 3)))
    comp = {
        "none": None,
        "paper": CompensatorConfig(k_sigma=0.1, u_hat0=0.1, sigma_rate=1.0),
        "practical": CompensatorConfig(k_sigma=2.0, u_hat0=0.1, mode="practical", sigma_floor=0.05, u_hat_max=3.0, per_channel=True),
        "signed": CompensatorConfig(k_sigma=5.0, u_hat0=0.0, mode="practical", per_channel=True, signed=True, leak=1e-3, u_hat_max=4.0),
    }[compensation]
    eff = None
    if realloc is not None:
        B = np.broadcast_to(np.vstack([np.ones(4) / 4, 10 * np.eye(4)[:3] @ np.linalg.inv(G_M_INV)]), (N, 4, 4)).copy()
        eff = EffectivenessConfig(B=B, offset=np.zeros((N, 4)), residual_std=np.full((N, 4), 0.05), rotor_range=(0.0, 6.0),
                                  reallocate=realloc == "reallocate")  # fmt: skip
    return FormationConfig(
        attitude_period=0.005, position_every=4, position_policy=pos, attitude_policy=att, hover_command=np.full(N, HOVER),
        r_position=np.array([1.0, 2.0, 0.5]), r_attitude=np.ones(3), position_compensation=comp, attitude_compensation=comp,
        gravity=gravity, attitude_reference=reference, yaw_reference=0.2, effectiveness=eff,
        max_tilt=0.4 if limits else None, max_tilt_rate=2.0 if limits else None, thrust_range=(1.0, 20.0) if limits else None,
    )  # fmt: skip


def _fly(config: FormationConfig, fused: bool, steps: int = 240) -> tuple[FormationController, list[np.ndarray], list[dict]]:
    """Step the controller on a fixed random sequence of measurements (the same for both paths)."""
    A0 = np.zeros((6, 6))
    A0[:3, 3:] = np.eye(3)
    observer = DistributedObserver(np.array([[0, 0, 1], [1, 0, 0], [0, 1, 0]]), [1, 0, 0], 80.0, A0, np.eye(3))
    ctrl = FormationController(config, observer, fused=fused)
    rng = np.random.default_rng(11)
    out, sig = [], []
    for k in range(steps):
        big = k % 40 == 17  # now and then a far-off state: limits, saturation, the full allocation
        meas = SimpleNamespace(
            p=rng.normal(0, 3.0 if big else 0.3, (N, 3)),
            v=rng.normal(0, 0.3, (N, 3)),
            euler=rng.normal(0, 0.2, (N, 3)) + [0, 0, np.pi * (k % 3 == 0)],  # yaw across ±π now and then
            euler_rate=rng.normal(0, 2.0 if big else 0.2, (N, 3)),
        )
        out.append(ctrl.step(0.005 * k, meas, np.array([0.1 * k, 0, 0, 1.0, 0.5, 0.2])))
        sig.append({key: np.array(val, dtype=float) for key, val in ctrl.signals.items()})
    return ctrl, out, sig


CASES = [
    ("none", "feedforward", "exact", False, None),
    ("paper", "feedforward", "exact", False, None),
    ("paper", "literal", "paper", True, None),
    ("practical", "feedforward", "exact", True, None),
    ("signed", "feedforward", "exact", True, None),
    ("signed", "literal", "paper", False, None),
    ("none", "feedforward", "exact", True, "reallocate"),
    ("signed", "feedforward", "exact", True, "reallocate"),
    ("none", "feedforward", "exact", False, "estimate"),
]


@pytest.mark.parametrize("case", CASES, ids=["-".join(str(c) for c in case) for case in CASES])
def test_fused_controller_gives_the_reference_commands_and_signals(case):
    config = _config(*case)
    fused, cmd_fused, sig_fused = _fly(config, True)
    assert fused.fused
    ref, cmd_ref, sig_ref = _fly(config, False)
    assert not ref.fused
    # round-off only; with the estimator a last-digit difference of G_m⁻¹ v (a loop here, a BLAS product
    # there) is fed back through RLS on these deliberately wild random measurements: 1e-10 there
    tol = 1e-12 if case[-1] is None else 1e-10
    scale = max(1.0, np.abs(np.array(cmd_ref)).max())
    np.testing.assert_allclose(np.array(cmd_fused), np.array(cmd_ref), rtol=0, atol=tol * scale)
    for a, b in zip(sig_fused, sig_ref):
        assert a.keys() == b.keys()
        for key in a:
            np.testing.assert_allclose(a[key], b[key], rtol=0, atol=tol * max(1.0, np.abs(b[key]).max()), err_msg=key)
    if case[-1] == "reallocate":  # the fault-aware allocation left its attainable case at least once
        assert any(s["allocation_level"].max() > 0 for s in sig_ref)


def test_exploration_and_overrides_take_the_reference_path():
    config = _config("signed", "feedforward", "exact", True, None)
    observer = DistributedObserver(np.zeros((N, N)), np.ones(N), 80.0, np.zeros((6, 6)), np.zeros((N, 3)))
    assert FormationController(config, observer).fused
    explore = FormationController(_replace(config, position_exploration=lambda t: np.zeros((N, 3))), observer)
    override = FormationController(_replace(config, reference_override=lambda t: np.zeros((N, 6))), observer)
    assert not explore.fused and not override.fused


def _replace(config: FormationConfig, **changes) -> FormationConfig:
    from dataclasses import replace

    return replace(config, **changes)


@pytest.mark.parametrize("realloc, velocity", [(None, False), ("reallocate", False), (None, True)])
def test_fused_controller_with_the_rotor_lag_gives_the_reference_commands(realloc, velocity):
    """With an identified lag the attitude policy reads ``τ_d`` and the estimator the delivered
    commands: the compiled chains and the numpy path agree as without it."""
    base = _config("none", "feedforward", "exact", True, realloc)
    rng = np.random.default_rng(8)
    lin, const = base.attitude_policy.affine_terms()
    extra = 0.3 * rng.normal(size=(N, 3, 6 if velocity else 3))
    gain = np.concatenate([-np.transpose(lin, (0, 2, 1)), extra], axis=2)
    config = _replace(base, attitude_policy=PolynomialPolicy.linear(gain, const), actuator_time_constant=0.05, attitude_velocity=velocity)
    if realloc is not None:
        config = _replace(config, effectiveness=_replace(config.effectiveness, actuator_time_constant=0.05))
    fused, cmd_fused, sig_fused = _fly(config, True)
    ref, cmd_ref, _ = _fly(config, False)
    assert fused.fused and fused.actuated
    tol = 1e-12 if realloc is None else 1e-10
    np.testing.assert_allclose(np.array(cmd_fused), np.array(cmd_ref), rtol=0, atol=tol * max(1.0, np.abs(np.array(cmd_ref)).max()))
    np.testing.assert_allclose(fused.delivered, ref.delivered, rtol=0, atol=1e-12)
    assert np.abs(ref.delivered).max() > 0  # the state is used
    with pytest.raises(ValueError, match="must read 15"):
        FormationController(_replace(base, actuator_time_constant=0.05), fused.observer)


@pytest.mark.parametrize("limits", [False, True])
def test_fused_controller_with_integral_action_gives_the_reference_commands(limits):
    """With ``∫e`` in the position state (held while the thrust-vector limit acts) the compiled chain and
    the numpy path agree."""
    base = _config("none", "feedforward", "exact", limits, None)
    rng = np.random.default_rng(9)
    lin, const = base.position_policy.affine_terms()
    gain = np.concatenate([-np.transpose(lin, (0, 2, 1)), 0.5 * rng.normal(size=(N, 3, 3))], axis=2)
    config = _replace(base, position_policy=PolynomialPolicy.linear(gain, const), position_integral=True)
    fused, cmd_fused, sig_fused = _fly(config, True)
    ref, cmd_ref, _ = _fly(config, False)
    np.testing.assert_allclose(np.array(cmd_fused), np.array(cmd_ref), rtol=0, atol=1e-12 * max(1.0, np.abs(np.array(cmd_ref)).max()))
    np.testing.assert_allclose(fused.error_integral, ref.error_integral, rtol=0, atol=1e-12)
    assert np.abs(ref.error_integral).max() > 0
    with pytest.raises(ValueError, match="position policy reads 12"):
        FormationController(_replace(base, position_integral=True), fused.observer)
