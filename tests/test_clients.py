"""What the libraries people train with expect of an env, checked against the env itself
(PettingZoo's own max_cycles and state tests, TypeError probing, uniform infos, render(mode),
old pettingzoo without a registry) and against each client that is installed (TorchRL,
Stable-Baselines3, Tianshou, RLlib: each skipped where absent)."""

import builtins
import types
import warnings
from functools import partial

import gymnasium
import numpy as np
import pytest
from pettingzoo.test import (
    api_test,
    max_cycles_test,
    parallel_api_test,
    parallel_seed_test,
    render_test,
    seed_test,
    state_test,
)

import uavswarm
from uavswarm import CAUSES, INFO_KEYS, ConfigError, UnknownArgumentError
from uavswarm.swarm_env import global_state, state_dim


@pytest.fixture(autouse=True)
def _quiet():
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", category=DeprecationWarning)
        warnings.filterwarnings("ignore", module="pettingzoo.test")
        yield


# --------------------------------------------------------------------- conventions
@pytest.mark.parametrize("make", [uavswarm.parallel_env, uavswarm.CollectorGymEnv,
                                  partial(gymnasium.make, "uavswarm/Collector-v0")])
def test_unknown_keyword_is_a_type_error_worded_like_pythons(make):
    with pytest.raises(TypeError, match="unexpected keyword argument 'frameskip'") as err:
        make(frameskip=4)
    assert isinstance(err.value, ConfigError) and isinstance(err.value, UnknownArgumentError)
    assert "horizon" in str(err.value)  # the known keys are listed


def test_max_cycles_is_the_horizon_and_pettingzoos_max_cycles_test_passes():
    env = uavswarm.parallel_env(max_cycles=7)
    assert env.cfg.horizon == 7
    assert uavswarm.parallel_env(max_cycles=7, horizon=7).cfg.horizon == 7
    with pytest.raises(ConfigError, match="max_cycles=7 and horizon=9"):
        uavswarm.parallel_env(max_cycles=7, horizon=9)
    # max_cycles_test plays random actions and needs the episode to last max_cycles slots, so
    # it runs on a world where no collector can end early: one straight action (heading π/4
    # from (0, 0) stays in the area), intruders too small to hit it
    world = {"n_actions": 1, "intruders": 2, "uav_radius": 1e-6}
    max_cycles_test(types.SimpleNamespace(parallel_env=partial(uavswarm.parallel_env, **world),
                                          env=partial(uavswarm.env, **world)))


INHERENT = {
    # api_test's advice for names matching [a-z]+_[0-9]+ (datacollector_0 has two words)
    'We recommend agents to be named in the format <descriptor>_<number>, like "player_0"',
    # collectors and intruders are two kinds of agent, with their own spaces
    "Agents have different observation space sizes", "Agents have different action space sizes",
    "Observations are different shapes",
    # render_test draws every render mode; "human" shows nothing on a headless backend
    "render_mode='human': matplotlib backend 'agg' cannot open a window; frames are drawn but "
    "not shown"}
"""The warnings PettingZoo's tests give for what the default env is, not for what it does."""


def test_pettingzoos_test_utilities_pass_on_the_default_env_with_no_other_warning():
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        api_test(uavswarm.env(), num_cycles=200)  # passes options={"options": 1} to reset
        parallel_api_test(uavswarm.parallel_env(), num_cycles=200)
        seed_test(uavswarm.env, num_cycles=60)
        parallel_seed_test(uavswarm.parallel_env, num_cycles=60)
        state_test(uavswarm.env(), uavswarm.parallel_env(), num_cycles=60)
        render_test(lambda render_mode=None: uavswarm.env(render_mode=render_mode))
    got = {str(w.message) for w in caught if w.category is not DeprecationWarning}
    assert got <= INHERENT, got - INHERENT


def test_a_seeded_reset_seeds_the_action_spaces():
    a, b = uavswarm.parallel_env(intruders=3), uavswarm.parallel_env(intruders=3)
    draws = []
    for env in (a, b, a):
        env.reset(seed=7)
        draws.append([env.action_space(x).sample() for x in env.possible_agents for _ in "ab"])
    assert draws[0] == draws[1] == draws[2]
    b.reset(seed=8)
    assert [b.action_space(x).sample() for x in b.possible_agents for _ in "ab"] != draws[0]


def test_unknown_reset_options_are_ignored_quietly():
    env = uavswarm.parallel_env()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        obs, _ = env.reset(seed=0, options={"options": 1})
    assert np.array_equal(obs["datacollector_0"], env.reset(seed=0)[0]["datacollector_0"])


@pytest.mark.parametrize("horizon", [None, 20, 80])
def test_registered_gym_envs_give_the_horizon_as_max_episode_steps(horizon):
    kw = {} if horizon is None else {"horizon": horizon}
    T = horizon or uavswarm.WorldConfig().horizon
    env = gymnasium.make("uavswarm/Collector-v0", **kw)
    assert env.spec.max_episode_steps == T and env.unwrapped.spec.max_episode_steps == T
    vec = gymnasium.make_vec("uavswarm/Collector-v0", num_envs=2,
                             vectorization_mode="vector_entry_point", **kw)
    assert vec.spec.max_episode_steps == T
    assert uavswarm.CollectorGymEnv().spec is None  # built directly: no spec, as Gymnasium's
    # the env ends its episodes itself: no TimeLimit of another length around it
    env.reset(seed=0)
    n, ended = 0, False
    while not ended:
        _, _, term, trunc, info = env.step(2)  # straight on: the diagonal, at most T slots
        n, ended = n + 1, term or trunc
    assert n <= T and trunc == (CAUSES[info["cause"]] == "deadline")


@pytest.mark.parametrize("kw", [{}, {"collectors": 2, "intruders": 4, "id_bits": 2,
                                     "gn_max": 4}])
def test_state_passes_pettingzoos_state_test_and_reads_the_core(kw):
    state_test(uavswarm.env(**kw), uavswarm.parallel_env(**kw), num_cycles=60)
    env = uavswarm.parallel_env(**kw)
    cfg = env.cfg
    assert env.state_space.shape == (state_dim(cfg),)
    env.reset(seed=3)
    rng = np.random.default_rng(0)
    while env.agents:
        s = env.state()
        assert s in env.state_space and s.dtype == np.float32
        core = env.core
        U, G = cfg.n_uavs, 2 ** cfg.id_bits
        uav = s[:6 * U].reshape(U, 6)
        np.testing.assert_allclose(uav[:, :2], core.pos[0] / cfg.area_size, rtol=1e-6)
        assert np.array_equal(uav[:, 5], core.present[0])
        gn = s[6 * U:-1].reshape(G, 4)
        n = env.task.n_gns
        assert gn[:n, 0].all() and not gn[n:].any()
        np.testing.assert_allclose(gn[:n, 3], core.gn_remaining[0, :n] / env.task.gn_data,
                                   rtol=1e-6)
        assert s[-1] == pytest.approx(core.t[0] / cfg.horizon)
        env.step({a: int(rng.integers(env.action_space(a).n)) for a in env.agents})
    assert np.array_equal(global_state(env.core)[0], env.state())
    with pytest.raises(RuntimeError, match="before reset"):
        uavswarm.parallel_env().state()


def test_infos_have_the_same_keys_types_and_shapes_on_every_step():
    env = uavswarm.parallel_env(collectors=2, intruders=3)
    _, infos = env.reset(seed=0)
    spec = {k: (type(v), np.shape(v)) for k, v in infos["datacollector_0"].items()}
    assert tuple(spec) == INFO_KEYS and spec["position"] == (np.ndarray, (2,))
    rng = np.random.default_rng(1)
    seen = set()
    for episode in range(6):
        _, infos = env.reset(seed=episode, options={"collector_positions": [[0, 0], [30, 0]]})
        while True:
            for info in infos.values():
                assert {k: (type(v), np.shape(v)) for k, v in info.items()} == spec
            if not env.agents:
                break
            acts = {a: int(rng.integers(env.action_space(a).n)) for a in env.agents}
            _, _, term, trunc, infos = env.step(acts)
            for agent, info in infos.items():
                if agent.startswith("datacollector"):
                    # 0 ("none") until it ends; the horizon ("deadline") truncates
                    assert (info["cause"] != 0) == (term[agent] or trunc[agent])
                    assert trunc[agent] == (CAUSES[info["cause"]] == "deadline")
                    assert info["success"] == (CAUSES[info["cause"]] == "goal")
                    seen.add(CAUSES[info["cause"]])
                else:
                    assert info["cause"] == 0 and info["gn"] == -1
    assert {"none", "lost"} <= seen


def test_intruder_episode_return_is_the_sum_of_its_rewards():
    env = uavswarm.parallel_env(intruders=4, intruder_reward="pursue", area_size=20.0,
                                final_area_size=5.0, intruder_step=8.0)
    total = dict.fromkeys(env.possible_agents, 0.0)
    for seed in range(30):
        env.reset(seed=seed)
        total = dict.fromkeys(env.possible_agents, 0.0)
        while env.agents:
            _, rew, _, _, infos = env.step({a: 0 for a in env.agents})
            for a, r in rew.items():
                total[a] += r
                assert infos[a]["episode_return"] == pytest.approx(total[a])
        if any(total[a] for a in env.intruders):
            return
    pytest.fail("no intruder ever earned a reward")


def test_render_takes_no_mode():
    env = uavswarm.parallel_env(render_mode="rgb_array")
    env.reset(seed=0)
    assert env.render().ndim == 3
    with pytest.raises(TypeError):
        env.render("human")  # PettingZoo's render() takes none: the mode is the env's
    env.close()


def test_import_works_without_pettingzoos_registry(monkeypatch):
    """pettingzoo 1.24-1.26 have no pettingzoo.env_registry: import uavswarm still works (the
    registry test is skipped there); tested for real in a venv with pettingzoo 1.24.3."""
    real_import = builtins.__import__

    def no_registry(name, *args, **kwargs):
        if name.startswith("pettingzoo.env_registry"):
            raise ModuleNotFoundError(f"No module named {name!r}")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_registry)
    with pytest.raises(ModuleNotFoundError):
        __import__("pettingzoo.env_registry.registration")  # the patch works
    uavswarm.uavswarm_v0.register()  # returns quietly


def test_agent_gym_env_trains_an_intruder_view():
    from agents.baselines import StraightToGoal

    cfg = uavswarm.WorldConfig(intruders=2, intruder_reward="pursue")
    env = uavswarm.wrappers.AgentGymEnv(agent="intruder_0", cfg=cfg,
                                        policies={"datacollector_0": StraightToGoal(cfg)})
    from gymnasium.utils.env_checker import check_env

    check_env(env, skip_render_check=True)
    obs, info = env.reset(seed=0)
    assert obs.shape == (uavswarm.intruder_obs_dim(cfg),)
    n, done, trunc = 0, False, False
    while not (done or trunc):
        obs, rew, done, trunc, info = env.step(0)
        n += 1
    assert 0 < n <= cfg.horizon and trunc == (n == cfg.horizon and not done)


@pytest.mark.parametrize("use", [
    lambda: uavswarm.parallel_env().observation_space("collector_0"),
    lambda: uavswarm.parallel_env().action_space("collector_0"),
    lambda: _reset(uavswarm.parallel_env()).step({"collector_0": 2}),
    lambda: uavswarm.ScriptedAgents(uavswarm.parallel_env(), {"collector_0": _Straight()}),
    lambda: uavswarm.AgentGymEnv(agent="collector_0"),
    lambda: uavswarm.CollectorGymEnv(agent="collector_0"),
    lambda: gymnasium.make("uavswarm/Collector-v0", agent="collector_0"),
    lambda: uavswarm.CollectorVectorEnv(2, agent="collector_0"),
    lambda: uavswarm.CollectorVectorEnv(2, collectors=2,
                                        policies={"collector_1": _Straight()}),
])
def test_the_agent_names_torchrl_reserves_are_refused_with_the_names_to_use(use):
    """``collector`` is a root key of TorchRL's collectors: the agents are ``datacollector_<c>``
    (group ``datacollector``), and ``collector_<c>`` is refused in one line naming it."""
    with pytest.raises(KeyError) as err:
        use()
    msg = str(err.value)
    assert "\n" not in msg and "collector_" in msg
    assert "did you mean 'datacollector_" in msg


class _Straight:
    def act(self, obs, rng):
        return np.full(len(obs), 2, np.int64)


def _reset(env):
    env.reset(seed=0)
    return env


def test_agent_names_and_groups():
    env = uavswarm.parallel_env(collectors=2, intruders=1)
    assert env.possible_agents == ["datacollector_0", "datacollector_1", "intruder_0"]
    assert {a.rsplit("_", 1)[0] for a in env.possible_agents} == set(uavswarm.AGENT_GROUPS)
    assert uavswarm.AGENT_GROUPS == ("datacollector", "intruder")


# --------------------------------------------------------------------- the clients
def test_torchrl_pettingzoo_wrapper_rolls_out_across_episodes():
    torchrl_envs = pytest.importorskip("torchrl.envs")
    from torchrl.envs.utils import check_env_specs

    env = torchrl_envs.PettingZooWrapper(uavswarm.parallel_env(intruders=2), use_mask=True,
                                         return_state=True)
    assert env.group_map == {"datacollector": ["datacollector_0"],
                             "intruder": ["intruder_0", "intruder_1"]}
    check_env_specs(env)
    td = env.rollout(150, break_when_any_done=False)  # resets inside: several episodes
    assert td["next", "done"].sum() >= 2
    cause = td["next", "datacollector", "info", "cause"]
    assert set(cause.unique().tolist()) <= set(range(len(CAUSES))) and cause.max() > 0
    assert td["next", "state"].shape[-1] == state_dim(uavswarm.WorldConfig(intruders=2))


def test_torchrl_collector_collects_from_the_pettingzoo_wrapper():
    """TorchRL's ``Collector`` writes ``("collector", "traj_ids")`` into every batch: no agent
    group may be named ``collector``."""
    pytest.importorskip("torchrl.collectors")
    from torchrl.collectors import Collector
    from torchrl.envs import PettingZooWrapper

    env = PettingZooWrapper(uavswarm.parallel_env(intruders=2), use_mask=True, seed=0)
    collector = Collector(env, None, frames_per_batch=60, total_frames=180)
    batches = list(collector)
    collector.shutdown()
    assert len(batches) == 3
    for td in batches:
        assert td["collector", "traj_ids"].shape == (60,)
        assert td["next", "datacollector", "reward"].shape == (60, 1, 1)
        assert td["next", "intruder", "reward"].shape == (60, 2, 1)
    assert batches[-1]["collector", "traj_ids"].max() >= 1  # episodes ended inside


def test_torchrl_gym_env_probes_frameskip():
    torchrl_envs = pytest.importorskip("torchrl.envs")
    env = torchrl_envs.GymEnv("uavswarm/Collector-v0")
    td = env.rollout(200, break_when_any_done=False)
    assert td["next", "done"].any()


def test_sb3_check_env_and_vec_env():
    pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.env_checker import check_env
    from stable_baselines3.common.env_util import make_vec_env

    check_env(uavswarm.CollectorGymEnv(), warn=True)
    venv = make_vec_env("uavswarm/Collector-v0", n_envs=2, seed=0)
    venv.reset()
    for _ in range(40):
        _, _, dones, infos = venv.step(np.array([2, 2]))
        for d, info in zip(dones, infos):
            if d:
                assert "terminal_observation" in info and CAUSES[info["cause"]] != "none"


def test_tianshou_collects_collectors_only_multi_agent_episodes_without_nans():
    pytest.importorskip("tianshou")
    from tianshou.algorithm.multiagent.marl import MultiAgentPolicy
    from tianshou.algorithm.random import MARLRandomDiscreteMaskedOffPolicyAlgorithm as Random
    from tianshou.data import Collector, VectorReplayBuffer
    from tianshou.env import DummyVectorEnv, PettingZooEnv

    from agents.baselines import Pursuer

    def make():  # two collectors, the intruders played inside the env: one space, no padding
        return PettingZooEnv(uavswarm.collectors_env(Pursuer, collectors=2, intruders=2))

    env = make()
    policy = MultiAgentPolicy({a: Random.Policy(env.action_space) for a in env.agents})
    venv = DummyVectorEnv([make, make])
    collector = Collector(policy, venv, VectorReplayBuffer(2000, 2))
    collector.reset()
    stats = collector.collect(n_episode=6)
    assert stats.n_collected_episodes >= 6
    assert not collector.buffer.hasnull()


def test_rllib_parallel_pettingzoo_env_ends_every_episode_on_time():
    pytest.importorskip("ray.rllib")
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv

    env = ParallelPettingZooEnv(uavswarm.parallel_env(intruders=2, render_mode="rgb_array"))
    rng = np.random.default_rng(0)
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)  # "no live agents" would be an error
        for seed in range(5):
            obs, _ = env.reset(seed=seed)
            assert env.par_env.render().ndim == 3  # RLlib's render() passes a mode
            while True:
                acts = {a: int(rng.integers(env.action_space[a].n)) for a in obs}
                obs, _, term, trunc, _ = env.step(acts)
                if term["__all__"] or trunc["__all__"]:
                    break
                assert obs, "a step with no live agent"
            assert term["__all__"] != trunc["__all__"]  # one collector: one flag for all
