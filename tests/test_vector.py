"""The batched Gymnasium face: ``make_vec(..., "vector_entry_point")`` is a ``VectorEnv`` over one
core that honours Gymnasium's vector contract (spaces, seeding, next-step autoreset, infos,
fresh arrays, Gymnasium's vector wrappers) and agrees with the ``"sync"`` vectoriser."""

import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import data_equivalence
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

import uavswarm
from uavswarm import CAUSES, ConfigError
from uavswarm.swarm_env import INFO_KEYS, UnknownAgentError, UnknownArgumentError
from uavswarm.vector import CollectorVectorEnv

ID = "uavswarm/Collector-v0"


@pytest.fixture(autouse=True)
def _quiet():
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", category=DeprecationWarning)
        yield


def make(n=4, **kw):
    return gymnasium.make_vec(ID, num_envs=n, vectorization_mode="vector_entry_point", **kw)


def test_make_vec_gives_the_batched_env_with_batched_spaces():
    env = make(5, intruders=2)
    assert isinstance(env, VectorEnv) and isinstance(env.unwrapped, CollectorVectorEnv)
    assert env.unwrapped.core.B == 5 and env.num_envs == 5
    assert env.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP
    single = gymnasium.make(ID, intruders=2)
    assert env.single_observation_space == single.observation_space
    assert env.single_action_space == single.action_space
    assert env.observation_space == batch_space(single.observation_space, 5)
    assert env.action_space == batch_space(single.action_space, 5)
    assert env.spec.id == ID and env.spec.kwargs["vectorization_mode"] == "vector_entry_point"
    # with no vectorization_mode the vector entry point is Gymnasium's choice too
    assert isinstance(gymnasium.make_vec(ID, num_envs=2).unwrapped, CollectorVectorEnv)


def test_first_observations_and_infos_equal_the_sync_vector_env():
    ours, sync = make(6, knows_center=True), gymnasium.make_vec(
        ID, num_envs=6, vectorization_mode="sync", knows_center=True)
    (o1, i1), (o2, i2) = ours.reset(seed=11), sync.reset(seed=11)
    assert o1.dtype == o2.dtype == np.float32
    assert data_equivalence(o1, o2, exact=True)
    assert data_equivalence(i1, i2, exact=True)  # same keys, dtypes, shapes and _masks
    assert not np.array_equal(o1[0], o1[1])  # seed + b: every sub-env its own task


def play(env, steps, seed=0):
    obs, infos = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    out = [(obs, infos)]
    for _ in range(steps):
        out.append(env.step(rng.integers(0, env.single_action_space.n, env.num_envs)))
    return out


def test_seeded_runs_are_identical_and_arrays_are_fresh():
    a, b = play(make(3), 60, seed=2), play(make(3), 60, seed=2)
    assert data_equivalence(a, b, exact=True)
    c = play(make(3), 60, seed=3)
    assert not data_equivalence(a, c)
    env = make(3)
    obs, _ = env.reset(seed=0)
    keep = obs.copy()
    obs2, *_ = env.step(np.zeros(3, np.int64))
    assert np.array_equal(obs, keep) and obs2 is not obs  # the env does not reuse its outputs


def test_next_step_autoreset_contract():
    env = make(8, intruders=3)
    out = play(env, 150, seed=5)
    t_field = env.unwrapped.core.collector_obs_layout.time
    ends = resets = 0
    for obs, rew, term, trunc, infos in out[1:]:
        assert obs in env.observation_space and obs.dtype == np.float32
        assert rew.dtype == np.float64 and not (term & trunc).any()
        assert np.array_equal(trunc, (term | trunc) & (infos["cause"] == CAUSES.index("deadline")))
        assert set(infos) == set(INFO_KEYS) | {f"_{k}" for k in INFO_KEYS}
        assert infos["position"].shape == (8, 2) and all(infos[f"_{k}"].all() for k in INFO_KEYS)
    for (_, _, term1, trunc1, infos), (obs, rew, term2, trunc2, infos2) in zip(out[1:], out[2:]):
        term = term1 | trunc1
        for b in np.flatnonzero(term):  # the step after an end: the new episode's first obs
            ends += 1
            assert CAUSES[infos["cause"][b]] in ("goal", "collision", "lost", "deadline")
            assert rew[b] == 0 and not term2[b] and not trunc2[b]
            assert obs[b, t_field] == 0 and infos2["t"][b] == 0 and infos2["cause"][b] == 0
            resets += 1
        live = ~term
        assert np.all(infos2["t"][live] == infos["t"][live] + 1)
    assert ends >= 20 and resets == ends


def test_gymnasium_vector_wrappers_accept_it():
    env = gymnasium.wrappers.vector.RecordEpisodeStatistics(
        gymnasium.wrappers.vector.NormalizeObservation(make(4)))
    env.reset(seed=0)
    done = 0
    for _ in range(80):
        _, _, term, trunc, infos = env.step(env.action_space.sample())
        done += int((term | trunc).sum())
        if "episode" in infos:
            assert np.all(infos["episode"]["l"][infos["_episode"]] >= 1)
    assert done > 0


class Always:
    def __init__(self, action):
        self.action, self.calls = action, []

    def act(self, obs, rng):
        self.calls.append(obs.shape)
        return np.full(obs.shape[0], self.action, np.int64)


def test_policies_play_the_other_agents_batched():
    walker, partner = Always(0), Always(2)
    env = make(4, collectors=2, intruders=3, collector_spacing=30.0,
               policies={"datacollector_1": partner, "intruder_0": walker, "intruder_2": walker})
    env.reset(seed=0)
    env.step(np.full(4, 2))
    D_i = uavswarm.intruder_obs_dim(env.unwrapped.cfg)
    assert walker.calls == [(8, D_i)] and partner.calls[0][0] == 4  # one call per policy
    core = env.unwrapped.core
    np.testing.assert_allclose(core.heading[:, 2], 0.0, atol=1e-6)  # intruder_0: heading 0
    straight = make(2, collectors=2, intruders=0)  # another collector flies straight on
    straight.reset(seed=0)
    straight.step(np.zeros(2, np.int64))
    np.testing.assert_allclose(straight.unwrapped.core.heading[:, 1], np.pi / 4, rtol=1e-6)


def test_bad_arguments_and_actions():
    with pytest.raises(UnknownArgumentError, match="unexpected keyword argument 'frameskip'"):
        make(2, frameskip=4)
    with pytest.raises(TypeError):
        make(2, frameskip=4)
    with pytest.raises(ConfigError, match="num_envs"):
        CollectorVectorEnv(0)
    with pytest.raises(UnknownAgentError, match="collectors"):
        make(2, agent="intruder_0")
    env = make(2, max_cycles=7)
    assert env.unwrapped.cfg.horizon == 7
    with pytest.raises(RuntimeError, match="before reset"):
        env.step(np.zeros(2, np.int64))
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(3, np.int64))
    with pytest.raises(ValueError, match="outside"):
        env.step(np.array([0, 5]))
    with pytest.raises(ConfigError, match="seeds"):
        env.reset(seed=[1, 2, 3])
    env.reset(seed=[4, 9])


def test_a_scalar_seed_is_checked_as_the_parallel_env_checks_it():
    env = make(2)
    with pytest.raises(ConfigError) as ours:
        env.reset(seed=1.5)  # was TypeError: 'float' object is not iterable
    with pytest.raises(ConfigError) as theirs:
        uavswarm.parallel_env().reset(seed=1.5)
    assert str(ours.value) == str(theirs.value) and "1.5" in str(ours.value)


def test_per_task_random_walk_intruder_is_left_to_the_task_walk():
    # per_task: ScriptedAgents (and so CollectorGymEnv) leave a RandomWalk intruder to its
    # task's walk; each sub-env must be that CollectorGymEnv
    from uavswarm.wrappers import CollectorGymEnv, RandomWalk

    cfg = uavswarm.WorldConfig(intruder_paths="per_task")
    plain = CollectorVectorEnv(2, intruder_paths="per_task")
    walked = CollectorVectorEnv(2, intruder_paths="per_task",
                                policies={"intruder_0": RandomWalk(cfg)})
    gym = CollectorGymEnv(intruder_paths="per_task", policies={"intruder_0": RandomWalk(cfg)})
    plain.reset(seed=1), walked.reset(seed=1), gym.reset(seed=1)
    for _ in range(3):
        plain.step(np.array([2, 2])), walked.step(np.array([2, 2])), gym.step(2)
    np.testing.assert_array_equal(walked.core.pos, plain.core.pos)
    np.testing.assert_array_equal(walked.core.pos[0], gym.world.core.pos[0])


def test_rgb_array_render_gives_a_frame_per_sub_env():
    env = make(3, intruders=2, render_mode="rgb_array")
    assert env.render_mode == "rgb_array" and "rgb_array" in env.metadata["render_modes"]
    with pytest.raises(RuntimeError, match="before reset"):
        env.render()
    env.reset(seed=0)
    for _ in range(3):
        env.step(np.full(3, 2))
    frames = env.render()
    assert len(frames) == 3 and all(f.dtype == np.uint8 and f.ndim == 3 for f in frames)
    assert not np.array_equal(frames[0], frames[1])  # each sub-env its own task and intruders
    one = uavswarm.CollectorGymEnv(intruders=2, render_mode="rgb_array")
    one.reset(seed=0)
    assert one.render().shape == frames[0].shape
    env.close()
    with pytest.raises(ConfigError, match="render_mode"):
        make(2, render_mode="human")
    with pytest.warns(UserWarning, match="without a render_mode"):
        assert make(2).render() is None


def _until_an_end(env, seed=3, limit=60):
    obs, _ = env.reset(seed=seed)
    for _ in range(limit):
        out = env.step(np.full(env.num_envs, 2))
        if (out[2] | out[3]).any():
            return out
    raise AssertionError("no sub-env ended")


def test_same_step_autoreset_gives_the_final_observation_in_the_infos():
    nxt = make(6, intruders=3)
    same = make(6, intruders=3, autoreset_mode=AutoresetMode.SAME_STEP)
    assert same.autoreset_mode is AutoresetMode.SAME_STEP
    assert same.metadata["autoreset_mode"] is AutoresetMode.SAME_STEP
    assert nxt.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP  # not shared
    a, b = _until_an_end(nxt), _until_an_end(same)
    ended = a[2] | a[3]
    for x, y in zip(a[1:4], b[1:4]):  # rewards and flags: the ending episode's
        assert np.array_equal(x, y)
    infos = b[4]
    assert np.array_equal(infos["_final_obs"], ended) and np.array_equal(infos["_final_info"],
                                                                         ended)
    t_field = same.unwrapped.core.collector_obs_layout.time
    for k in np.flatnonzero(ended):
        assert np.array_equal(infos["final_obs"][k], a[0][k])  # the last observation
        assert infos["final_info"]["cause"][k] == a[4]["cause"][k] != 0
        assert b[0][k, t_field] == 0 and infos["t"][k] == 0  # the new episode's first
    live = ~ended
    assert np.array_equal(b[0][live], a[0][live])
    assert all(v is None for v in infos["final_obs"][live])


def test_disabled_autoreset_freezes_until_a_reset_mask():
    env = make(4, intruders=2, autoreset_mode="Disabled")
    _, _, term, trunc, infos = _until_an_end(env)
    ended = term | trunc
    frozen = env.unwrapped.core.pos[ended]
    obs, rew, term2, trunc2, _ = env.step(np.full(4, 2))
    assert not (term2 | trunc2)[ended].any() and np.all(rew[ended] == 0)
    assert np.array_equal(env.unwrapped.core.pos[ended], frozen)
    t_field = env.unwrapped.core.collector_obs_layout.time
    before = obs.copy()
    obs, infos = env.reset(options={"reset_mask": ended})
    assert np.all(obs[ended, t_field] == 0) and np.all(infos["t"][ended] == 0)
    assert np.array_equal(obs[~ended], before[~ended])  # the others are untouched
    state = env.unwrapped.core.pos.copy()
    for bad, match in [(ended.astype(int), "bool array"), (np.ones(3, bool), r"shape \[4\]"),
                       (np.zeros(4, bool), "one sub-env"), ([True] * 4, "numpy bool")]:
        with pytest.raises(ConfigError, match=match):
            env.reset(options={"reset_mask": bad})
    with pytest.raises(ConfigError, match="no seed"):
        env.reset(seed=1, options={"reset_mask": ended})
    with pytest.raises(ConfigError, match="unknown option"):
        env.reset(options={"task": 1})
    assert np.array_equal(env.unwrapped.core.pos, state)  # nothing changed
    with pytest.raises(ConfigError, match="autoreset_mode must be one of"):
        make(2, autoreset_mode="sometimes")


@pytest.mark.parametrize("mode", [AutoresetMode.SAME_STEP, AutoresetMode.DISABLED])
def test_torchrl_gym_wrapper_takes_the_same_step_and_disabled_modes(mode):
    libs = pytest.importorskip("torchrl.envs.libs.gym")
    env = libs.GymWrapper(make(4, intruders=2, autoreset_mode=mode))
    td = env.rollout(60, break_when_any_done=False)
    assert td.batch_size == (4, 60) and td["next", "done"].any()
    assert td["next", "reward"].shape == (4, 60, 1)
