"""The reinforcement-learning environments (quadsim.envs, docs/rl.md): the API checkers, batched = single
bit for bit, determinism by seed, the rate loop against its closed-form response, the plug-in adapter."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")
pytest.importorskip("pettingzoo")

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # `examples` importable, as from the repository's root

from gymnasium.utils.env_checker import check_env  # noqa: E402
from pettingzoo.test import parallel_api_test  # noqa: E402

import quadsim.api as qs  # noqa: E402
from examples.hover_policy import hover_pd  # noqa: E402
from quadsim.assembly.plugin_context import context_of  # noqa: E402
from quadsim.assembly.spec import run_spec  # noqa: E402
from quadsim.envs.actions import rate_gains  # noqa: E402
from quadsim.envs.formation_env import FormationHoverEnv  # noqa: E402
from quadsim.envs.policy_controller import PolicyController  # noqa: E402
from quadsim.envs.team_env import FormationTeamEnv  # noqa: E402
from quadsim.envs.vector_env import FormationHoverVectorEnv  # noqa: E402
from quadsim.sim.plants.base import TeamState  # noqa: E402

SHORT = {"episode_s": 0.5}


def test_check_env_passes_on_the_registered_env():
    env = gym.make("quadsim/FormationHover-v0", **SHORT)
    check_env(env.unwrapped)
    assert env.unwrapped.observation_space.shape == (len(env.unwrapped.observation_names),)


def test_parallel_api_test_passes():
    parallel_api_test(FormationTeamEnv(**SHORT), num_cycles=100)


def test_team_agents_see_their_neighbours_messages():
    """Agent i's message slots hold ς_j of the j it hears (the paper triangle: 1 hears 3, 2 hears 1, 3 hears 2)."""
    env = FormationTeamEnv(**SHORT)
    obs, _ = env.reset(seed=3)
    obs, *_ = env.step({a: np.zeros(4, np.float32) for a in env.agents})
    zeta = env.worlds.zeta()[0].astype(np.float32)
    for i, j in ((0, 2), (1, 0), (2, 1)):
        np.testing.assert_array_equal(obs[f"quad_{i + 1}"][18:24], zeta[j])
        np.testing.assert_array_equal(obs[f"quad_{i + 1}"][12:18], zeta[i])


def test_vector_env_equals_single_envs_bit_for_bit():
    """K = 4 worlds in one model, stepped together, against 4 single envs with the same seeds and actions,
    through terminations and truncations (autoreset from each world's own generator)."""
    k, seed, steps = 4, 7, 130
    vec = FormationHoverVectorEnv(num_envs=k, **SHORT)
    singles = [FormationHoverEnv(**SHORT) for _ in range(k)]
    obs_v, _ = vec.reset(seed=seed)
    obs_s = [env.reset(seed=seed + i)[0] for i, env in enumerate(singles)]
    np.testing.assert_array_equal(obs_v, np.stack(obs_s))
    rng = np.random.default_rng(0)
    ended = 0
    for _ in range(steps):
        actions = rng.uniform(-0.3, 0.3, (k, 4)).astype(np.float32)
        obs_v, rew_v, term_v, trunc_v, info = vec.step(actions)
        for i, env in enumerate(singles):
            o, r, te, tr, _ = env.step(actions[i])
            assert (r, te, tr) == (rew_v[i], term_v[i], trunc_v[i])
            if te or tr:
                np.testing.assert_array_equal(info["final_obs"][i], o)
                o, _ = env.reset()
                ended += 1
            np.testing.assert_array_equal(obs_v[i], o)
    assert ended >= k  # every world truncated at least once (50 steps an episode)


def test_reset_is_deterministic_by_seed():
    env = FormationHoverEnv(**SHORT)
    runs = []
    for seed in (5, 5, 6):
        obs, info = env.reset(seed=seed)
        trace = [obs]
        for _ in range(20):
            trace.append(env.step(np.full(4, 0.1, np.float32))[0])
        runs.append((np.stack(trace), info["faults"]))
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    assert runs[0][1] == runs[1][1] and len(runs[0][1]) == 1
    assert not np.array_equal(runs[0][0], runs[2][0])


def test_options_set_the_episodes_faults():
    env = FormationHoverEnv(**SHORT)
    fault = {"quad": 1, "rotor": 2, "effectiveness": 0.4, "time": 0.1}
    _, info = env.reset(seed=0, options={"faults": [fault]})
    assert info["faults"] == [{**fault, "time": pytest.approx(0.1)}]
    for _ in range(9):
        env.step(np.zeros(4, np.float32))
    assert env.worlds.effectiveness()[0, 0, 1] == 1.0  # before its step
    env.step(np.zeros(4, np.float32))
    np.testing.assert_allclose(env.worlds.effectiveness()[0, 0], [1.0, 0.4, 1.0, 1.0], rtol=1e-15)


def test_rate_loop_follows_its_closed_form_response():
    """A roll-rate step at hover thrust: MuJoCo's semi-implicit Euler on a pure inertia (ω × Jω = 0 about one
    axis) with the torque held over each env step gives ω_k = ω_ref (1 − (1 − ω_b Δt)^k) exactly; the tolerance
    is round-off over the steps."""
    env = FormationHoverEnv(start_noise=(0.0, 0.0, 0.0), **SHORT)
    env.reset(seed=0, options={"faults": []})
    bw, dt, ref = env.config.rate_bandwidth[0], env.worlds.dt, 0.25 * env.config.max_rate[0]
    for k in range(1, 11):
        obs, *_ = env.step(np.array([0.0, 0.25, 0.0, 0.0], np.float32))
        assert obs[9] == pytest.approx(ref * (1.0 - (1.0 - bw * dt) ** k), rel=1e-5)
    assert abs(obs[10]) < 1e-6 and abs(obs[11]) < 1e-6


def _scenario(**params):
    return qs.load(
        "paper_triangle",
        set=[
            "controller.name=quadsim.envs.policy_controller:PolicyController",
            "controller.params={policy: 'examples.hover_policy:hover_pd'}",
            *(f"controller.params.{k}={v}" for k, v in params.items()),
            "duration=2.0",
            "faults=[]",
        ],
    )


def test_the_adapter_flies_a_hand_written_policy():
    """The hover PD flies the paper's triangle from its start (2.6–4.5 m from the slots) for 2 s without stopping."""
    run = qs.run(_scenario())
    assert run.metrics["diverged"] is False
    err = run.formation_error()
    assert err.shape[0] == 401 and (err[-1] < 0.5 * err[0]).all()


def test_the_adapter_calls_predict_on_the_whole_team():
    """A stand-in for a Stable-Baselines3 model: predict on (N, 18) gives the same commands as the callable per vehicle."""

    class StandIn:
        calls = []

        def predict(self, obs, deterministic=True):
            self.calls.append((obs.shape, deterministic))
            return np.stack([hover_pd(o) for o in obs]), None

    context = context_of(run_spec(_scenario()))
    by_callable, by_predict = PolicyController(context), PolicyController(context)
    by_predict.policy = StandIn()
    spec = run_spec(qs.load("paper_triangle"))  # any measurement: the scenario's start
    state = TeamState(np.array(spec.initial_p), np.array(spec.initial_v), np.array(spec.initial_euler), np.zeros((3, 3)))
    leader = np.array(spec.leader_initial)
    np.testing.assert_array_equal(by_callable.step(0.0, state, leader), by_predict.step(0.0, state, leader))
    assert StandIn.calls == [((3, 18), True)]


def test_rate_gains_give_the_bandwidth():
    """K = ω_b J / (k l): u = K e on the paper airframe is an angular acceleration ω_b e (J = 4e-3 kg m²)."""
    context = context_of(run_spec(qs.load("paper_triangle")))
    g = rate_gains(context, (25.0, 25.0, 10.0), 0.01)
    a = context.airframe
    assert g.kp[0] * a.thrust_coeff * a.arm / a.inertia[0] == pytest.approx(25.0, rel=1e-12)
    assert g.kp[2] * a.drag_torque_coeff / a.inertia[2] == pytest.approx(10.0, rel=1e-12)
