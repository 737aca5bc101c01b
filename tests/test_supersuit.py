"""SuperSuit's usual pipeline runs whole episodes (several hundred steps, across resets).

``pettingzoo_env_to_vec_env_v1`` requires every agent to stay alive until the end of an
episode (it asserts ``agents == possible_agents`` after each step).  That holds here whenever
all agents end together: with one collector, or several collectors that collide at once (they
all start at (0, 0)).  Otherwise wrap with ``black_death_v3`` (which, in SuperSuit 3.11,
reports an agent's end one step late: https://github.com/Farama-Foundation/SuperSuit/issues/254).
"""

import warnings

import numpy as np
import pytest
import supersuit as ss
from pettingzoo.utils.wrappers import BaseParallelWrapper

import uavswarm
from agents.baselines import Pursuer
from uavswarm import with_random_intruders


@pytest.fixture(autouse=True)
def _quiet():
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", category=DeprecationWarning)
        yield


def vec(par_env, n=2):
    v = ss.pettingzoo_env_to_vec_env_v1(par_env)
    return ss.concat_vec_envs_v1(v, num_vec_envs=n, num_cpus=0, base_class="gymnasium")


def run(venv, steps, seed=0):
    obs, infos = venv.reset(seed=seed)
    assert obs.shape == (venv.num_envs, *venv.observation_space.shape)
    assert obs.dtype == np.float32 and len(infos) == venv.num_envs
    rng = np.random.default_rng(seed)
    ends = 0
    for _ in range(steps):
        acts = rng.integers(0, venv.action_space.n, venv.num_envs)
        obs, rew, term, trunc, infos = venv.step(acts)
        assert obs.shape[0] == rew.shape[0] == term.shape[0] == venv.num_envs
        assert np.all(np.isfinite(rew)) and np.all(np.isfinite(obs))
        assert all(venv.observation_space.contains(o) for o in obs)
        done = term | trunc
        ends += int(done.sum())
        for i in np.flatnonzero(done):
            assert "terminal_observation" in infos[i]
    return ends


@pytest.mark.parametrize("cfg_kw", [{}, {"knows_center": True, "intruders": 2}])
def test_padded_multi_agent_vec_env_runs_episodes(cfg_kw):
    env = uavswarm.parallel_env(**cfg_kw)
    env = ss.pad_action_space_v0(ss.pad_observations_v0(env))
    venv = vec(env)
    n_agents = len(env.possible_agents)
    assert venv.num_envs == 2 * n_agents
    # collector 19 values, intruders 14: padded to the larger; Discrete(5) and (8) -> (8)
    assert venv.observation_space.shape == (uavswarm.collector_obs_dim(env.unwrapped.cfg),)
    assert venv.action_space.n == 8
    ends = run(venv, 400)
    assert ends >= 20 * n_agents  # many resets happened, every agent ending with the episode
    venv.close()


@pytest.mark.parametrize("make", [
    lambda: with_random_intruders(uavswarm.parallel_env(intruders=3)),
    lambda: uavswarm.collectors_parallel_env(Pursuer, intruders=3)])
def test_collector_only_vec_env_needs_no_padding(make):
    venv = vec(make(), n=3)
    assert venv.num_envs == 3 and venv.action_space.n == 5
    assert venv.observation_space.shape == (uavswarm.collector_obs_dim(uavswarm.WorldConfig()),)
    assert run(venv, 300, seed=4) >= 20
    venv.close()


def test_copies_play_different_episodes_and_seeding_is_reproducible():
    def first_obs(seed):
        venv = vec(with_random_intruders(uavswarm.parallel_env(intruders=3, knows_center=True)))
        obs, _ = venv.reset(seed=seed)
        return obs

    a, b = first_obs(1), first_obs(1)
    assert np.array_equal(a, b)
    assert not np.array_equal(a[0], a[1])  # seed + i: different tasks (the centre differs)


class SpreadStarts(BaseParallelWrapper):
    """Every reset places the two collectors apart, so they can end at different slots."""

    def reset(self, seed=None, options=None):
        return self.env.reset(seed=seed, options={"collector_positions": [[0, 0], [30, 0]]})


def test_agents_ending_apart_need_black_death():
    def make():
        env = SpreadStarts(uavswarm.parallel_env(collectors=2, intruders=1))
        return ss.pad_action_space_v0(ss.pad_observations_v0(env))

    with pytest.raises(AssertionError, match="agent death|varying numbers"):
        run(vec(make()), 200)
    venv = vec(ss.black_death_v3(make()))
    assert run(venv, 300) > 0
    venv.close()
