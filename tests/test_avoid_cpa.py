"""``sensed_frame = "ego_cpa"`` (docs/model.md §4): each sensed slot holds (present,
Δf/r_A, Δl/r_A, t*/H, μ/r_A), the heading-frame offset and the closest approach of the relative
straight-line motion, on hand-built situations; bounds, PettingZoo API, the scripted policies
and the scenario."""

import math

import numpy as np
import pytest

import uavswarm
from agents.baselines import Avoider, Pursuer, StraightToGoal
from agents.rollout import rollout
from tests._frames import check_env_of_frame
from uavswarm import ConfigError, Core, Task, TaskSampler, WorldConfig
from uavswarm.layout import CPA_HORIZON, observation_layout, sensed_offset
from uavswarm.swarm_env import observation_bounds

FAR_GN = Task(gn_positions=[[79.0, 1.0]], gn_data=[100.0], cluster_center=[40.0, 40.0])
EAST, NORTH, WEST, SOUTH = 0, 2, 4, 6  # intruder actions (8 headings)
STRAIGHT = 2  # the collector's middle action of 5: no turn


def stepped(collector, heading, intruders, actions, **kw):
    """One row: a collector at ``collector`` (metres) heading ``heading`` (radians), intruders
    at ``intruders``; one slot flown straight with the intruders' ``actions``, so that every
    UAV has a velocity. Returns (core, the collector's slots [K, 5] after that slot)."""
    kw.setdefault("sensed_frame", "ego_cpa")
    kw.setdefault("max_sensed", len(intruders))
    cfg = WorldConfig(intruders=len(intruders), **kw)
    core = Core(cfg, batch_size=1)
    ia = np.array([actions])
    core.reset(FAR_GN, intruder_positions=np.array([intruders], float), intruder_actions=ia,
               collector_positions=np.array([[collector]], float),
               collector_headings=np.array([[heading]]))
    res = core.step(np.array([[STRAIGHT]]), ia)
    lay = observation_layout(cfg, "collector")
    return core, np.stack([res.collector_obs[0, 0, lay.slot(k).values]
                           for k in range(lay.max_sensed)])


def world_offsets(core, k=0):
    lay = core.collector_obs_layout
    obs = core.observe()[0][:, 0].astype(np.float64)
    return [float(v[0]) for v in sensed_offset(core.cfg, lay, obs, k)]


def test_the_option_is_validated_and_documented():
    cpa = observation_layout(WorldConfig(sensed_frame="ego_cpa"), "collector")
    ab = observation_layout(WorldConfig(), "collector")
    assert cpa.cpa and not cpa.ego and not cpa.relative and not ab.cpa
    assert cpa.names == ab.names and cpa.dim == ab.dim
    assert "Δf/r_A, Δl/r_A, t*/H, μ/r_A" in cpa.markdown()
    with pytest.raises(ConfigError, match=r"sensed_frame must be one of .*'ego_cpa'.*got 'cpa'"):
        WorldConfig(sensed_frame="cpa")


def test_head_on_ahead_misses_by_zero_at_distance_over_closing_speed():
    # collector (30,40) east → (40,40); intruder (55,40) west → (50,40): 10 m ahead, closing
    # at 10 + 5 = 15 m a slot, so t* = 10/15 slot, miss 0; the slot's velocity is recovered
    core, s = stepped((30, 40), 0.0, [(55, 40)], [WEST])
    np.testing.assert_allclose(s[0], [1, 1.0, 0.0, (10 / 15) / CPA_HORIZON, 0.0], atol=1e-6)
    np.testing.assert_allclose(world_offsets(core), [10, 0, -0.5, 0], atol=1e-4)


def test_a_uav_passing_to_the_left_has_a_positive_miss():
    # intruder (54,43) west → (49,43): 9 m ahead, 3 m left, closing 15 m a slot: t* = 0.6
    # slot, it passes 3 m to the left (+); mirrored to the right, the sign flips
    _, s = stepped((30, 40), 0.0, [(54, 43)], [WEST])
    np.testing.assert_allclose(s[0], [1, 0.9, 0.3, 0.6 / CPA_HORIZON, 0.3], atol=1e-6)
    core, s = stepped((30, 40), 0.0, [(54, 37)], [WEST])
    np.testing.assert_allclose(s[0], [1, 0.9, -0.3, 0.6 / CPA_HORIZON, -0.3], atol=1e-6)
    np.testing.assert_allclose(world_offsets(core), [9, -3, -0.5, 0], atol=1e-4)


def test_a_receding_uav_is_clipped_to_now():
    # collector heading north at (40,40); intruder (45,38) south → (45,33): 7 m behind, 5 m
    # to the right and moving away: t* = 0, |miss| = its distance now, bearing turns clockwise
    core, s = stepped((40, 30), math.pi / 2, [(45, 38)], [SOUTH])
    np.testing.assert_allclose(s[0], [1, -0.7, -0.5, 0.0, -math.hypot(0.7, 0.5)], atol=1e-6)
    # its velocity cannot be recovered: taken as the observer's own (north, 1 step a slot)
    np.testing.assert_allclose(world_offsets(core), [5, -7, 0, 1], atol=1e-4)


def test_a_slow_overtaken_uav_is_clipped_at_the_horizon():
    # intruder (42,40) east → (47,40): 7 m ahead, closing 10 − 5 = 5 m a slot: t* = 1.4 slots
    _, s = stepped((30, 40), 0.0, [(42, 40)], [EAST])
    np.testing.assert_allclose(s[0], [1, 0.7, 0, 1.4 / CPA_HORIZON, 0], atol=1e-6)
    # with a 40 m sensing range a UAV 27 m ahead closes at 5 m a slot: t* = 5.4 → H = 2,
    # where it is still 27 − 2·5 = 17 m ahead
    _, s = stepped((30, 40), 0.0, [(62, 40)], [EAST], sensing_range=40.0)
    np.testing.assert_allclose(s[0], [1, 27 / 40, 0, 1.0, 17 / 40], atol=1e-6)


def test_blind_and_empty_slots_stay_zero():
    _, s = stepped((30, 40), 0.3, [(45, 40), (70, 70)], [WEST, WEST], sensing_range=0.0)
    assert np.all(s == 0)
    _, s = stepped((30, 40), 0.0, [(55, 40), (70, 70)], [WEST, WEST])
    assert s[0, 0] == 1 and np.all(s[1] == 0)


def test_the_world_is_unchanged_and_offsets_match_the_ego_frame():
    kw = {"intruders": 4, "max_sensed": 3, "sensing_range": 30.0}
    cores = {f: Core(WorldConfig(sensed_frame=f, **kw), batch_size=16) for f in ("ego", "ego_cpa")}
    tasks = TaskSampler(cores["ego"].cfg).sample(16, 3)
    outs = {f: c.reset(tasks, seed=5) for f, c in cores.items()}
    lay = cores["ego"].collector_obs_layout
    rng = np.random.default_rng(0)
    for _ in range(30):
        e, c = outs["ego"].collector_obs, outs["ego_cpa"].collector_obs
        for k in range(3):
            s = lay.slot(k)
            np.testing.assert_array_equal(e[..., [s.present, s.x, s.y]],
                                          c[..., [s.present, s.x, s.y]])
            on = c[:, 0, s.present] > 0
            obs = c[:, 0].astype(np.float64)
            got = sensed_offset(cores["ego_cpa"].cfg, cores["ego_cpa"].collector_obs_layout, obs, k)
            want = sensed_offset(cores["ego"].cfg, lay, e[:, 0].astype(np.float64), k)
            interior = on & (c[:, 0, s.vx] > 1e-3) & (c[:, 0, s.vx] < 1 - 1e-3)
            for g, w in zip(got, want):  # the velocity is recovered where t* is not clipped
                np.testing.assert_allclose(g[interior], w[interior], atol=2e-3)
        a = rng.integers(0, 5, (16, 1))
        outs = {f: cr.step(a, autoreset=True) for f, cr in cores.items()}
        np.testing.assert_array_equal(cores["ego"].pos, cores["ego_cpa"].pos)
        np.testing.assert_array_equal(outs["ego"].collector_reward,
                                      outs["ego_cpa"].collector_reward)
    assert interior.any()


def test_env_bounds_hold_and_api_tests_pass():
    kw = {"sensed_frame": "ego_cpa", "intruders": 4, "sensing_range": 30.0}
    low, high = observation_bounds(WorldConfig(**kw), "collector")
    s = observation_layout(WorldConfig(**kw), "collector").slot(0)
    assert low[s.x] <= -1 and high[s.y] >= 1 and low[s.vx] < 0 < 1 <= high[s.vx] < 1.01
    assert -1.01 < low[s.vy] <= -1 and 1 <= high[s.vy] < 1.01
    check_env_of_frame(kw)


def test_the_avoider_reads_the_cpa_frame():
    # the same world seen in both frames, flown by the ego Avoider: the cpa Avoider takes the
    # same turn in most slots (its speeds differ for receding UAVs, taken at the own speed 1
    # instead of 0.5, and through float32 rounding near ties)
    kw = {"intruders": 6, "sensing_range": 20.0}
    cores = {f: Core(WorldConfig(sensed_frame=f, **kw), batch_size=32) for f in ("ego", "ego_cpa")}
    pol = {f: Avoider(c.cfg) for f, c in cores.items()}
    tasks = TaskSampler(cores["ego"].cfg).sample(32, 3)
    outs = {f: c.reset(tasks, seed=2) for f, c in cores.items()}
    rng, agree, sensed = np.random.default_rng(0), 0, 0
    p0 = cores["ego"].collector_obs_layout.slot(0).present
    for _ in range(25):
        acts = {f: pol[f].act(o.collector_obs[:, 0], rng) for f, o in outs.items()}
        on = outs["ego"].collector_obs[:, 0, p0] > 0
        agree += int((acts["ego"] == acts["ego_cpa"])[on].sum())
        sensed += int(on.sum())
        outs = {f: c.step(acts["ego"][:, None], autoreset=True) for f, c in cores.items()}
    assert sensed > 50 and agree / sensed > 0.8, (agree, sensed)


def test_the_scripted_policies_play_the_cpa_world():
    tasks = TaskSampler(WorldConfig()).sample(8, 2)
    cfg = WorldConfig(sensed_frame="ego_cpa", intruders=6, sensing_range=20.0)
    col = uavswarm.CAUSES.index("collision")
    avoid = rollout(cfg, tasks, Avoider(cfg), 10, 7, intruder_policies=Pursuer(cfg))
    straight = rollout(cfg, tasks, StraightToGoal(cfg), 10, 7, intruder_policies=Pursuer(cfg))
    assert avoid.encounters.sum() > 0
    assert (avoid.cause == col).mean() < (straight.cause == col).mean()


def test_the_cpa_preset_is_the_ego_preset_in_the_cpa_frame():
    from scenarios.scenario import load_scenario
    pc, pe = (load_scenario("paper_avoid", preset=p) for p in ("cpa", "ego"))
    assert pc.world == pe.world.replace(sensed_frame="ego_cpa")
    assert pc.tasks == pe.tasks and pc.eval == pe.eval and pc.loss_config() == pe.loss_config()
    assert pc.train_config("fomaml") == pe.train_config("fomaml")
