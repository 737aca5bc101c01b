"""The scripted policies of ``agents.baselines`` and the rollout's ``Policy`` path: any policy
object played by ``agents.rollout.rollout``, with the trajectories recorded."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agents.baselines import (
    NearestGNOracle,
    NoTurn,
    Pursuer,
    RandomCollector,
    StraightToGoal,
    baseline_collector,
)
from agents.policy import PolicySpec, TorchPolicy, init_params
from agents.rollout import Trajectories, rollout
from uavswarm import ConfigError, Core, TaskSampler, WorldConfig

CFG = WorldConfig(intruders=4, horizon=20)
TASKS = TaskSampler(CFG).sample(3, 0)
SPEC = PolicySpec.for_collector(CFG)
ISPEC = PolicySpec.for_intruder(CFG)

# What the separate episode loop ``scenarios.play.play(CFG, TASKS, collector, 4, 11,
# intruders=..., record=True)`` returned before the rollout became the only loop (recorded from
# that code): cause, length, episode return and data collected per [task, episode], and the sum
# of every recorded position (metres).
PLAYED = {
    "straight-pursuer": dict(
        cause=[[1] * 4] * 3, length=[[10] * 4] * 3,
        ret=[[171.7234] * 4, [-0.6453] * 4, [390.0] * 4],
        data=[[1.8172] * 4, [0.0935] * 4, [4.0] * 4], pos=50613.743, slots=11),
    "random-walk": dict(
        cause=[[3] * 4] * 3, length=[[4, 2, 2, 1], [9, 1, 15, 1], [5, 1, 3, 1]],
        ret=[[10.3461, -25.9855, -25.9855, -51.0], [91.0, -51.0, 80.3471, -51.0],
             [-54.3072, -51.0, -52.8089, -51.0]],
        data=[[1.2869, 0.5203, 0.5203, 0.0], [3.0, 0.0, 2.9069, 0.0],
              [0.0139, 0.0, 0.0038, 0.0]], pos=63295.219, slots=16),
    "greedy-mixed": dict(
        cause=[[2, 1, 1, 1], [1, 1, 3, 3], [1, 1, 1, 1]],
        length=[[3, 10, 10, 10], [10, 10, 10, 12], [10, 10, 10, 10]],
        ret=[[24.7008, 171.7234, 171.7234, 171.7234], [-0.6453, -0.6453, -56.3029, -58.2094],
             [390.0] * 4],
        data=[[1.554, 1.8172, 1.8172, 1.8172], [0.0935, 0.0935, 0.0739, 0.0758], [4.0] * 4],
        pos=57229.632, slots=13),
}


def players(name: str):
    collector, intruders = name.split("-")
    c = {"straight": StraightToGoal(CFG), "random": RandomCollector(CFG),
         "greedy": TorchPolicy(init_params(SPEC, 1, seed=3), SPEC)}[collector]
    i = {"pursuer": Pursuer(CFG), "walk": None,
         "mixed": {0: Pursuer(CFG), 2: TorchPolicy(init_params(ISPEC, 1, seed=4), ISPEC)}}
    return c, i[intruders]


@pytest.mark.parametrize("name", sorted(PLAYED))
def test_the_policy_path_plays_the_episodes_of_the_former_play_loop(name):
    collector, intruders = players(name)
    rec = Trajectories(snapshot_rows=[0, 5])
    r = rollout(CFG, TASKS, collector, 4, 11, intruders=intruders, recorder=rec)
    want = PLAYED[name]
    np.testing.assert_array_equal(r.cause, want["cause"])
    np.testing.assert_array_equal(r.length, want["length"])
    np.testing.assert_allclose(r.episode_return, want["ret"], atol=1e-4)
    np.testing.assert_allclose(r.data_collected, want["data"], atol=1e-4)
    assert rec.positions.shape == (3, 4, want["slots"], CFG.n_uavs, 2)
    assert rec.present.shape == rec.positions.shape[:-1]
    assert math.isclose(rec.positions.astype(np.float64).sum(), want["pos"], abs_tol=1e-2)
    assert np.allclose(rec.positions[:, :, 0, 0], 0.0)  # collectors start at (0, 0)
    for b in (0, 5):  # a snapshot per slot until the row's collector ended
        k, e = divmod(b, 4)
        assert len(rec.snapshots[b]) == int(r.length[k, e]) + 1
        np.testing.assert_array_equal(rec.snapshots[b][-1].positions,
                                      rec.positions[k, e, int(r.length[k, e])])


def test_a_greedy_torch_policy_plays_like_its_parameters():
    p = init_params(SPEC, 1, seed=3)
    for intr in (None, Pursuer(CFG)):
        a = rollout(CFG, TASKS, p, 4, 11, greedy=True, intruders=intr)
        b = rollout(CFG, TASKS, TorchPolicy(p, SPEC), 4, 11, intruders=intr)
        for name in ("episode_return", "cause", "length", "data_collected"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
        assert a.obs.equal(b.obs) and a.actions.equal(b.actions) and a.mask.equal(b.mask)


def test_a_recorder_changes_nothing():
    p = init_params(SPEC, 1, seed=3)
    a = rollout(CFG, TASKS, p, 2, 5)
    b = rollout(CFG, TASKS, p, 2, 5, recorder=Trajectories())
    assert a.obs.equal(b.obs) and np.array_equal(a.episode_return, b.episode_return)


def test_a_collector_that_is_no_policy_is_refused():
    with pytest.raises(ConfigError, match="Policy"):
        rollout(CFG, TASKS, object(), 1, 0)
    with pytest.raises(ValueError, match="outside Discrete"):  # the core checks its actions
        rollout(CFG, TASKS, NoTurnOutOfRange(CFG), 1, 0)


class NoTurnOutOfRange(NoTurn):
    def act(self, obs, rng):
        return super().act(obs, rng) + self.cfg.n_actions


def test_builtin_players():
    cfg = WorldConfig(intruders=0)
    tasks = TaskSampler(cfg).sample(4, 1)
    straight = rollout(cfg, tasks, StraightToGoal(cfg), 2, 0)
    assert straight.success.all()  # nothing in the way: it always arrives
    rnd = rollout(cfg, tasks, RandomCollector(cfg), 5, 0)
    assert rnd.success.mean() < 0.5
    cfg = WorldConfig(intruders=2)
    obs = np.zeros((2, 4 + 5 * cfg.max_sensed), np.float32)
    obs[:, :2] = 0.5
    obs[0, 4:7] = (1.0, 0.5, 0.6)  # a UAV sensed straight "north"
    a = Pursuer(cfg).act(obs, np.random.default_rng(0))
    assert a[0] == 2  # heading 2·2π/8 = π/2
    assert 0 <= a[1] < cfg.intruder_headings
    assert math.isclose(cfg.turn_angles[StraightToGoal(cfg).act(
        np.array([[0, 0, 0, 0, 0.25] + [0] * 14], np.float32), None)[0]], 0.0, abs_tol=1e-9)
    assert repr(StraightToGoal(cfg)) == "StraightToGoal()"
    assert isinstance(baseline_collector("random", cfg), RandomCollector)
    with pytest.raises(ConfigError, match="'nope'.*straight, random"):
        baseline_collector("nope", cfg)


def test_the_oracle_collects_more_than_the_diagonal():
    cfg = WorldConfig(intruders=0)
    tasks = TaskSampler(cfg).sample(6, 2)
    diagonal = rollout(cfg, tasks, NoTurn(cfg), 1, 0)
    assert diagonal.success.all()  # no turn from the start: the diagonal to the final area
    core = Core(cfg, len(tasks))
    oracle = rollout(cfg, tasks, NearestGNOracle(cfg, core), 1, 0, core=core)
    assert oracle.data_collected.mean() > diagonal.data_collected.mean() + 0.5
    with pytest.raises(ConfigError, match="bound to a core of 6 rows"):
        rollout(cfg, tasks, NearestGNOracle(cfg, core), 2, 0)  # a fresh core of 12 rows


def test_the_scenario_layer_knows_the_same_collectors():
    # scenarios.scenario keeps its own list so that reading a scenario never imports torch
    from agents.baselines import BUILTIN_COLLECTORS
    from scenarios.sections import COLLECTORS

    assert tuple(COLLECTORS) == tuple(BUILTIN_COLLECTORS)
