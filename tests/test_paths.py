"""``intruder_paths = "per_task"``: intruders fixed per task (docs/model.md §7).

Every episode of a task meets the same intruder starts and walk, in every row of the batched
core (autoreset included), in the PettingZoo env and through the rollout; different tasks meet
different ones; given intruder actions still override the walk; the default is unchanged."""

import warnings

import numpy as np
import pytest
from pettingzoo.test import api_test, parallel_api_test

import uavswarm
from agents.baselines import StraightToGoal
from agents.rollout import Trajectories, rollout
from uavswarm import ConfigError, Core, Task, TaskSampler, WorldConfig
from uavswarm.core import task_paths
from uavswarm.vector import CollectorVectorEnv
from uavswarm.wrappers import RandomWalk, with_random_intruders

PER_TASK = WorldConfig(intruder_paths="per_task", intruders=3)


def test_the_option_is_validated_and_the_default_is_per_episode():
    assert WorldConfig().intruder_paths == "per_episode"
    with pytest.raises(ConfigError, match=r"intruder_paths must be one of .*'per_run'"):
        WorldConfig(intruder_paths="per_run")


def test_a_tasks_seed_is_a_digest_of_its_data():
    a, b = TaskSampler(WorldConfig()).sample(2, 0)
    again = Task.from_dict(a.to_dict())
    assert a.seed == again.seed != b.seed
    assert 0 <= a.seed < 2 ** 63
    moved = Task.from_dict({**a.to_dict(), "gn_data": [2.0] * a.n_gns})
    assert moved.seed != a.seed
    # pinned: the seed must not change between versions (saved task sets keep their paths)
    hand = Task(gn_positions=[[10.0, 20.0]], gn_data=[1.0], cluster_center=[10.0, 20.0])
    assert hand.seed == 3979383336541827188


def test_task_paths_are_deterministic_in_the_area_and_differ_between_tasks():
    a, b = TaskSampler(PER_TASK).sample(2, 1)
    pa, pb = task_paths(a, PER_TASK), task_paths(b, PER_TASK)
    assert pa.positions.shape == (3, 2) and pa.headings.shape == (3,)
    assert pa.walk.shape == (PER_TASK.horizon, 3)
    assert np.all((pa.positions >= 0) & (pa.positions <= PER_TASK.area_size))
    assert np.all((pa.walk >= 0) & (pa.walk < PER_TASK.intruder_headings))
    for x, y in zip(pa, task_paths(a, PER_TASK)):
        np.testing.assert_array_equal(x, y)
    assert not np.array_equal(pa.positions, pb.positions)
    assert not np.array_equal(pa.walk, pb.walk)


def intruder_record(core: Core, tasks, steps: int, seed: int) -> dict:
    """``{(index in tasks, slot t): intruder positions [N, 2]}`` over ``steps`` autoreset steps
    with random collector actions, asserting that every row and episode that reaches (k, t)
    saw the same positions there."""
    rng = np.random.default_rng(seed)
    key = {t.seed: k for k, t in enumerate(tasks)}
    seen: dict = {}
    episodes = 0
    for _ in range(steps):
        pos, t = core.pos[:, core.C:], core.t
        for b in range(core.B):
            k = (key[core.tasks[b].seed], int(t[b]))
            if k in seen:
                np.testing.assert_array_equal(pos[b], seen[k], err_msg=str(k))
            else:
                seen[k] = pos[b]
        res = core.step(rng.integers(0, core.cfg.n_actions, (core.B, core.C)), autoreset=True)
        episodes += int(res.done.sum())
    assert episodes > core.B  # rows were reset by autoreset, more than once on average
    return seen


def test_core_rows_of_one_task_share_the_paths_across_autoresets():
    tasks = TaskSampler(PER_TASK).sample(2, 4)
    core = Core(PER_TASK, batch_size=6)
    core.reset([tasks[0], tasks[1]] * 3, seed=1)
    seen = intruder_record(core, tasks, 150, 0)
    # a second core, other seeds, the tasks in other rows: the same paths again
    other = Core(PER_TASK, batch_size=3)
    other.reset([tasks[1], tasks[0], tasks[1]], seeds=[7, 8, 9])
    seen2 = intruder_record(other, tasks, 120, 1)
    for k in set(seen) & set(seen2):
        np.testing.assert_array_equal(seen[k], seen2[k])
    common = set(seen) & set(seen2)
    assert len(common) >= 20 and {k for k, _ in common} == {0, 1}
    assert not np.array_equal(seen[(0, 0)], seen[(1, 0)])  # two tasks, two sets of starts
    assert not np.array_equal(seen[(0, 5)] - seen[(0, 4)], seen[(1, 5)] - seen[(1, 4)])


def test_per_episode_draws_fresh_intruders_for_the_same_task():
    task = TaskSampler(WorldConfig()).sample(1, 4)[0]
    core = Core(WorldConfig(), batch_size=2)
    core.reset(task, seed=1)
    assert not np.array_equal(core.pos[0, 1:], core.pos[1, 1:])


def test_given_intruder_actions_override_the_walk_but_not_the_starts():
    task = TaskSampler(PER_TASK).sample(1, 2)[0]
    path = task_paths(task, PER_TASK)
    core = Core(PER_TASK, batch_size=2)
    core.reset(task, seed=0)
    np.testing.assert_allclose(core.pos[:, 1:], np.stack([path.positions] * 2), atol=1e-5)
    walk = core.intruder_walk()
    np.testing.assert_array_equal(walk, np.stack([path.walk[0]] * 2))
    before = core.pos[:, 1:].astype(np.float64)
    core.step(np.full((2, 1), 2), np.zeros((2, 3), np.int64))  # every intruder flies east
    moved = core.pos[:, 1:] - before
    L = PER_TASK.area_size
    east = np.where(before[..., 0] + 5 <= L, 5.0, (L - before[..., 0]) - (before[..., 0] + 5 - L))
    np.testing.assert_allclose(moved[..., 0], east, atol=1e-4)
    np.testing.assert_allclose(moved[..., 1], 0, atol=1e-4)
    np.testing.assert_array_equal(core.intruder_walk(), np.stack([path.walk[1]] * 2))


def env_intruder_path(env, task, seed) -> np.ndarray:
    """[T', N, 2] the intruders' positions over one episode of ``task`` (collectors straight
    on, intruders' actions left out), no warning allowed."""
    obs, infos = env.reset(seed=seed, options={"task": task})
    path = [[infos[a]["position"] for a in env.intruders]]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        while env.agents:
            obs, _, _, _, infos = env.step({a: 2 for a in env.agents
                                            if a.startswith("datacollector_")})
            if env.agents:
                path.append([infos[a]["position"] for a in env.intruders])
    return np.array(path)


def test_env_reset_with_one_task_repeats_the_paths_and_matches_the_core():
    env = uavswarm.parallel_env(intruder_paths="per_task", intruders=3)
    a, b = TaskSampler(env.cfg).sample(2, 5)
    p1, p2 = env_intruder_path(env, a, 0), env_intruder_path(env, a, 123)
    n = min(len(p1), len(p2))
    assert n >= 5
    np.testing.assert_array_equal(p1[:n], p2[:n])
    q = env_intruder_path(env, b, 0)
    assert not np.allclose(q[0], p1[0])
    # the batched core plays the same task's intruders the same way
    core = Core(env.cfg, batch_size=1)
    core.reset(a, seed=99)
    for t in range(n):
        np.testing.assert_allclose(core.pos[0, 1:], p1[t], atol=1e-4)
        core.step(np.full((1, 1), 2))


def test_env_per_episode_still_warns_and_walks_from_the_episode_seed():
    env = uavswarm.parallel_env(intruders=2)
    task = TaskSampler(env.cfg).sample(1, 5)[0]
    env.reset(seed=0, options={"task": task})
    with pytest.warns(UserWarning, match="intruder random-walks"):
        env.step({"datacollector_0": 2})
    first = env.core.pos[0, 1:].copy()
    env.reset(seed=1, options={"task": task})
    assert not np.allclose(env.core.pos[0, 1:], first)


def test_with_random_intruders_plays_the_tasks_walk():
    task = TaskSampler(PER_TASK).sample(1, 6)[0]
    paths = []
    for seed in (0, 1):
        env = with_random_intruders(uavswarm.parallel_env(intruder_paths="per_task"), seed=seed)
        env.reset(seed=seed, options={"task": task})
        core, pos = env.unwrapped.core, []
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            for _ in range(6):
                pos.append(core.pos[0, 1:].copy())
                env.step({"datacollector_0": 2})
        paths.append(np.array(pos))
    np.testing.assert_array_equal(paths[0], paths[1])


@pytest.mark.parametrize("record", [False, True])
def test_rollout_episodes_of_a_task_meet_the_same_intruders(record):
    cfg = PER_TASK
    tasks = TaskSampler(cfg).sample(2, 8)
    rec = Trajectories()
    out = rollout(cfg, tasks, StraightToGoal(cfg), 4, 3, record_intruders=record, recorder=rec)
    pos, pres = rec.positions[..., cfg.collectors:, :], rec.present[..., cfg.collectors:]
    for k in range(2):
        for e in range(1, 4):
            both = pres[k, 0] & pres[k, e]  # [T+1, N] slots both episodes were flying
            assert both[:3].all()
            np.testing.assert_array_equal(pos[k, 0][both], pos[k, e][both])
    assert not np.allclose(pos[0, 0, 0], pos[1, 0, 0])
    if record:  # the intruders' recorded actions are the tasks' walks
        walk = task_paths(tasks[0], cfg).walk
        acts = out.intruder_rows.actions[0].numpy()  # [E·N, T], episode-major
        np.testing.assert_array_equal(acts[:3, :2].T, walk[:2])


def test_per_task_env_passes_the_api_tests_and_works_without_intruders():
    kw = {"intruder_paths": "per_task", "collectors": 2, "intruders": 2}
    parallel_api_test(uavswarm.parallel_env(**kw), num_cycles=60)
    api_test(uavswarm.env(**kw), num_cycles=60)
    cfg = WorldConfig(intruder_paths="per_task", intruders=0)
    core = Core(cfg, batch_size=2)
    core.reset(TaskSampler(cfg).sample(2, 0), seed=0)
    assert core.intruder_walk().shape == (2, 0)
    res = core.step(np.full((2, 1), 2))
    assert res.intruder_obs.shape[:2] == (2, 0)


def test_vector_env_sub_envs_of_one_task_share_the_paths():
    cfg = WorldConfig(intruder_paths="per_task", intruders=2)
    task = TaskSampler(cfg).sample(1, 3)[0]
    plain = CollectorVectorEnv(3, tasks=[task], intruder_paths="per_task", intruders=2)
    mixed = CollectorVectorEnv(3, tasks=[task], intruder_paths="per_task", intruders=2,
                               policies={"intruder_1": RandomWalk(cfg)})
    for venv in (plain, mixed):
        venv.reset(seed=0)
        for _ in range(4):
            pos = venv.core.pos[:, 1:]
            np.testing.assert_array_equal(pos[0, 0], pos[1, 0])  # intruder 0: the task's walk
            np.testing.assert_array_equal(pos[0, 0], pos[2, 0])
            venv.step(np.full(3, 2))
    np.testing.assert_array_equal(plain.core.pos[:, 1], mixed.core.pos[:, 1])
