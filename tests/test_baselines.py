"""The scripted policies of ``agents.baselines`` and the rollout's ``Policy`` path: any policy
object played by ``agents.rollout.rollout``, with the trajectories recorded."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agents.baselines import (
    Avoider,
    NearestGNOracle,
    NoTurn,
    Pursuer,
    RandomCollector,
    StraightToGoal,
    baseline_collector,
)
from agents.policy import PolicySpec, TorchPolicy, init_params
from agents.rollout import Trajectories, count_encounters, rollout
from uavswarm import ConfigError, Core, TaskSampler, WorldConfig
from uavswarm.layout import observation_layout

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
    collector, intruder_policies = players(name)
    rec = Trajectories(snapshot_rows=[0, 5])
    r = rollout(CFG, TASKS, collector, 4, 11, intruder_policies=intruder_policies, recorder=rec)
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


def test_rollout_plays_the_intruder_policies_given():
    """``rollout(..., intruder_policies=Pursuer(cfg))``: every slot in which an intruder senses
    a UAV, it takes the pursuer's heading for the observation it acted on; the keyword of the
    count (``intruders=``) is not taken for the policies."""
    cfg = WorldConfig(intruders=6, sensing_range=20.0, horizon=20)
    tasks = TaskSampler(cfg).sample(3, 0)
    pursuer = Pursuer(cfg)
    r = rollout(cfg, tasks, StraightToGoal(cfg), 4, 7, intruder_policies=pursuer,
                record_intruders=True)
    it = r.intruder_rows
    obs, acts = it.obs[it.mask].numpy(), it.actions[it.mask].numpy()
    sensed = obs[:, observation_layout(cfg, "intruder").slot(0).present] > 0.5
    assert sensed.sum() > 10
    np.testing.assert_array_equal(acts[sensed],
                                  pursuer.act(obs[sensed], np.random.default_rng(0)))
    walk = rollout(cfg, tasks, StraightToGoal(cfg), 4, 7, record_intruders=True).intruder_rows
    assert not walk.actions.equal(it.actions)
    with pytest.raises(TypeError, match="intruders"):
        rollout(cfg, tasks, StraightToGoal(cfg), 1, 0, intruders=pursuer)


def test_a_greedy_torch_policy_plays_like_its_parameters():
    p = init_params(SPEC, 1, seed=3)
    for intr in (None, Pursuer(CFG)):
        a = rollout(CFG, TASKS, p, 4, 11, greedy=True, intruder_policies=intr)
        b = rollout(CFG, TASKS, TorchPolicy(p, SPEC), 4, 11, intruder_policies=intr)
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


# ------------------------------------------------------------------------------ the avoider
def collector_obs(cfg, pos, heading, sensed=()):
    """One collector observation by hand: ``pos`` (metres), ``heading`` (radians) and
    ``sensed`` UAVs as ((x, y) metres, (vx, vy) in collector steps), nearest first."""
    lay = observation_layout(cfg, "collector")
    o = np.zeros(lay.dim, np.float32)
    o[lay.position] = np.asarray(pos) / cfg.area_size
    o[lay.heading] = heading / np.pi
    for k, (p, v) in enumerate(sensed):
        s = lay.slot(k)
        o[s.values] = (1.0, p[0] / cfg.area_size, p[1] / cfg.area_size, *v)
    return o[None]


def test_the_avoider_flies_straight_when_nothing_is_sensed():
    cfg = WorldConfig(intruders=3)
    lay = observation_layout(cfg, "collector")
    obs = np.random.default_rng(0).uniform(0, 1, (500, lay.dim)).astype(np.float32)
    obs[:, lay.heading] = obs[:, lay.heading] * 2 - 1
    obs[:, lay.position] = 0.26 + 0.48 * obs[:, lay.position]  # two slots from any border
    for k in range(cfg.max_sensed):  # nothing sensed
        obs[:, lay.slot(k).values] = 0
    np.testing.assert_array_equal(Avoider(cfg).act(obs, None), StraightToGoal(cfg).act(obs, None))
    # and so, without intruders, it plays the same episodes
    cfg0 = WorldConfig(intruders=0)
    tasks = TaskSampler(cfg0).sample(3, 1)
    a, b = (rollout(cfg0, tasks, p(cfg0), 2, 0) for p in (Avoider, StraightToGoal))
    assert a.actions.equal(b.actions) and np.array_equal(a.episode_return, b.episode_return)


def test_the_avoider_turns_away_from_a_uav_ahead():
    cfg = WorldConfig(intruders=1)
    straight = StraightToGoal(cfg)
    # heading for the final area along the diagonal; a hovering UAV 6 m ahead on it
    obs = collector_obs(cfg, (30, 30), np.pi / 4, [((34.3, 34.3), (0, 0))])
    a_straight, a_avoid = straight.act(obs, None)[0], Avoider(cfg).act(obs, None)[0]
    assert a_straight == 2  # no turn: the straight move passes through it
    assert a_avoid != 2
    h = np.pi / 4 + cfg.turn_angles[a_avoid]
    s = np.linspace(0, 1, 101)[:, None]
    path = np.array([30, 30]) + 10 * s * np.array([np.cos(h), np.sin(h)])
    assert np.linalg.norm(path - [34.3, 34.3], axis=1).min() > 4.0  # beyond its margin
    # a UAV flying away at the speed of the slot still counts by where it can be: one 8 m
    # ahead that last flew 5 m per slot (v = 0.5) is within reach of the straight move
    obs = collector_obs(cfg, (30, 30), np.pi / 4, [((35.7, 35.7), (0.35, 0.35))])
    assert Avoider(cfg).act(obs, None)[0] != 2
    # a UAV far off the path changes nothing
    obs = collector_obs(cfg, (30, 30), np.pi / 4, [((30, 39.5), (0, 0))])
    assert Avoider(cfg).act(obs, None)[0] == 2
    with pytest.raises(ConfigError, match="margin"):
        Avoider(cfg, margin=0)


def test_the_avoider_never_leaves_the_area_to_avoid():
    cfg = WorldConfig(intruders=1)
    # near the west border heading north-west: only the sharpest right turn (75°) stays in
    # the area, and a UAV hovers at its end point
    end = np.array([2, 40]) + 10 * np.array([np.cos(np.radians(75)), np.sin(np.radians(75))])
    obs = collector_obs(cfg, (2, 40), 3 * np.pi / 4, [(tuple(end), (0, 0))])
    assert Avoider(cfg).act(obs, None)[0] == 0


def test_the_avoider_collides_less_than_the_straight_flight():
    cfg = WorldConfig(intruders=8)
    tasks = TaskSampler(cfg).sample(10, 3)
    straight = rollout(cfg, tasks, StraightToGoal(cfg), 10, 7)
    avoid = rollout(cfg, tasks, Avoider(cfg), 10, 7)
    n_straight, n_avoid = (int((r.cause == 2).sum()) for r in (straight, avoid))
    assert n_avoid < n_straight / 2 and n_straight >= 10
    assert (avoid.cause == 3).sum() == 0  # never lost


def test_the_oracle_is_a_builtin_bound_to_its_core():
    cfg = WorldConfig()
    core = Core(cfg, 4)
    assert isinstance(baseline_collector("oracle", cfg, core), NearestGNOracle)
    assert isinstance(baseline_collector("avoider", cfg), Avoider)
    with pytest.raises(ConfigError, match="oracle.*core"):
        baseline_collector("oracle", cfg)


# ------------------------------------------------------------------------------ encounters
def test_encounters_on_a_hand_built_crossing():
    """The collector flies east along y = 30 from (0, 30) at 10 m per slot, the intruder north
    from (40, 0) at 5 m per slot: at the observation of slot t they are (10t, 30) and (40, 5t),
    sqrt((10t − 40)² + (30 − 5t)²) apart: 50, 39.1, 28.3, 18.0, 10.0, 11.2, 20.0, 33.5 m.
    Within a 12 m sensing range: slots 4 and 5, two encounters, for both of them; the
    collector crosses ahead of the intruder (no collision) and is lost at x = 90 (slot 8)."""
    cfg = WorldConfig(intruders=1, sensing_range=12.0, horizon=20)
    core = Core(cfg, 1)
    res = core.reset(TaskSampler(cfg).sample(1, 0), collector_positions=[[[0.0, 30.0]]],
                     collector_headings=[[0.0]], intruder_positions=[[[40.0, 0.0]]],
                     intruder_actions=[[2]])
    north = 2  # heading 2·2π/8 = π/2
    obs, iobs, active = [], [], []
    while not res.done.all():
        obs.append(res.collector_obs[0, 0])
        iobs.append(res.intruder_obs[0, 0])
        res = core.step(np.array([[cfg.n_actions // 2]]), np.array([[north]]))
        active.append(res.active[0, 0])
    assert len(active) == 9 and core.cause[0, 0] == 3  # lost, not collided
    assert count_encounters(np.array(obs), np.array(active), cfg) == 2
    assert count_encounters(np.array(iobs), np.array(active), cfg, "intruder") == 2
    lay = observation_layout(cfg, "collector")
    sensed = [t for t, o in enumerate(obs) if o[lay.slot(0).present] > 0.5]
    assert sensed == [4, 5]
    # a slot after the collector ended does not count, whatever its observation shows
    assert count_encounters(np.array(obs), np.arange(9) < 5, cfg) == 1


def test_the_rollout_counts_encounters():
    cfg = WorldConfig(intruders=3, horizon=20)
    tasks = TaskSampler(cfg).sample(3, 0)
    r = rollout(cfg, tasks, StraightToGoal(cfg), 4, 2, record_intruders=True)
    assert r.encounters.shape == r.length.shape and r.encounters.dtype == np.int64
    np.testing.assert_array_equal(r.encounters, count_encounters(r.obs, r.mask, cfg))
    np.testing.assert_array_equal(r.per_task()["encounters"], r.encounters.mean(1))
    assert 0 < r.encounters.sum() and np.all(r.encounters <= r.length)
    np.testing.assert_array_equal(r.subset(tasks=1).encounters, r.encounters[1:2])
    assert r.intruder_rows.encounters.shape == r.intruder_rows.length.shape
    # sensing the whole area: every slot flown is an encounter; blind: none is
    everywhere = rollout(cfg.replace(sensing_range=200.0), tasks, StraightToGoal(cfg), 4, 2)
    np.testing.assert_array_equal(everywhere.encounters, everywhere.length)
    blind = rollout(cfg.replace(sensing_range=0.0), tasks, StraightToGoal(cfg), 4, 2)
    assert blind.encounters.sum() == 0 and blind.per_task()["encounters"].sum() == 0
    alone = rollout(cfg.replace(intruders=0), tasks, StraightToGoal(cfg), 4, 2)
    assert alone.encounters.sum() == 0
