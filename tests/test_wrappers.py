"""Scripted agents and the single-collector Gymnasium view: what they expose, that they are
still the same world (seeded as documented), their checkers, and their errors."""

import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import parallel_api_test

import uavswarm
from agents.protocol import RandomWalkPolicy
from uavswarm import CAUSES, CollectorGymEnv, ConfigError, ScriptedAgents, with_random_intruders
from uavswarm.seeding import SCRIPT_STREAM, stream
from uavswarm.swarm_env import UnknownAgentError
from uavswarm.wrappers import RandomWalk

STRAIGHT = 2


class Straight:
    """A collector policy that never turns; counts its calls and batch sizes."""

    def __init__(self):
        self.batches = []

    def act(self, obs, rng):
        self.batches.append(obs.shape)
        return np.full(obs.shape[0], STRAIGHT, dtype=np.int64)


@pytest.fixture(autouse=True)
def _quiet_known_warnings():
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="reset: ignoring unknown option")
        warnings.filterwarnings("ignore", module="pettingzoo.test")
        yield


def test_scripted_intruders_expose_only_the_collectors():
    env = with_random_intruders(uavswarm.parallel_env(collectors=1, intruders=3))
    assert env.possible_agents == ["datacollector_0"]
    assert env.scripted == ["intruder_0", "intruder_1", "intruder_2"]
    obs, infos = env.reset(seed=0)
    assert set(obs) == set(infos) == {"datacollector_0"} and env.agents == ["datacollector_0"]
    steps = 0
    while env.agents:
        out = env.step({"datacollector_0": STRAIGHT})
        assert all(set(d) == {"datacollector_0"} for d in out)
        steps += 1
    assert out[2]["datacollector_0"] and steps >= 1
    parallel_api_test(with_random_intruders(uavswarm.parallel_env(intruders=2)), num_cycles=60)


def test_scripting_the_collector_exposes_the_intruders():
    pol = Straight()
    env = ScriptedAgents(uavswarm.parallel_env(intruders=2), {"datacollector_0": pol}, seed=1)
    assert env.possible_agents == ["intruder_0", "intruder_1"]
    parallel_api_test(env, num_cycles=60)
    env.reset(seed=3)
    n = 0
    while env.agents:
        _, _, term, trunc, _ = env.step({a: 0 for a in env.agents})
        n += 1
    # the collector ended the episode: all terminated, or all truncated at the horizon
    assert all(term.values()) != all(trunc.values())
    assert pol.batches[-1] == (1, env.unwrapped.observation_space("datacollector_0").shape[0])


def test_agents_sharing_a_policy_are_batched_and_agents_policy_protocol_works():
    cfg = uavswarm.WorldConfig(intruders=3)
    walk = RandomWalkPolicy(cfg)  # the agents package's policy: the protocol, not a subclass
    calls = []

    class Spy:
        def act(self, obs, rng):
            calls.append(obs.shape)
            return walk.act(obs, rng)

    spy = Spy()
    env = ScriptedAgents(uavswarm.parallel_env(cfg=cfg), {f"intruder_{n}": spy for n in range(3)})
    env.reset(seed=0)
    env.step({"datacollector_0": STRAIGHT})
    assert calls == [(3, uavswarm.intruder_obs_dim(cfg))]


def test_scripted_episode_equals_the_raw_env_with_the_documented_stream():
    """ScriptedAgents adds nothing but actions: with reset(seed=s) its policies draw from
    stream(s, SCRIPT_STREAM); replaying those actions on a bare env gives the same episode."""
    seed = 17
    wrapped = with_random_intruders(uavswarm.parallel_env(intruders=3))
    raw = uavswarm.parallel_env(intruders=3)
    obs_w, _ = wrapped.reset(seed=seed)
    obs_r, _ = raw.reset(seed=seed)
    walk, rng = RandomWalk(raw.cfg), stream(seed, SCRIPT_STREAM)
    collector = np.random.default_rng(0)
    while wrapped.agents:
        a = int(collector.integers(5)) if collector.random() < 0.3 else STRAIGHT
        ia = walk.act(np.zeros((3, 1)), rng)
        ow, rw, tw, _, iw = wrapped.step({"datacollector_0": a})
        orr, rr, tr, _, ir = raw.step({"datacollector_0": a} | {f"intruder_{n}": int(ia[n])
                                                             for n in range(3)})
        assert np.array_equal(ow["datacollector_0"], orr["datacollector_0"])
        assert rw["datacollector_0"] == rr["datacollector_0"]
        assert tw["datacollector_0"] == tr["datacollector_0"]
        assert iw["datacollector_0"].keys() == ir["datacollector_0"].keys()
        for k, v in iw["datacollector_0"].items():
            assert np.array_equal(v, ir["datacollector_0"][k]), k
    assert not raw.agents


def test_scripted_determinism_over_episodes():
    def run():
        env = with_random_intruders(uavswarm.parallel_env(intruders=3))
        rng = np.random.default_rng(3)
        out = []
        for i in range(3):
            obs, _ = env.reset(seed=5 if i == 0 else None)
            out.append(obs["datacollector_0"])
            while env.agents:
                obs, rew, *_ = env.step({"datacollector_0": int(rng.integers(1, 4))})
                out.append((obs["datacollector_0"], rew["datacollector_0"]))
        return out

    a, b = run(), run()
    assert len(a) == len(b)
    for x, y in zip(a, b):
        assert repr(x) == repr(y)


def test_scripted_errors():
    base = uavswarm.parallel_env(intruders=2)
    with pytest.raises(UnknownAgentError, match="intruder_5"):
        ScriptedAgents(base, {"intruder_5": RandomWalk(base.cfg)})
    with pytest.raises(ConfigError, match="act"):
        ScriptedAgents(base, {"intruder_0": object()})
    with pytest.raises(ConfigError, match="every agent"):
        ScriptedAgents(base, dict.fromkeys(base.possible_agents, Straight()))
    env = with_random_intruders(base)
    env.reset(seed=0)
    rng_state = env._rng.bit_generator.state
    with pytest.raises(ValueError, match="played by ScriptedAgents"):
        env.step({"datacollector_0": 1, "intruder_0": 1})
    with pytest.raises(UnknownAgentError, match="datacollector_1"):
        env.step({"datacollector_1": 1})
    with pytest.raises(ValueError, match="datacollector_0"):
        env.step({"datacollector_0": 9})
    assert env._rng.bit_generator.state == rng_state  # nothing was drawn
    assert env.unwrapped.core.t[0] == 0


# --------------------------------------------------------------------- the Gymnasium view
@pytest.mark.parametrize("render_mode", [None, "rgb_array"])
def test_collector_gym_env_passes_check_env(render_mode):
    env = CollectorGymEnv(render_mode=render_mode, intruders=2)
    check_env(env, skip_render_check=render_mode is None)


def test_registered_gym_env_passes_check_env_with_every_render_mode():
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="render_mode='human'")
        env = gymnasium.make("uavswarm/Collector-v0", knows_center=True)
        check_env(env.unwrapped)
    assert env.observation_space.shape == (uavswarm.collector_obs_dim(env.unwrapped.world.cfg),)


def test_collector_gym_env_runs_episodes_and_ends_them():
    env = CollectorGymEnv(intruders=3)
    assert env.action_space == gymnasium.spaces.Discrete(5)
    causes = set()
    rng = np.random.default_rng(0)
    for ep in range(10):
        obs, info = env.reset(seed=ep)
        assert obs in env.observation_space and info["t"] == 0
        terminated = truncated = False
        while not (terminated or truncated):
            obs, reward, terminated, truncated, info = env.step(
                int(rng.integers(5)) if rng.random() < 0.2 else STRAIGHT)
            assert obs in env.observation_space and isinstance(reward, float)
        assert truncated == (CAUSES[info["cause"]] == "deadline") != terminated
        causes.add(CAUSES[info["cause"]])
    assert "goal" in causes
    with pytest.raises(RuntimeError, match="ended"):
        env.step(STRAIGHT)
    assert env.world.task is not None and env.world.core.B == 1


def test_collector_gym_env_other_collectors_fly_straight_unless_given_a_policy():
    default = CollectorGymEnv(collectors=2, intruders=0)
    assert isinstance(default.par_env.policies["datacollector_1"], uavswarm.FlyStraight)
    default.reset(seed=0)
    default.step(0)
    assert default.world.core.heading[0, 1] == pytest.approx(np.pi / 4)  # straight on
    env = CollectorGymEnv(collectors=2, intruders=1, policies={"datacollector_1": Straight()},
                          agent="datacollector_0")
    env.reset(seed=0)
    terminated = False
    while not terminated:
        _, _, terminated, _, info = env.step(STRAIGHT)
    assert CAUSES[info["cause"]] in ("goal", "collision", "lost", "deadline")
    par = uavswarm.parallel_env(intruders=1)
    with pytest.raises(ConfigError, match="either"):
        CollectorGymEnv(par, intruders=2)
    with pytest.raises(UnknownAgentError):
        CollectorGymEnv(par, agent="intruder_0")
    view = CollectorGymEnv(par)
    assert view.world is par


# --------------------------------------------------------------------- the collectors-only view
class Always:
    """An intruder policy flying one heading; records its batch sizes."""

    def __init__(self, k):
        self.k, self.calls = k, []

    def act(self, obs, rng):
        self.calls.append(obs.shape)
        return np.full(obs.shape[0], self.k, np.int64)


def test_collectors_only_view_passes_the_api_tests_with_one_space():
    par = uavswarm.collectors_parallel_env(collectors=2, intruders=3)
    assert par.possible_agents == ["datacollector_0", "datacollector_1"]
    a, b = par.possible_agents
    assert par.observation_space(a) == par.observation_space(b)
    assert par.action_space(a) == par.action_space(b)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        parallel_api_test(par, num_cycles=80)
        from pettingzoo.test import api_test

        api_test(uavswarm.collectors_env(collectors=2, intruders=3), num_cycles=80)
    heterogeneous = [w for w in caught if "different" in str(w.message)]
    assert not heterogeneous, [str(w.message) for w in heterogeneous]


def test_collectors_only_view_plays_the_intruders_with_the_given_policy(tmp_path):
    from agents.baselines import Pursuer, intruder_policy
    from agents.checkpoint import save_checkpoint
    from agents.policy import PolicySpec, init_params

    cfg = uavswarm.WorldConfig(intruders=3)
    # the default is the paper's random walk: the same episode as with_random_intruders
    a = uavswarm.collectors_parallel_env(intruders=3)
    b = with_random_intruders(uavswarm.parallel_env(intruders=3))
    for env in (a, b):
        env.reset(seed=5)
        for _ in range(4):
            if env.agents:
                env.step({"datacollector_0": STRAIGHT})
    assert np.array_equal(a.unwrapped.core.pos, b.unwrapped.core.pos)
    # a user's object: one act call on all three intruders per step, its heading flown
    mine = Always(2)
    env = uavswarm.collectors_parallel_env(mine, intruders=3)
    env.reset(seed=0)
    env.step({"datacollector_0": STRAIGHT})
    assert mine.calls == [(3, uavswarm.intruder_obs_dim(cfg))]
    np.testing.assert_allclose(env.unwrapped.core.heading[0, 1:], np.pi / 2, atol=1e-6)
    # by name, and a checkpoint's path (played greedily)
    # a factory called with the world; by name and a checkpoint's path through agents
    assert isinstance(uavswarm.collectors_parallel_env(Pursuer).policies["intruder_0"], Pursuer)
    assert isinstance(intruder_policy("pursuer", cfg), Pursuer)
    spec = PolicySpec.for_intruder(cfg)
    save_checkpoint(tmp_path / "i.pt", spec=spec, cfg=cfg, params=init_params(spec, 1, seed=0))
    env = uavswarm.collectors_parallel_env(intruder_policy(str(tmp_path / "i.pt"), cfg), seed=1,
                                           intruders=3)
    env.reset(seed=0)
    while env.agents:
        env.step({"datacollector_0": STRAIGHT})
    with pytest.raises(ConfigError, match="intruder_policy must be 'random_walk'.*'pursuer'"):
        uavswarm.collectors_parallel_env("pursuer")  # names are agents'
    with pytest.raises(ConfigError, match="intruder_policy must be one of"):
        intruder_policy("pursuers", cfg)
    with pytest.raises(ConfigError, match="layout"):  # trained for another world
        intruder_policy(str(tmp_path / "i.pt"), cfg.replace(sensed_frame="ego"))


def test_an_intruders_gym_view_needs_no_policies():
    env = uavswarm.AgentGymEnv(agent="intruder_0", intruders=2)
    assert isinstance(env.par_env.policies["datacollector_0"], uavswarm.FlyStraight)
    check_env(env, skip_render_check=True)
    env.reset(seed=0)
    ended, n = False, 0
    while not ended:
        _, _, term, trunc, info = env.step(0)
        ended, n = term or trunc, n + 1
    # the collector flew straight on: the diagonal reaches the final area in 10 slots
    assert n == 10 and CAUSES[env.world.core.cause[0, 0]] in ("goal", "collision")
