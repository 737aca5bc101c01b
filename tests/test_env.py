"""The PettingZoo env as a B = 1 view of the core: PettingZoo's own checkers, spaces that hold
every observation, whole-episode determinism, equality with a batched Core, episode ends,
infos, bad input (clear error, state unchanged), rendering and the registry."""

import copy
import inspect
import warnings

import numpy as np
import pettingzoo
import pytest
from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test, render_test, seed_test

import uavswarm
from uavswarm import CAUSES, ConfigError, Core, Task, TaskSampler, UAVSwarmEnv, WorldConfig
from uavswarm.render import Renderer, Snapshot, render_frame
from uavswarm.swarm_env import UnknownAgentError, observation_bounds

STRAIGHT = 2  # collector action of the zero turn with the default 5 actions

CONFIGS = {
    "paper": {},
    "two_collectors_no_intruders": {"collectors": 2, "intruders": 0},
    "knows_center": {"knows_center": True},
    "endpoint_pursue": {"collision_check": "endpoint", "intruder_reward": "pursue"},
    # small and crowded: many lost / collision ends, fast intruders (sensed |v| up to 2)
    "cramped": {"area_size": 30.0, "final_area_size": 5.0, "intruders": 6,
                "intruder_step": 20.0, "sensing_range": 25.0, "max_sensed": 3, "horizon": 12},
    "no_sensing": {"max_sensed": 0, "id_bits": 4, "gn_max": 10, "n_actions": 3},
}

# every collector starts at (0, 0), so two collectors collide at once unless placed apart
OPTIONS = {"two_collectors_no_intruders": {"collector_positions": [[0.0, 0.0], [30.0, 0.0]]}}


@pytest.fixture(autouse=True)
def _quiet_known_warnings():
    """PettingZoo's checkers pass an unknown reset option and compare spaces across agent
    kinds; those warnings are expected here."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="reset: ignoring unknown option")
        warnings.filterwarnings("ignore", module="pettingzoo.test")
        yield


def wander(cfg, collector_obs, rng, p_random=0.3):
    """Collector actions [...] that mostly turn towards the area's centre (long episodes that
    reach the deadline), else a uniform random turn (the lost and collision ends)."""
    x, y, phi = collector_obs[..., 0], collector_obs[..., 1], collector_obs[..., 4] * np.pi
    turn = (np.arctan2(0.5 - y, 0.5 - x) - phi + np.pi) % (2 * np.pi) - np.pi
    best = np.abs(np.asarray(cfg.turn_angles) - turn[..., None]).argmin(-1)
    rand = rng.integers(0, cfg.n_actions, best.shape)
    return np.where(rng.random(best.shape) < p_random, rand, best)


def random_actions(env, rng, obs=None, p_random=1.0):
    acts = {a: int(rng.integers(env.action_space(a).n)) for a in env.agents}
    if obs is not None and p_random < 1:
        for a in env.agents:
            if a.startswith("datacollector"):
                acts[a] = int(wander(env.unwrapped.cfg, obs[a], rng, p_random))
    return acts


def play(env, rng, seed=None, options=None, p_random=1.0):
    """One whole episode with random (or wandering) actions; returns every step's outputs."""
    obs, infos = env.reset(seed=seed, options=options)
    out = [(obs, infos)]
    while env.agents:
        out.append(env.step(random_actions(env, rng, out[-1][0], p_random)))
    return out


def snapshot(env):
    """Everything that defines the env's state (for 'unchanged after an error')."""
    core = env.unwrapped.core
    return (copy.deepcopy(core.row_info(0)), list(env.agents), env.unwrapped.task,
            env.unwrapped.episode_seed, core.observe()[0].copy(), core.observe()[1].copy(),
            env.unwrapped._action_rng.bit_generator.state)


# --------------------------------------------------------------------- PettingZoo's checkers
@pytest.mark.parametrize("name", list(CONFIGS))
def test_pettingzoo_api_tests(name):
    parallel_api_test(uavswarm.parallel_env(**CONFIGS[name]), num_cycles=60)
    api_test(uavswarm.env(**CONFIGS[name]), num_cycles=60)


def test_pettingzoo_seed_tests():
    parallel_seed_test(lambda: uavswarm.parallel_env(intruders=2))
    seed_test(lambda: uavswarm.env(intruders=2))


def test_render_test_and_frames():
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="render_mode='human'")
        render_test(lambda render_mode=None: uavswarm.env(render_mode=render_mode))
    env = uavswarm.parallel_env(render_mode="rgb_array")
    env.reset(seed=3)
    first = env.render()
    assert first.dtype == np.uint8 and first.ndim == 3 and first.shape[2] == 3
    assert len(np.unique(first.reshape(-1, 3), axis=0)) > 10  # something is drawn
    env.step({a: STRAIGHT if a.startswith("datacollector") else 0 for a in env.agents})
    second = env.render()
    assert second.shape == first.shape and not np.array_equal(first, second)
    # the frame is a pure function of (cfg, task, snapshot, trajectory)
    core = env.unwrapped.core
    again = render_frame(env.unwrapped.cfg, env.unwrapped.task, Snapshot.from_core(core),
                         np.asarray(env.unwrapped._trajectory))
    assert np.array_equal(again, second)
    env.close()
    env.close()  # closing twice is fine


def test_render_without_mode_warns_and_returns_none():
    env = uavswarm.parallel_env()
    env.reset(seed=0)
    with pytest.warns(UserWarning, match="render_mode"):
        assert env.render() is None


def test_renderer_redraws_new_task_and_is_reusable():
    cfg = WorldConfig()
    t1, t2 = TaskSampler(cfg).sample(2, seed=0)
    core = Core(cfg)
    core.reset(t1, seeds=[0])
    r = Renderer(size=(200, 160))
    a = r.draw(cfg, t1, Snapshot.from_core(core), None)
    core.reset(t2, seeds=[0])
    b = r.draw(cfg, t2, Snapshot.from_core(core), None)
    assert a.shape == b.shape == (160, 200, 3) and not np.array_equal(a, b)
    r.close()


def test_renderer_cache_follows_the_task_object_not_its_id(monkeypatch):
    # a freed task's id can be reused by a new task: make every id equal to force that case
    import uavswarm.render as render

    monkeypatch.setattr(render, "id", lambda obj: 0, raising=False)
    cfg = WorldConfig()
    big = Task(gn_positions=[[10.0 * (g + 1)] * 2 for g in range(6)], gn_data=[1.0] * 6,
               cluster_center=[35, 35])
    small = Task(gn_positions=[[70, 10]], gn_data=[1.0], cluster_center=[70, 10])
    core = Core(cfg)
    core.reset(big, seeds=[0])
    r = Renderer(size=(200, 160))
    r.draw(cfg, big, Snapshot.from_core(core), None)
    core.reset(small, seeds=[0])
    snap = Snapshot.from_core(core)
    frame = r.draw(cfg, small, snap, None)  # stale artists: 6 GN patches for 1 GN (IndexError)
    fresh = Renderer(size=(200, 160))
    np.testing.assert_array_equal(frame, fresh.draw(cfg, small, snap, None))
    r.close(), fresh.close()


def test_registry_and_module_entry_points():
    assert isinstance(uavswarm.uavswarm_v0.raw_env(), pettingzoo.AECEnv)
    if not hasattr(pettingzoo, "make"):  # pettingzoo < 1.27 has no registry: import still works
        uavswarm.uavswarm_v0.register()
        pytest.skip(f"pettingzoo {pettingzoo.__version__} has no env registry")
    par = pettingzoo.make("parallel", "uavswarm/uavswarm_v0", intruders=1)
    assert isinstance(par, UAVSwarmEnv)
    assert par.possible_agents == ["datacollector_0", "intruder_0"]
    aec = pettingzoo.make("aec", "uavswarm/uavswarm_v0", knows_center=True)
    assert isinstance(aec, pettingzoo.AECEnv) and aec.unwrapped.cfg.knows_center
    assert uavswarm.uavswarm_v0.parallel_env().metadata["name"] == "uavswarm_v0"
    uavswarm.uavswarm_v0.register()  # idempotent, no "overriding" warning
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        uavswarm.uavswarm_v0.register()


def test_env_names_do_not_shadow_each_other():
    """``uavswarm.env`` is the AEC factory (no module of that name hides it); the implementation
    is ``uavswarm.swarm_env``, which ``uavswarm_v0`` re-exports and the registry points to."""
    from uavswarm import swarm_env

    assert uavswarm.env is uavswarm.uavswarm_v0.env is swarm_env.env
    assert uavswarm.parallel_env is uavswarm.uavswarm_v0.parallel_env
    assert uavswarm.raw_env is uavswarm.uavswarm_v0.raw_env
    assert inspect.isfunction(uavswarm.env)
    registration = pytest.importorskip("pettingzoo.env_registry.registration")  # >= 1.27
    aec_registry, parallel_registry = registration.aec_registry, registration.parallel_registry
    assert parallel_registry["uavswarm/uavswarm-v0"].entry_point == \
        "uavswarm.uavswarm_v0:parallel_env"
    assert aec_registry["uavswarm/uavswarm-v0"].entry_point == "uavswarm.uavswarm_v0:env"


# --------------------------------------------------------------------- spaces
def test_agents_spaces_and_metadata():
    env = uavswarm.parallel_env(collectors=2, intruders=3, knows_center=True)
    assert env.possible_agents == ["datacollector_0", "datacollector_1", "intruder_0",
                                   "intruder_1", "intruder_2"]
    assert env.metadata["name"] == "uavswarm_v0" and env.metadata["is_parallelizable"]
    assert env.metadata["render_modes"] == ["rgb_array", "human"]
    cfg = env.unwrapped.cfg
    for a in env.possible_agents:
        assert env.observation_space(a) is env.observation_space(a)
        assert env.action_space(a) is env.action_space(a)
    assert env.observation_space("datacollector_0").shape == (uavswarm.collector_obs_dim(cfg),)
    assert env.observation_space("intruder_0").shape == (uavswarm.intruder_obs_dim(cfg),)
    assert env.action_space("datacollector_1").n == cfg.n_actions
    assert env.action_space("intruder_2").n == cfg.intruder_headings
    obs, _ = env.reset(seed=1)
    for a, o in obs.items():
        assert o.dtype == np.float32 and o.shape == env.observation_space(a).shape
    with pytest.raises(UnknownAgentError, match="datacollector_7"):
        env.observation_space("datacollector_7")
    with pytest.raises(KeyError, match="nobody"):
        env.action_space("nobody")


@pytest.mark.parametrize("name", list(CONFIGS))
def test_every_observation_lies_in_its_space(name):
    env = uavswarm.parallel_env(**CONFIGS[name])
    rng = np.random.default_rng(0)
    lo = {k: np.full(env.observation_space(k).shape, np.inf) for k in env.possible_agents}
    hi = {k: np.full(env.observation_space(k).shape, -np.inf) for k in env.possible_agents}
    causes = set()
    for episode in range(24):
        for step in play(env, rng, seed=episode, options=OPTIONS.get(name),
                         p_random=1.0 if episode % 2 else 0.3):
            for agent, o in step[0].items():
                space = env.observation_space(agent)
                assert space.contains(o), (name, agent, o, space.low, space.high)
                lo[agent] = np.minimum(lo[agent], o)
                hi[agent] = np.maximum(hi[agent], o)
            causes |= {CAUSES[i["cause"]] for i in step[-1].values()}
    assert "lost" in causes, causes
    if name != "cramped":  # there, intruders end most episodes early
        assert "deadline" in causes, causes
        assert hi["datacollector_0"][2] == 1.0  # t/T reaches 1 on the deadline slot
    if name == "cramped":  # the lost slot really leaves [0, 1]; fast intruders' |v| > 1
        assert lo["datacollector_0"][:2].min() < 0 or hi["datacollector_0"][:2].max() > 1
        assert hi["intruder_0"][7] > 1 or lo["intruder_0"][7] < -1


def test_bounds_match_the_documented_layout():
    cfg = WorldConfig(knows_center=True)
    low, high = observation_bounds(cfg, "collector")
    assert low.shape == high.shape == (uavswarm.collector_obs_dim(cfg),)
    assert np.all(low < high)
    assert (low[2], high[2], low[4], high[4]) == (0, 1, -1, 1)
    ilow, ihigh = observation_bounds(cfg, "intruder")
    assert (ilow[:4] == [0, 0, -1, 0]).all() and (ihigh[:4] == 1).all()
    with pytest.raises(ValueError, match="kind"):
        observation_bounds(cfg, "ground_node")


# --------------------------------------------------------------------- determinism
def same(a, b) -> bool:
    """Equal values, types and dtypes, at any depth of dicts and tuples (infos hold arrays)."""
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
    if isinstance(a, (tuple, list)):
        return type(a) is type(b) and len(a) == len(b) and all(map(same, a, b))
    if isinstance(a, np.ndarray):
        return isinstance(b, np.ndarray) and a.dtype == b.dtype and np.array_equal(a, b)
    return type(a) is type(b) and a == b


def assert_same_episodes(a, b):
    assert len(a) == len(b)
    for sa, sb in zip(a, b):
        assert same(sa, sb), (sa, sb)


@pytest.mark.parametrize("name", ["paper", "two_collectors_no_intruders", "cramped"])
def test_same_seed_and_actions_give_identical_episodes(name):
    def run():
        env = uavswarm.parallel_env(**CONFIGS[name])
        rng = np.random.default_rng(42)
        # a seeded reset, then unseeded resets that continue the seeded stream
        return [play(env, rng, seed=7 if i == 0 else None, p_random=0.3) for i in range(4)]

    first, second = run(), run()
    for a, b in zip(first, second):
        assert_same_episodes(a, b)
    # successive episodes differ, and so does another seed
    c0 = "datacollector_0"
    assert not np.array_equal(first[1][0][0][c0], first[2][0][0][c0]) \
        or not same(first[1][0][1], first[2][0][1])
    env = uavswarm.parallel_env(**CONFIGS[name])
    env.reset(seed=7)
    t7 = env.unwrapped.task
    env.reset(seed=8)
    assert env.unwrapped.task != t7


def test_unseeded_envs_differ_and_copies_continue_the_same_stream():
    a, b = uavswarm.parallel_env(), uavswarm.parallel_env()
    a.reset()
    b.reset()
    assert a.unwrapped.episode_seed != b.unwrapped.episode_seed
    c = copy.deepcopy(a)
    a.reset()
    c.reset()
    assert a.unwrapped.episode_seed == c.unwrapped.episode_seed


# --------------------------------------------------------------------- the env is the core
@pytest.mark.parametrize("cfg_kw,starts", [
    ({}, None),
    ({"collectors": 2, "intruders": 2, "knows_center": True}, [[0.0, 0.0], [20.0, 0.0]]),
    ({"collision_check": "endpoint", "intruder_reward": "avoid", "intruders": 5}, None),
])
def test_env_equals_batched_core(cfg_kw, starts):
    """k separate envs and one Core with k rows (tasks and seeds as the env takes them) give
    identical observations, rewards, ends and infos, step by step."""
    seeds = [3, 11, 12, 2024]
    options = None if starts is None else {"collector_positions": starts}
    envs = [uavswarm.parallel_env(**cfg_kw) for _ in seeds]
    first = [e.reset(seed=s, options=options) for e, s in zip(envs, seeds)]
    cfg = envs[0].unwrapped.cfg
    C, N = cfg.collectors, cfg.intruders
    tasks = [e.unwrapped.task_for_seed(s) for e, s in zip(envs, seeds)]
    assert tasks == [e.unwrapped.task for e in envs]
    core = Core(cfg, batch_size=len(seeds))
    cp = None if starts is None else np.array([starts] * len(seeds))
    res = core.reset(tasks, seeds=seeds, collector_positions=cp)
    for b, (obs, _) in enumerate(first):
        for c in range(C):
            assert np.array_equal(obs[f"datacollector_{c}"], res.collector_obs[b, c])
        for n in range(N):
            assert np.array_equal(obs[f"intruder_{n}"], res.intruder_obs[b, n])
    rng = np.random.default_rng(5)
    steps = 0
    while any(e.agents for e in envs):
        a = wander(cfg, res.collector_obs, rng)
        ia = rng.integers(0, cfg.intruder_headings, (len(seeds), N))
        res = core.step(a, ia)
        steps += 1
        for b, e in enumerate(envs):
            if not e.agents:
                assert res.done[b]
                continue
            acts = {f"datacollector_{c}": int(a[b, c]) for c in range(C)}
            acts |= {f"intruder_{n}": int(ia[b, n]) for n in range(N)}
            obs, rew, term, trunc, infos = e.step({k: v for k, v in acts.items()
                                                   if k in e.agents})
            row = core.row_info(b)
            for c in range(C):
                name = f"datacollector_{c}"
                if name not in obs:
                    continue
                assert np.array_equal(obs[name], res.collector_obs[b, c])
                assert rew[name] == res.collector_reward[b, c]
                timeout = bool(res.terminated[b, c]) and row["cause"][c] == "deadline"
                assert trunc[name] == timeout  # the horizon is a time limit
                assert term[name] == (res.terminated[b, c] and not timeout)
                assert np.array_equal(infos[name]["position"], row["positions"][c])
                assert infos[name]["collected"] == res.collected[b, c]
                assert infos[name]["data_collected"] == row["data_collected"][c]
                assert infos[name]["gn"] == row["connected"][c]
                assert CAUSES[infos[name]["cause"]] == row["cause"][c]
                assert infos[name]["success"] is row["success"][c]
                assert infos[name]["episode_return"] == row["episode_return"][c]
            cut = res.done[b] and any(trunc.get(f"datacollector_{c}", False) for c in range(C))
            for n in range(N):
                name = f"intruder_{n}"
                assert np.array_equal(obs[name], res.intruder_obs[b, n])
                assert rew[name] == res.intruder_reward[b, n]
                assert term[name] == (res.done[b] and not cut) and trunc[name] == cut
                assert np.array_equal(infos[name]["position"], row["positions"][C + n])
            assert (not e.agents) == res.done[b]
    assert steps > 10


# --------------------------------------------------------------------- episode ends and infos
def straight(env):
    return {a: STRAIGHT if a.startswith("datacollector") else 0 for a in env.agents}


def test_goal_terminates_the_collector():
    env = uavswarm.parallel_env(intruders=0)  # heading π/4 from (0, 0) reaches the final area
    obs, infos = env.reset(seed=0)
    assert tuple(infos["datacollector_0"]) == uavswarm.swarm_env.INFO_KEYS
    n = 0
    while env.agents:
        obs, rew, term, trunc, infos = env.step(straight(env))
        n += 1
        if env.agents:
            assert infos["datacollector_0"]["success"] is False
            assert infos["datacollector_0"]["cause"] == 0
    info = infos["datacollector_0"]
    assert term == {"datacollector_0": True} and trunc == {"datacollector_0": False}
    assert CAUSES[info["cause"]] == "goal" and info["success"] is True and n == 10
    assert info["episode_return"] == pytest.approx(env.unwrapped.core.episode_return[0, 0])
    assert rew["datacollector_0"] > 0  # R_goal = ε Σc
    with pytest.warns(UserWarning, match="no live agents"):
        assert env.step({}) == ({}, {}, {}, {}, {})


def test_the_horizon_truncates_everyone_and_aec_counts_like_max_cycles():
    cfg = {"horizon": 4, "intruders": 2}
    env = uavswarm.parallel_env(**cfg)
    env.reset(seed=1)
    for _ in range(4):
        obs, rew, term, trunc, infos = env.step(straight(env))
    assert not env.agents
    # a time limit: every agent is truncated, none terminated (RLlib's __all__ of truncations)
    assert term == dict.fromkeys(["datacollector_0", "intruder_0", "intruder_1"], False)
    assert trunc == dict.fromkeys(["datacollector_0", "intruder_0", "intruder_1"], True)
    assert CAUSES[infos["datacollector_0"]["cause"]] == "deadline"
    assert not infos["datacollector_0"]["success"]
    collected = infos["datacollector_0"]["collected"]
    assert rew["datacollector_0"] == pytest.approx(-51 + 50 * collected)
    assert infos["intruder_0"]["data_collected"] == 0.0
    aec = uavswarm.env(**cfg)
    aec.reset(seed=1)
    counts = dict.fromkeys(aec.possible_agents, 0)
    for agent in aec.agent_iter():
        counts[agent] += 1
        _, _, term, trunc, _ = aec.last()
        aec.step(None if term or trunc else (STRAIGHT if agent == "datacollector_0" else 0))
    assert set(counts.values()) == {4 + 1}  # 4 slots, then the final step(None)


def test_lost_and_collision_causes_and_a_collector_leaving_early():
    env = uavswarm.parallel_env(intruders=0)
    env.reset(seed=0)
    _, rew, term, _, infos = env.step({"datacollector_0": 0})  # −60°: heading −15°, y < 0
    assert term["datacollector_0"] and CAUSES[infos["datacollector_0"]["cause"]] == "lost"
    assert rew["datacollector_0"] == -51.0
    # two collectors 0.5 m apart collide at once (and every collector starts at (0, 0))
    env = uavswarm.parallel_env(collectors=2, intruders=1)
    env.reset(seed=0, options={"collector_positions": [[0.0, 0.0], [0.5, 0.0]]})
    _, _, term, trunc, infos = env.step(straight(env))
    assert CAUSES[infos["datacollector_1"]["cause"]] == "collision" and term["intruder_0"]
    assert not any(trunc.values())  # the world ended before its horizon: terminated
    # one collector lost, the other keeps flying with the intruder
    env.reset(seed=0, options={"collector_positions": [[40.0, 0.0], [10.0, 10.0]]})
    _, _, term, _, infos = env.step({"datacollector_0": 0, "datacollector_1": STRAIGHT,
                                     "intruder_0": 0})
    assert term == {"datacollector_0": True, "datacollector_1": False, "intruder_0": False}
    assert env.agents == ["datacollector_1", "intruder_0"]
    # an action for the ended collector is ignored
    obs, _, _, _, _ = env.step({"datacollector_0": 4, "datacollector_1": STRAIGHT,
                                "intruder_0": 0})
    assert set(obs) == {"datacollector_1", "intruder_0"}


def test_missing_actions_warn_then_fly_straight_and_random_walk():
    env = uavswarm.parallel_env(intruders=2)
    env.reset(seed=4)
    x0, y0 = env.unwrapped.core.pos[0, 0]
    with pytest.warns(UserWarning, match="no action for"):
        _, _, _, _, infos = env.step({"intruder_0": 3})
    x1, y1 = infos["datacollector_0"]["position"]
    assert np.hypot(x1 - x0, y1 - y0) == pytest.approx(10.0, abs=1e-4)
    assert infos["datacollector_0"]["heading"] == pytest.approx(np.pi / 4)
    twin = uavswarm.parallel_env(intruders=2)  # the default actions are seeded too
    twin.reset(seed=4)
    with pytest.warns(UserWarning):
        _, _, _, _, infos2 = twin.step({"intruder_0": 3})
    assert same(infos2, infos)


# --------------------------------------------------------------------- bad input
def test_unknown_agent_key_raises_and_leaves_the_env_unchanged():
    env, twin = uavswarm.parallel_env(), uavswarm.parallel_env()
    env.reset(seed=9)
    twin.reset(seed=9)
    before = snapshot(env)
    acts = straight(env)
    with pytest.raises(UnknownAgentError, match="datacollector_3"):
        env.step(acts | {"datacollector_3": 0})
    assert repr(snapshot(env)) == repr(before)
    assert_same_episodes([env.step(acts)], [twin.step(acts)])


@pytest.mark.parametrize("bad", [5, -1, 2.0, 2.5, "1", None, True, np.array([1, 2]),
                                 np.float32(1)])
def test_action_outside_its_space_raises_naming_it(bad):
    env, twin = uavswarm.parallel_env(intruders=2), uavswarm.parallel_env(intruders=2)
    env.reset(seed=2)
    twin.reset(seed=2)
    before = snapshot(env)
    with pytest.raises(ValueError, match="datacollector_0") as err:
        env.step({"datacollector_0": bad, "intruder_0": 1, "intruder_1": 1})
    assert repr(bad) in str(err.value) or str(bad) in str(err.value)
    with pytest.raises(ValueError, match="intruder_1"):
        env.step({"datacollector_0": 0, "intruder_0": 1, "intruder_1": 8})
    assert repr(snapshot(env)) == repr(before)
    acts = {"datacollector_0": 1, "intruder_0": 1, "intruder_1": 7}
    assert_same_episodes([env.step(acts)], [twin.step(acts)])


def test_numpy_and_array_actions_are_accepted():
    env = uavswarm.parallel_env(intruders=1)
    env.reset(seed=0)
    env.step({"datacollector_0": np.int32(2), "intruder_0": np.array(3)})
    env.step({"datacollector_0": np.array([2], dtype=np.uint8), "intruder_0": np.int64(7)})


@pytest.mark.parametrize("kw,match", [
    ({"area_size": -1}, "area_size"),
    ({"horizon": 0}, "horizon"),
    ({"collision_check": "sometimes"}, "collision_check"),
    ({"no_such_key": 1}, "no_such_key"),
    ({"render_mode": "ansi"}, "render_mode"),
    ({"tasks": []}, "tasks"),
    ({"task_sampler": object()}, "sample_one"),
])
def test_bad_config_is_a_clear_error(kw, match):
    with pytest.raises(ConfigError, match=match):
        uavswarm.parallel_env(**kw)


def test_unknown_config_key_lists_the_known_ones():
    with pytest.raises(ConfigError, match="area_size.*render_mode|render_mode.*area_size"):
        uavswarm.parallel_env(aera_size=80)


def big_task(n):
    rng = np.random.default_rng(0)
    return Task(gn_positions=rng.uniform(0, 80, (n, 2)), gn_data=np.ones(n),
                cluster_center=(40.0, 40.0))


@pytest.mark.parametrize("options,match", [
    ({"task": big_task(9)}, "2\\^id_bits"),
    ({"task": Task(gn_positions=[[1.0, 1.0]], gn_data=[1.0], cluster_center=(90.0, 5.0))},
     "outside"),
    ({"task": "Task I"}, "Task"),
    ({"collector_positions": [[0.0, 0.0], [1.0, 1.0]]}, "shape"),
    ({"collector_positions": [[-3.0, 0.0]]}, "lie in"),
])
def test_bad_reset_options_raise_and_leave_the_env_unchanged(options, match):
    env = uavswarm.parallel_env()
    env.reset(seed=5)
    env.step(straight(env))
    before = snapshot(env)
    with pytest.raises(ConfigError, match=match):
        env.reset(seed=6, options=options)
    assert repr(snapshot(env)) == repr(before)


def test_bad_seed_and_order_errors():
    env = uavswarm.parallel_env()
    with pytest.raises(RuntimeError, match="before reset"):
        env.step({"datacollector_0": 0})
    with pytest.raises(RuntimeError, match="before reset"):
        uavswarm.parallel_env(render_mode="rgb_array").render()
    for seed in (-1, 1.5, "7"):
        with pytest.raises(ValueError, match="seed"):
            env.reset(seed=seed)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="dict"):
        env.step([0, 1, 2, 3])


def test_fixed_task_options_and_task_sets():
    cfg = WorldConfig()
    t1, t2 = TaskSampler(cfg).sample(2, seed=1)
    env = uavswarm.parallel_env()
    env.reset(seed=0, options={"task": t1})
    assert env.unwrapped.task is t1
    env.reset(seed=0, options={"task": t2.to_dict()})
    assert env.unwrapped.task == t2
    env = uavswarm.parallel_env(tasks=[t1, t2])
    seen = set()
    for s in range(12):
        env.reset(seed=s)
        assert env.unwrapped.task in (t1, t2)
        seen.add(id(env.unwrapped.task))
    assert len(seen) == 2
    with pytest.raises(ConfigError, match="2\\^id_bits"):
        uavswarm.parallel_env(tasks=[big_task(9)])
    with pytest.raises(ConfigError, match="either"):
        uavswarm.parallel_env(tasks=[t1], task_sampler=TaskSampler(cfg))


def test_aec_bad_action_raises_at_its_turn_and_state_is_kept():
    aec = uavswarm.env(intruders=2)
    aec.reset(seed=0)
    aec.step(STRAIGHT)  # datacollector_0
    assert aec.agent_selection == "intruder_0"
    with pytest.raises(ValueError, match="intruder_0"):
        aec.step(8)
    assert aec.agent_selection == "intruder_0"
    aec.step(1)
    aec.step(1)
    assert aec.agent_selection == "datacollector_0"
    assert aec.unwrapped.core.t[0] == 1


def test_core_is_exposed_and_is_the_state():
    env = uavswarm.parallel_env()
    env.reset(seed=0)
    assert isinstance(env.unwrapped.core, Core) and env.unwrapped.core.B == 1
    env.step(straight(env))
    assert env.unwrapped.core.t[0] == 1


def test_custom_task_sampler_and_a_bad_sampled_task():
    class Fixed:
        def __init__(self, task):
            self.task = task

        def sample_one(self, rng):
            return self.task

    good = TaskSampler(WorldConfig()).sample(1, seed=0)[0]
    env = uavswarm.parallel_env(task_sampler=Fixed(good))
    env.reset(seed=1)
    assert env.unwrapped.task is good
    env.reset()
    bad = uavswarm.parallel_env(task_sampler=Fixed(big_task(9)))
    with pytest.raises(ConfigError, match="2\\^id_bits"):
        bad.reset(seed=1)
    env.unwrapped._sampler = Fixed(big_task(9))
    state = env.unwrapped._seeder.bit_generator.state
    with pytest.raises(ConfigError):
        env.reset()  # unseeded: the seed stream is rewound, so a retry draws the same seed
    assert env.unwrapped._seeder.bit_generator.state == state
