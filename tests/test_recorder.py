"""The loop's log sample: the compiled row copy against numpy's assignment (LogRecorder.record_slow).

Both copy the same float64 values, so they agree exactly; bool flags become 0/1, a (N, 1)
estimate is repeated per channel (numpy's broadcasting), an absent signal stays NaN.
"""

from __future__ import annotations

import numpy as np
import pytest

from quadsim.sim.log import new_log
from quadsim.sim.plants.base import TeamState
from quadsim.sim.recorder import LogRecorder

RNG = np.random.default_rng(5)
N = 4


def _sample(with_estimator: bool = True):
    meas = TeamState(*(RNG.normal(0, 1, (N, 3)) for _ in range(4)))
    signals = {
        "zeta": RNG.normal(0, 1, (N, 6)),
        "u_p": RNG.normal(0, 1, (N, 3)),
        "u_tau": RNG.normal(0, 1, (N, 3)),
        "euler_ref": RNG.normal(0, 1, (N, 3))[:, ::-1],  # any strides
        "u_hat_position": RNG.uniform(0, 1, (N, 1)),  # the paper's single û, repeated per channel
        "u_hat_attitude": RNG.uniform(0, 1, (N, 3)),
    }
    if with_estimator:
        signals["effectiveness_estimate"] = RNG.uniform(0.5, 1, (N, 4))
        signals["fault_detected"] = RNG.uniform(0, 1, (N, 4)) > 0.5
        signals["allocation_level"] = RNG.integers(0, 4, N)
    return meas, RNG.uniform(1, 3, (N, 4)), signals, RNG.normal(0, 1, 6), RNG.uniform(0.5, 1, (N, 4))


def _both(samples):
    fast, slow = LogRecorder(len(samples), N), LogRecorder(len(samples), N)
    for k, (meas, cmd, signals, leader, eff) in enumerate(samples):
        fast.record(k, 0.005 * k, meas, cmd, signals, leader, eff)
        slow.record_slow(k, 0.005 * k, meas, cmd, signals, leader, eff)
    return fast, slow


def test_compiled_sample_equals_numpys_assignment():
    samples = [_sample(), _sample(with_estimator=False), _sample()]
    fast, slow = _both(samples)
    assert fast._compiled
    assert set(fast.log) == set(new_log(3, N)) and all(fast.log[k].shape == v.shape for k, v in new_log(3, N).items())
    for key in fast.log:
        np.testing.assert_array_equal(fast.log[key], slow.log[key], err_msg=key)
    np.testing.assert_array_equal(fast.log["u_hat_position"][0], np.repeat(samples[0][2]["u_hat_position"], 3, axis=1))
    np.testing.assert_array_equal(fast.log["fault_detected"][0], samples[0][2]["fault_detected"].astype(float))
    assert np.isnan(fast.log["effectiveness_estimate"][1]).all()  # no estimator at that step
    assert np.isnan(fast.log["p_ref"]).all()  # derived after the loop, not recorded


def test_signals_numba_cannot_take_go_the_numpy_way():
    meas, cmd, signals, leader, eff = _sample()
    signals = {k: v.tolist() for k, v in signals.items()}  # a plug-in's lists
    fast, slow = _both([(meas, cmd, signals, leader, eff)])
    assert not fast._compiled
    for key in fast.log:
        np.testing.assert_array_equal(fast.log[key], slow.log[key], err_msg=key)


def test_a_signal_of_the_wrong_shape_fails_as_numpy_does():
    meas, cmd, signals, leader, eff = _sample()
    signals["u_tau"] = np.zeros((N, 5))
    rec = LogRecorder(2, N)
    with pytest.raises(ValueError, match="broadcast"):
        rec.record(0, 0.0, meas, cmd, signals, leader, eff)


def test_record_says_whether_every_command_is_finite():
    """The loop leaves the NaN test of the commands to the sample's copy (then raises through checked_commands)."""
    meas, cmd, signals, leader, eff = _sample()
    fast, slow = LogRecorder(2, N), LogRecorder(2, N)
    assert fast.record(0, 0.0, meas, cmd, signals, leader, eff) is True
    bad = cmd.copy()
    bad[2, 1] = np.nan
    assert fast.record(1, 0.005, meas, bad, signals, leader, eff) is False
    lists = {k: v.tolist() for k, v in signals.items()}  # the numpy path answers the same
    assert slow.record(0, 0.0, meas, cmd, lists, leader, eff) is True
    assert slow.record(1, 0.005, meas, bad, lists, leader, eff) is False
