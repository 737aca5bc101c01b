"""The batched core on hand-built situations: every way an episode ends, every term of eq. (5),
data collection, intruders, sensing, the observation layout, resets and bad input."""

import copy
import math
import pickle
import re

import numpy as np
import pytest

from uavswarm import CAUSES, ConfigError, Core, Task, TaskSampler, WorldConfig, _kernels, channel
from uavswarm.core import collector_obs_dim, intruder_obs_dim

PI = math.pi
STRAIGHT = 2  # actions 0..4 turn by -60°, -30°, 0, 30°, 60°
EAST, NORTH, WEST, SOUTH = 0, 2, 4, 6  # intruder actions: heading 2πk/8
R0 = math.log2(11.0)  # the rate straight above a GN (d = 0) with the paper's channel


def task(*gns, data=1.0, centre=(40.0, 40.0), **channel_consts) -> Task:
    """A task with GNs at ``gns`` (metres) holding ``data`` each (a scalar or one per GN)."""
    gns = np.array(gns, dtype=float).reshape(-1, 2)
    return Task(gn_positions=gns, gn_data=np.broadcast_to(data, len(gns)).copy(),
                cluster_center=centre, **channel_consts)


FAR_GN = task((79.0, 1.0), data=100.0)  # a GN out of everybody's way


def core_at(collectors, headings, intruders=(), tasks=FAR_GN, B=1, **cfg_kw) -> Core:
    """A B=1 core (or B rows of the same situation) with UAVs placed by hand."""
    cfg = WorldConfig(collectors=len(collectors), intruders=len(intruders), **cfg_kw)
    core = Core(cfg, batch_size=B)
    ip = np.array(intruders, dtype=float).reshape(1, len(intruders), 2).repeat(B, 0)
    core.reset(tasks, intruder_positions=ip, intruder_actions=np.zeros((B, len(intruders))),
               collector_positions=np.array(collectors, float)[None].repeat(B, 0),
               collector_headings=np.array(headings, float)[None].repeat(B, 0))
    return core


def step(core, *actions, intruder_actions=(), **kw):
    B = core.B
    a = np.array(actions, dtype=np.int64)[None].repeat(B, 0)
    ia = np.array(intruder_actions, dtype=np.int64).reshape(1, -1).repeat(B, 0)
    return core.step(a, ia, **kw)


def snapshot(core) -> dict:
    s = {k: v.copy() for k, v in vars(core).items() if isinstance(v, np.ndarray)}
    s["rng"] = copy.deepcopy(core.rng.bit_generator.state)
    s["tasks"] = list(core.tasks)
    return s


def assert_same_state(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for k in a:
        if isinstance(a[k], np.ndarray):
            np.testing.assert_array_equal(a[k], b[k], err_msg=k)
        else:
            assert a[k] == b[k], k


def cause(core, b=0, c=0) -> str:
    return CAUSES[core.cause[b, c]]


# ---------------------------------------------------------------- how an episode ends
@pytest.mark.parametrize("start, heading", [((5, 40), PI), ((75, 40), 0.0), ((40, 5), -PI / 2),
                                            ((40, 75), PI / 2), ((3, 3), -3 * PI / 4)])
def test_leaving_the_area_is_lost(start, heading):
    # a GN right below the exit point: it would deliver data, but a lost UAV collects none
    core = core_at([start], [heading], tasks=task(start, data=1.0))
    res = step(core, STRAIGHT)
    assert res.collector_reward[0, 0] == pytest.approx(-50 - 1)
    assert res.collected[0, 0] == 0 and core.data_collected[0, 0] == 0
    assert core.gn_remaining[0, 0] == 1.0
    assert res.terminated[0, 0] and res.active[0, 0] and res.done[0]
    assert cause(core) == "lost" and not core.success[0, 0]
    assert core.ended[0, 0] and not core.present[0, 0]


def test_lost_and_collided_in_one_slot_pays_both():
    # the collector crosses the intruder at (79, 40) on its way out of the area
    core = core_at([(78, 40)], [0.0], [(79, 40)])
    res = step(core, STRAIGHT, intruder_actions=[NORTH])
    assert res.collector_reward[0, 0] == pytest.approx(-50 - 50 - 1)
    assert res.collected[0, 0] == 0 and cause(core) == "collision"


def test_landing_on_the_border_is_not_lost():
    core = core_at([(70, 40)], [0.0])
    res = step(core, STRAIGHT)
    assert core.pos[0, 0, 0] == pytest.approx(80.0)
    assert not res.terminated[0, 0] and cause(core) == "none"


@pytest.mark.parametrize("check", ["swept", "endpoint"])
def test_head_on_collision(check):
    # collector (20,20) → (30,20); intruder (35,20) → (30,20): both checks see it
    core = core_at([(20, 20)], [0.0], [(35, 20), (5, 70)], tasks=task((30, 20), data=1.0),
                   collision_check=check)
    res = step(core, STRAIGHT, intruder_actions=[WEST, NORTH])
    assert res.terminated[0, 0] and res.done[0] and cause(core) == "collision"
    assert res.collector_reward[0, 0] == pytest.approx(-50 - 1)
    assert res.collected[0, 0] == 0  # a crashed UAV collects nothing
    np.testing.assert_array_equal(res.intruder_reward, 0)  # preset "none"


@pytest.mark.parametrize("check, hit", [("swept", True), ("endpoint", False)])
def test_crossing_only_the_swept_check_catches(check, hit):
    # collector (20,20) → (30,20); intruder (25,17.5) → (25,22.5): both at (25,20) mid-slot,
    # 5.6 m apart at the end of the slot
    core = core_at([(20, 20)], [0.0], [(25, 17.5)], collision_check=check)
    res = step(core, STRAIGHT, intruder_actions=[NORTH])
    assert bool(res.terminated[0, 0]) is hit
    assert cause(core) == ("collision" if hit else "none")
    r = res.collector_reward[0, 0]
    c = res.collected[0, 0]
    assert r == pytest.approx(-51.0 if hit else 50 * c - 1, rel=1e-6)


def test_near_miss_is_no_collision():
    # closest approach 2.24 m > 2 r_u = 1 m
    core = core_at([(20, 20)], [0.0], [(25, 15)], collision_check="swept")
    res = step(core, STRAIGHT, intruder_actions=[NORTH])
    assert not res.terminated[0, 0]


def test_collision_distance_is_two_radii():
    # parallel flights 0.9 m and 1.1 m apart
    for gap, hit in [(0.9, True), (1.1, False)]:
        core = core_at([(20, 20), (20, 20 + gap)], [0.0, 0.0])
        res = step(core, STRAIGHT, STRAIGHT)
        assert list(res.terminated[0]) == [hit, hit]
        assert [cause(core, 0, c) for c in (0, 1)] == ["collision" if hit else "none"] * 2


@pytest.mark.parametrize("preset, expect", [("none", 0.0), ("avoid", -50.0), ("pursue", 50.0)])
def test_intruder_reward_presets(preset, expect):
    core = core_at([(20, 20)], [0.0], [(35, 20), (5, 70)], intruder_reward=preset)
    res = step(core, STRAIGHT, intruder_actions=[WEST, NORTH])
    np.testing.assert_array_equal(res.intruder_reward[0], [expect, 0.0])
    res = step(core, STRAIGHT, intruder_actions=[WEST, NORTH])  # row done: nothing more
    np.testing.assert_array_equal(res.intruder_reward[0], [0.0, 0.0])


def test_reaching_the_final_area_pays_the_data_collected():
    core = core_at([(55, 55)], [PI / 4], tasks=task((70, 70), data=10.0))
    cs, rs = [], []
    for _ in range(3):  # (62.1, 62.1), (69.1, 69.1): outside the FA; (76.2, 76.2): inside
        res = step(core, STRAIGHT)
        cs.append(res.collected[0, 0])
        rs.append(res.collector_reward[0, 0])
        assert res.terminated[0, 0] == (len(cs) == 3)
    assert rs[0] == pytest.approx(50 * cs[0] - 1, rel=1e-6)
    assert rs[2] == pytest.approx(50 * cs[2] + 50 * sum(cs) - 1, rel=1e-6)
    p = core.pos[0, 0]
    assert p[0] >= 70 and p[1] >= 70
    assert cause(core) == "goal" and core.success[0, 0] and res.done[0]
    assert core.data_collected[0, 0] == pytest.approx(sum(cs), rel=1e-6)
    assert core.episode_return[0, 0] == pytest.approx(sum(rs), rel=1e-6)
    d = np.hypot(p[0] - 70, p[1] - 70)
    assert cs[2] == pytest.approx(float(channel.rate(d)), rel=1e-4)


def test_final_area_corner_is_inside():
    core = core_at([(60, 70)], [0.0])  # → (70, 70), the corner of [70, 80]²
    step(core, STRAIGHT)
    assert cause(core) == "goal"


def test_deadline():
    core = core_at([(0, 0)], [PI / 4], tasks=task((20, 20), data=100.0), horizon=3)
    for t in range(1, 4):
        res = step(core, STRAIGHT)
        assert core.t[0] == t
        assert res.terminated[0, 0] == (t == 3)
    c = res.collected[0, 0]
    assert c > 0
    assert res.collector_reward[0, 0] == pytest.approx(50 * c - 1 - 50, rel=1e-6)
    assert cause(core) == "deadline" and not core.success[0, 0] and res.done[0]


def test_goal_in_the_last_slot_beats_the_deadline():
    core = core_at([(55, 55)], [PI / 4], tasks=task((0, 80), data=0.0), horizon=3)
    rs = [step(core, STRAIGHT).collector_reward[0, 0] for _ in range(3)]
    assert rs == [-1.0, -1.0, -1.0]  # no data anywhere: R_goal = 0, no P_time
    assert cause(core) == "goal" and core.success[0, 0]


def test_step_cost_every_slot():
    core = core_at([(0, 0)], [PI / 4], tasks=task((40, 0), data=0.0), horizon=5)
    rs = [step(core, STRAIGHT).collector_reward[0, 0] for _ in range(5)]
    assert rs == [-1.0, -1.0, -1.0, -1.0, -51.0]
    assert core.episode_return[0, 0] == -55.0
    assert core.connected[0, 0] == -1  # every GN empty: connected to none


def test_step_cost_and_rewards_follow_the_config():
    cfg_kw = {"step_cost": 0.5, "data_reward": 2.0, "lost_penalty": -7.0}
    core = core_at([(0, 0)], [PI / 4], [(40, 40)] * 3,
                   tasks=task((7.0710678, 7.0710678), data=100.0), **cfg_kw)
    res = step(core, STRAIGHT, intruder_actions=[EAST] * 3)
    assert res.collected[0, 0] == pytest.approx(R0, rel=1e-5)
    assert res.collector_reward[0, 0] == pytest.approx(2.0 * res.collected[0, 0] - 0.5)
    core.reset(collector_positions=[[[1.0, 1.0]]], collector_headings=[[PI]],
               intruder_positions=np.full((1, 3, 2), 40.0), intruder_actions=np.zeros((1, 3)))
    res = step(core, STRAIGHT, intruder_actions=[EAST] * 3)
    assert res.collector_reward[0, 0] == pytest.approx(-7.5)


def test_frozen_after_done():
    core = core_at([(5, 40)], [PI], [(40, 40), (60, 20), (78, 78)])
    res = step(core, STRAIGHT, intruder_actions=[EAST, NORTH, WEST])
    assert res.done[0]
    before = snapshot(core)
    obs_c, obs_i = res.collector_obs.copy(), res.intruder_obs.copy()
    for a in range(5):
        res = step(core, a, intruder_actions=[a, a + 1, a + 2])
        np.testing.assert_array_equal(res.collector_reward, 0)
        np.testing.assert_array_equal(res.intruder_reward, 0)
        np.testing.assert_array_equal(res.collected, 0)
        assert not res.terminated.any() and not res.active.any() and res.done[0]
        np.testing.assert_array_equal(res.collector_obs, obs_c)
        np.testing.assert_array_equal(res.intruder_obs, obs_i)
        assert_same_state(before, snapshot(core))


def test_ended_collector_is_frozen_while_the_other_flies():
    core = core_at([(5, 40), (20, 20)], [PI, PI / 4], tasks=task((60, 5), data=0.0))
    step(core, STRAIGHT, STRAIGHT)
    p0, h0 = core.pos[0, 0].copy(), core.heading[0, 0]
    assert core.ended[0].tolist() == [True, False]
    for a in range(5):
        res = step(core, a, STRAIGHT)
        assert res.collector_reward[0, 0] == 0 and not res.active[0, 0]
        assert res.active[0, 1] and res.collector_reward[0, 1] == -1
        np.testing.assert_array_equal(core.pos[0, 0], p0)
        assert core.heading[0, 0] == h0
    assert core.t[0] == 6 and cause(core, 0, 0) == "lost"


# ---------------------------------------------------------------- data collection
def test_gn_emptied_mid_slot_and_switch_to_the_nearest_remaining():
    # GN0 under the first stop, 0.5 data; GN2 (nearer) and GN1 (farther) hold more
    g0, g1, g2 = (7.0710678, 7.0710678), (60.0, 5.0), (20.0, 20.0)
    core = core_at([(0, 0)], [PI / 4], tasks=task(g0, g1, g2, data=[0.5, 5.0, 5.0]))
    assert core.connected[0, 0] == 0
    res = step(core, STRAIGHT)
    assert res.collected[0, 0] == pytest.approx(0.5)  # c = remaining < Rate = log2(11)
    assert res.collector_reward[0, 0] == pytest.approx(50 * 0.5 - 1)
    np.testing.assert_allclose(core.gn_remaining[0], [0.0, 5.0, 5.0])  # no carry-over
    assert core.connected[0, 0] == 2  # nearest remaining, not the next index
    obs = res.collector_obs[0, 0]
    assert obs[5] == 1.0 and obs[6:9].tolist() == [0, 1, 0]
    res = step(core, STRAIGHT)  # served by GN2 from this slot on
    p = core.pos[0, 0].astype(float)
    assert res.collected[0, 0] == pytest.approx(float(channel.rate(np.hypot(*(p - g2)))),
                                                rel=1e-4)
    np.testing.assert_allclose(core.gn_remaining[0], [0.0, 5.0, 5.0 - res.collected[0, 0]],
                               rtol=1e-6)


def test_hovering_over_an_empty_gn_earns_nothing():
    core = core_at([(30, 40)], [0.0], tasks=task((40, 40), data=0.2))
    assert step(core, STRAIGHT).collected[0, 0] == pytest.approx(0.2)
    assert core.connected[0, 0] == -1
    for _ in range(3):
        res = step(core, 4)  # circle
        assert res.collected[0, 0] == 0 and res.collector_reward[0, 0] == -1
    obs = res.collector_obs[0, 0]
    assert obs[5] == 0 and obs[6:9].tolist() == [0, 0, 0]


def test_collectors_share_a_gn_and_conserve_data():
    # two collectors 2 m apart over one GN with 0.5 data: equal rates, equal shares
    core = core_at([(30, 30), (30, 32)], [0.0, 0.0], tasks=task((40, 31), data=0.5))
    res = step(core, STRAIGHT, STRAIGHT)
    np.testing.assert_allclose(res.collected[0], [0.25, 0.25], rtol=1e-5)
    assert core.gn_remaining[0, 0] == 0.0
    assert core.connected[0].tolist() == [-1, -1]
    # unequal rates: the shares are proportional to the rates
    core = core_at([(30, 30), (30, 32)], [0.0, 0.0], tasks=task((40, 30.5), data=0.5))
    res = step(core, STRAIGHT, STRAIGHT)
    r = channel.rate(np.array([0.5, 1.5]))
    np.testing.assert_allclose(res.collected[0], 0.5 * r / r.sum(), rtol=1e-5)
    assert res.collected[0].sum() + core.gn_remaining[0, 0] == pytest.approx(0.5, abs=1e-6)
    # plenty of data: each collector gets its own rate
    core = core_at([(30, 30), (30, 32)], [0.0, 0.0], tasks=task((40, 30.5), data=50.0))
    res = step(core, STRAIGHT, STRAIGHT)
    np.testing.assert_allclose(res.collected[0], r, rtol=1e-4)
    assert core.gn_remaining[0, 0] == pytest.approx(50 - r.sum(), rel=1e-5)


def test_small_gn_data_is_not_lost_when_sharing():
    # two collectors far from two GNs holding 1e-7 each: both collect it all, nothing vanishes
    core = core_at([(30, 30), (30, 60)], [0.0, 0.0], tasks=task((70, 5), (5, 70), data=1e-7))
    step(core, STRAIGHT, STRAIGHT)
    np.testing.assert_allclose(core.data_collected[0], [1e-7, 1e-7], rtol=1e-5)
    np.testing.assert_array_equal(core.gn_remaining[0], [0, 0])
    # a GN nobody serves keeps its small amount
    core = core_at([(30, 30), (30, 32)], [0.0, 0.0],
                   tasks=task((40, 31), (5, 70), data=[10.0, 1e-7]))
    step(core, STRAIGHT, STRAIGHT)
    assert core.gn_remaining[0, 1] == pytest.approx(1e-7)


# ---------------------------------------------------------------- intruders
@pytest.mark.parametrize("start, action, end, heading", [
    ((78, 40), EAST, (77, 40), PI),
    ((40, 1), SOUTH, (40, 4), PI / 2),
    ((78, 79), 1, (80 - (78 + 5 / 2**0.5 - 80), 80 - (79 + 5 / 2**0.5 - 80)), -3 * PI / 4),
    ((1, 1), 5, (5 / 2**0.5 - 1, 5 / 2**0.5 - 1), PI / 4),
    ((40, 40), 3, (40 - 5 / 2**0.5, 40 + 5 / 2**0.5), 3 * PI / 4),  # no reflection
])
def test_intruders_reflect_at_the_border(start, action, end, heading):
    core = core_at([(10, 60)], [0.0], [start])
    res = step(core, STRAIGHT, intruder_actions=[action])
    np.testing.assert_allclose(core.pos[0, 1], end, atol=1e-4)
    h = core.heading[0, 1]
    assert -PI <= h < PI
    assert (math.cos(h), math.sin(h)) == pytest.approx((math.cos(heading), math.sin(heading)),
                                                       abs=1e-6)
    assert -1 <= res.intruder_obs[0, 0, 2] < 1
    np.testing.assert_allclose(core.vel[0, 1], (np.array(end) - start) / 10.0, atol=1e-5)


def test_intruders_stay_inside_over_a_long_random_walk():
    cfg = WorldConfig(intruders=5, horizon=10_000, intruder_step=30.0)
    core = Core(cfg, batch_size=16)
    core.reset(TaskSampler(cfg).sample(16, seed=0), seed=1)
    lo, hi = np.inf, -np.inf
    for _ in range(200):
        core.step(np.full((16, 1), 4))  # the collector circles near the start
        p = core.pos[:, 1:]
        lo, hi = min(lo, p.min()), max(hi, p.max())
    assert 0 <= lo and hi <= 80
    h = core.heading
    assert np.all((h >= -PI) & (h < PI))


# ---------------------------------------------------------------- sensing
def sensed(obs_row: np.ndarray, first: int, k: int) -> np.ndarray:
    return obs_row[first:first + 5 * k].reshape(k, 5)


def test_sensing_nearest_first_within_range():
    intr = [(40, 48), (50, 40), (45, 40), (40, 28)]  # d = 8, 10 (on the edge), 5, 12
    for k, expect in [(2, [(45, 40), (40, 48)]), (3, [(45, 40), (40, 48), (50, 40)]),
                      (4, [(45, 40), (40, 48), (50, 40), None])]:
        core = core_at([(40, 40)], [0.0], intr, max_sensed=k)
        res = core.reset(intruder_positions=[intr], intruder_actions=np.zeros((1, 4)),
                         collector_positions=[[[40, 40]]], collector_headings=[[0.0]])
        co = res.collector_obs[0, 0]
        assert co.shape == (collector_obs_dim(core.cfg),) == (9 + 5 * k,)
        s = sensed(co, 9, k)
        for row, e in zip(s, expect):
            if e is None:
                np.testing.assert_array_equal(row, 0)
            else:
                np.testing.assert_allclose(row, [1, e[0] / 80, e[1] / 80, 0, 0], rtol=1e-6)
    # the intruder at (40,28) is 12 m from everybody: it senses nothing
    io = res.intruder_obs[0, 3]
    assert io.shape == (intruder_obs_dim(core.cfg),)
    np.testing.assert_array_equal(io[4:], 0)


def test_nobody_in_range_reads_as_absent_not_as_origin():
    core = core_at([(0, 0)], [PI / 4], [(60, 60), (70, 20)])
    res = step(core, STRAIGHT, intruder_actions=[EAST, EAST])
    np.testing.assert_array_equal(sensed(res.collector_obs[0, 0], 9, 2), 0)


def test_sensed_values_after_a_move():
    # collector (40,40) → (50,40); intruder (52,44) → (52,49): 9.2 m apart
    core = core_at([(40, 40)], [0.0], [(52, 44)])
    res = step(core, STRAIGHT, intruder_actions=[NORTH])
    np.testing.assert_allclose(sensed(res.collector_obs[0, 0], 9, 2)[0],
                               [1, 52 / 80, 49 / 80, 0, 0.5], atol=1e-6)
    np.testing.assert_allclose(sensed(res.intruder_obs[0, 0], 4, 2)[0],
                               [1, 50 / 80, 40 / 80, 1.0, 0], atol=1e-6)
    np.testing.assert_array_equal(sensed(res.intruder_obs[0, 0], 4, 2)[1], 0)


def test_ended_collectors_are_not_sensed():
    # collector 1 crashes into the intruder at (40,20); collector 0 flies 5 m beside them
    core = core_at([(30, 25), (30, 20)], [0.0, 0.0], [(45, 20)])
    res = step(core, STRAIGHT, STRAIGHT, intruder_actions=[WEST])
    assert core.ended[0].tolist() == [False, True]
    s = sensed(res.collector_obs[0, 0], 9, 2)
    np.testing.assert_allclose(s[0], [1, 40 / 80, 20 / 80, -0.5, 0], atol=1e-6)
    np.testing.assert_array_equal(s[1], 0)
    s = sensed(res.intruder_obs[0, 0], 4, 2)
    np.testing.assert_allclose(s[0], [1, 40 / 80, 25 / 80, 1.0, 0], atol=1e-6)
    np.testing.assert_array_equal(s[1], 0)


def test_more_sensing_slots_than_other_uavs():
    core = core_at([(40, 40)], [0.0], [(45, 45)], max_sensed=3)
    res = step(core, STRAIGHT, intruder_actions=[EAST])  # (50, 40) and (50, 45)
    s = sensed(res.collector_obs[0, 0], 9, 3)
    assert s[0, 0] == 1
    np.testing.assert_array_equal(s[1:], 0)
    np.testing.assert_array_equal(sensed(res.intruder_obs[0, 0], 4, 3)[1:], 0)


def test_max_sensed_zero():
    core = core_at([(40, 40)], [0.0], [(42, 40)], max_sensed=0)
    res = step(core, STRAIGHT, intruder_actions=[EAST])
    assert res.collector_obs.shape == (1, 1, 9) and res.intruder_obs.shape == (1, 1, 4)


# ---------------------------------------------------------------- observation layout
def test_observation_layout():
    gns = [(70, 70), (60, 5), (5, 60), (50, 50), (40, 70), (70, 40), (41, 31)]
    data = [1, 1, 1, 1, 1, 1, 10.0]
    core = core_at([(40, 30)], [2.0], [(79, 79)] * 3,
                   tasks=task(*gns, data=data, centre=(30.0, 20.0)))
    res = core.reset(collector_positions=[[[40, 30]]], collector_headings=[[2.0]],
                     intruder_positions=np.full((1, 3, 2), 79.0),
                     intruder_actions=np.zeros((1, 3)))
    o = res.collector_obs[0, 0]
    assert o.dtype == np.float32 and o.shape == (19,)
    np.testing.assert_allclose(o[:6], [40 / 80, 30 / 80, 0, np.hypot(35, 45) / 500, 2 / PI, 1],
                               rtol=1e-6)
    assert o[6:9].tolist() == [1, 1, 0]  # GN 6, most significant bit first
    res = step(core, STRAIGHT, intruder_actions=[WEST] * 3)
    o = res.collector_obs[0, 0]
    x, y = 40 + 10 * math.cos(2.0), 30 + 10 * math.sin(2.0)
    c = res.collected[0, 0]
    assert c > 0
    np.testing.assert_allclose(
        o[:6], [x / 80, y / 80, 1 / 50, np.hypot(75 - x, 75 - y) / 500, 2 / PI, (10 - c) / 10],
        rtol=1e-5)
    assert o[6:9].tolist() == [1, 1, 0]
    # heading wraps to [-1, 1): two left turns of 60° from 2.0 rad cross π
    for _ in range(2):
        res = step(core, 4, intruder_actions=[WEST] * 3)
    assert not core.ended[0, 0]
    h = 2.0 + 2 * PI / 3 - 2 * PI
    assert res.collector_obs[0, 0, 4] == pytest.approx(h / PI, rel=1e-5)
    # intruder layout: x/L, y/L, Φ/π, t/T
    io = res.intruder_obs[0, 0]
    np.testing.assert_allclose(io[:4], [(79 - 15) / 80, 79 / 80, -1.0, 3 / 50], rtol=1e-6)


def test_knows_center_appends_the_centre():
    core = core_at([(0, 0)], [PI / 4], tasks=task((20, 20), centre=(24.0, 60.0)),
                   knows_center=True)
    res = step(core, STRAIGHT, intruder_actions=[EAST] * 0)
    assert res.collector_obs.shape == (1, 1, 21) == (1, 1, collector_obs_dim(core.cfg))
    np.testing.assert_allclose(res.collector_obs[0, 0, -2:], [24 / 80, 60 / 80], rtol=1e-6)


def test_declared_dims_and_ids_of_eight_gns():
    cfg = WorldConfig(gn_max=8, intruders=2, collectors=2, max_sensed=3)
    assert collector_obs_dim(cfg) == 6 + 3 + 15 and intruder_obs_dim(cfg) == 4 + 15
    gns = [(60, 60)] * 7 + [(1, 1)]
    core = Core(cfg, batch_size=2)
    res = core.reset(task(*gns))
    assert res.collector_obs.shape == (2, 2, 24) and res.intruder_obs.shape == (2, 2, 19)
    assert core.connected[0].tolist() == [7, 7]
    assert res.collector_obs[0, 0, 6:9].tolist() == [1, 1, 1]


def test_a_copy_steps_on_the_shared_world_record():
    """Every core of a state dtype, and every copy of one (pickle, deepcopy), holds its
    constants in a record of the one dtype object ``_kernels.world_dtype`` keeps for that dtype
    (numba dispatches a new, equal one on its slow path), and a copy steps as the original."""
    cfg = WorldConfig(intruders=2)
    core = Core(cfg, batch_size=3)
    core.reset(TaskSampler(cfg).sample(3, seed=0), seed=0)
    assert core._world.dtype is Core(cfg, batch_size=1)._world.dtype
    assert core._world.dtype is _kernels.world_dtype(np.dtype(core.dtype))
    twins = [pickle.loads(pickle.dumps(core)), copy.deepcopy(core)]
    a = np.random.default_rng(0).integers(0, cfg.n_actions, (4, 3, 1))
    for twin in twins:
        assert twin._world.dtype is core._world.dtype and twin._world == core._world
    results = [[c.step(a[i], autoreset=True) for i in range(4)] for c in [core, *twins]]
    for got in results[1:]:
        for r, g in zip(results[0], got):
            np.testing.assert_array_equal(r.collector_obs, g.collector_obs)
            np.testing.assert_array_equal(r.collector_reward, g.collector_reward)


# ---------------------------------------------------------------- resets
def test_autoreset():
    tasks = [task((7.07, 7.07), data=0.3), task((30, 30))]
    core = Core(WorldConfig(intruders=2), batch_size=2)
    core.reset(tasks, intruder_positions=np.full((2, 2, 2), 60.0),
               intruder_actions=np.zeros((2, 2)),
               collector_positions=[[[5, 40]], [[0, 0]]], collector_headings=[[PI], [PI / 4]])
    twin = copy.deepcopy(core)
    ia = np.full((2, 2), NORTH)
    res = core.step(np.full((2, 1), 2), ia, autoreset=True)
    ref_res = twin.step(np.full((2, 1), 2), ia)
    ref = twin
    assert res.done.tolist() == [True, False]
    assert res.terminated[:, 0].tolist() == [True, False]
    assert res.collector_reward[0, 0] == -51  # the slot that ended the old episode
    # row 0 is a new episode of the same task
    o = res.collector_obs[0, 0]
    assert o[:3].tolist() == [0, 0, 0] and o[4] == pytest.approx(0.25)
    assert core.t.tolist() == [0, 1] and not core.ended[0, 0] and core.present[0].all()
    assert core.data_collected[0, 0] == 0 and core.episode_return[0, 0] == 0
    assert cause(core) == "none" and core.gn_remaining[0, 0] == pytest.approx(0.3)
    assert core.connected[0, 0] == 0 and core.tasks[0] is tasks[0]
    assert not np.allclose(core.pos[0, 1:], 60.0)  # fresh intruder starts
    assert not core.done[0]
    # row 1 went on exactly as without autoreset
    for name in ("pos", "heading", "vel", "t", "data_collected", "episode_return", "connected"):
        np.testing.assert_array_equal(getattr(core, name)[1], getattr(ref, name)[1], name)
    np.testing.assert_array_equal(res.collector_obs[1], ref_res.collector_obs[1])
    np.testing.assert_array_equal(res.collector_reward, ref_res.collector_reward)
    # the new episode runs: the GN under (7.07, 7.07) delivers again
    res = core.step(np.full((2, 1), 2), ia, autoreset=True)
    assert res.collected[0, 0] == pytest.approx(0.3)


def test_autoreset_reproducible_from_seed():
    cfg = WorldConfig(horizon=4)
    out = []
    for _ in range(2):
        core = Core(cfg, batch_size=3)
        core.reset(TaskSampler(cfg).sample(3, seed=0), seed=5)
        for _ in range(9):
            res = core.step(np.full((3, 1), 2), autoreset=True)
        out.append(res.intruder_obs)
    np.testing.assert_array_equal(*out)


def test_partial_reset_via_rows():
    cfg = WorldConfig()
    core = Core(cfg, batch_size=3)
    core.reset(TaskSampler(cfg).sample(3, seed=0), seed=0)
    for _ in range(3):
        core.step(np.full((3, 1), 3))
    before = snapshot(core)
    res = core.reset(rows=[False, True, False])
    after = snapshot(core)
    for k, v in before.items():
        if isinstance(v, np.ndarray) and v.ndim and v.shape[-1] == 3 and k not in ("_arB",):
            np.testing.assert_array_equal(v[..., [0, 2]], after[k][..., [0, 2]], err_msg=k)
    assert core.t.tolist() == [3, 0, 3]
    assert core.pos[1, 0].tolist() == [0, 0] and core.heading[1, 0] == pytest.approx(PI / 4)
    assert res.collector_obs[1, 0, 2] == 0
    assert core.gn_remaining[1].sum() == pytest.approx(core.tasks[1].gn_data.sum())
    with pytest.raises(ConfigError, match="rows must have shape"):
        core.reset(rows=[True, False])
    with pytest.raises(ConfigError, match="not both"):
        core.reset(core.tasks, rows=[True, False, True])
    # integer indices are refused: read as a mask, index 0 would be False (row 0 not reset)
    with pytest.raises(ConfigError, match=r"rows must have shape \[3\] and dtype bool.*int"):
        core.reset(rows=[0, 1, 2])
    assert core.t.tolist() == [3, 0, 3]  # the refused reset changed nothing


def test_partial_reset_after_set_tasks_is_refused():
    cfg = WorldConfig(intruders=0)
    big = Task(gn_positions=[[10 * (g + 1)] * 2 for g in range(6)], gn_data=[1] * 6,
               cluster_center=[35, 35])
    small = Task(gn_positions=[[5, 5]], gn_data=[1], cluster_center=[5, 5])
    core = Core(cfg, batch_size=2)
    core.reset([big, big], seed=0)
    for _ in range(6):  # the collectors move on to later GNs (indices beyond the small G)
        core.step(np.array([[2], [2]]))
    core.set_tasks([small, small])
    # row 1 would keep its old GN index, out of bounds of the new G = 1 in the kernels
    with pytest.raises(ConfigError, match="rows must be all True.*set_tasks"):
        core.reset(rows=np.array([True, False]))
    core.reset(rows=np.array([True, True]))  # a full reset (by rows) clears the flag
    assert (core.connected < core.G).all()
    core.step(np.array([[2], [2]]))
    core.reset(rows=np.array([True, False]))  # partial resets allowed again
    assert core.t.tolist() == [0, 1]


def test_per_row_seeds_equal_single_resets():
    cfg = WorldConfig(intruders=4)
    tasks = TaskSampler(cfg).sample(3, seed=0)
    core = Core(cfg, batch_size=3)
    seeds = [11, 12, 13]
    res = core.reset(tasks, seeds=seeds)
    for b in range(3):
        one = Core(cfg, batch_size=1)
        r1 = one.reset(tasks[b], seed=seeds[b])
        np.testing.assert_array_equal(core.pos[b], one.pos[0])
        np.testing.assert_array_equal(core.heading[b], one.heading[0])
        np.testing.assert_array_equal(res.collector_obs[b], r1.collector_obs[0])
        np.testing.assert_array_equal(res.intruder_obs[b], r1.intruder_obs[0])
    # rows + seeds: only the chosen rows are redrawn
    p = core.pos
    core.reset(seeds=[1, 2, 13], rows=[True, False, False])
    np.testing.assert_array_equal(core.pos[1:], p[1:])
    with pytest.raises(ConfigError, match="need 3 seeds"):
        core.reset(seeds=[1, 2])


def test_reset_seed_reproducible():
    cfg = WorldConfig()
    core = Core(cfg, batch_size=4)
    tasks = TaskSampler(cfg).sample(4, seed=0)
    a = core.reset(tasks, seed=3).intruder_obs
    b = core.reset(tasks, seed=3).intruder_obs
    np.testing.assert_array_equal(a, b)


def test_tasks_of_different_sizes_are_padded():
    core = Core(WorldConfig(intruders=0), batch_size=2)
    core.reset([task((10, 10)), task((10, 10), (20, 20), (30, 30))])
    assert core.G == 3
    np.testing.assert_array_equal(core.gn_remaining[0], [1, 0, 0])
    assert core.row_info(0)["gn_remaining"] == [1.0]
    info = core.row_info(1)
    assert info["t"] == 0 and info["cause"] == ["none"] and info["connected"] == [0]


@pytest.mark.parametrize("kw, match", [
    ({"intruder_positions": np.full((1, 3, 2), 81.0)}, "intruder_positions must lie"),
    ({"intruder_positions": np.zeros((1, 2, 2))}, "intruder_positions must have shape"),
    ({"collector_positions": np.full((1, 1, 2), -1.0)}, "collector_positions must lie"),
    ({"collector_positions": np.zeros((1, 1, 3))}, "collector_positions must have shape"),
    ({"collector_headings": [[np.nan]]}, "collector_headings must be finite"),
    ({"intruder_actions": [[0, 1, 8]]}, "intruder"),
    ({"intruder_actions": [[0, 1, 1.5]]}, "1.5"),
    ({"tasks": [FAR_GN, FAR_GN]}, "need 1 tasks"),
    ({"tasks": task(*[(1, 1)] * 9)}, "9 GNs"),
])
def test_bad_reset_arguments_leave_the_state_unchanged(kw, match):
    core = core_at([(20, 20)], [0.0], [(40, 40), (50, 50), (60, 60)])
    step(core, STRAIGHT, intruder_actions=[EAST] * 3)
    before = snapshot(core)
    tasks = kw.pop("tasks", None)
    with pytest.raises(ConfigError, match=match):
        core.reset(tasks, seed=99, **kw)
    assert_same_state(before, snapshot(core))


@pytest.mark.parametrize("kw", [{"seed": -1}, {"seed": 1.5}, {"seeds": [-1]},
                                {"seeds": [2.5]}, {"seeds": [True]}])
def test_bad_seeds_leave_the_state_unchanged(kw):
    """A bad seed is refused before the new tasks are set (numpy would refuse it only after)."""
    core = core_at([(20, 20)], [0.0], [(40, 40), (50, 50), (60, 60)])
    step(core, STRAIGHT, intruder_actions=[EAST] * 3)
    before = snapshot(core)
    with pytest.raises(ConfigError, match="seed"):
        core.reset(task((10, 10), (30, 30)), **kw)
    assert_same_state(before, snapshot(core))


def test_step_before_reset():
    with pytest.raises(RuntimeError, match="before reset"):
        Core(WorldConfig()).step([[0]])
    with pytest.raises(ConfigError, match="no tasks"):
        Core(WorldConfig()).reset()
    with pytest.raises(ConfigError, match="batch_size"):
        Core(WorldConfig(), batch_size=0)


# ---------------------------------------------------------------- bad actions
@pytest.mark.parametrize("collector, intruder, match", [
    ([[5], [0]], None, r"collector action 5 is outside Discrete\(5\)"),
    ([[0], [-1]], None, "collector action -1 is outside"),
    ([0, 1], None, r"collector actions must have shape \[2, 1\], got \[2\]"),
    ([[0, 1], [0, 1]], None, "must have shape"),
    ([[0.0], [1.5]], None, "1.5"),
    ([[np.nan], [1]], None, "nan"),
    ([["a"], ["b"]], None, "'a'"),
    ([[True], [False]], None, "bool"),
    ([[0], [1]], [[0, 8], [0, 0]], r"intruder action 8 is outside Discrete\(8\)"),
    ([[0], [1]], [[0, 1]], "intruder actions must have shape"),
    ([[0], [1]], [[0, 1], [2.5, 0]], "2.5"),
])
def test_bad_actions_raise_and_leave_the_state_unchanged(collector, intruder, match):
    cfg = WorldConfig(intruders=2)
    core = Core(cfg, batch_size=2)
    core.reset(TaskSampler(cfg).sample(2, seed=0), seed=0)
    core.step([[1], [2]])
    before = snapshot(core)
    with pytest.raises(ValueError, match=match):
        core.step(collector, intruder)
    assert_same_state(before, snapshot(core))


def test_integral_floats_and_unsigned_ints_are_accepted():
    cfg = WorldConfig(intruders=1)
    a, b = Core(cfg, 2), Core(cfg, 2)
    for c in (a, b):
        c.reset(task((10, 10)), seed=0)
    ra = a.step(np.array([[1.0], [4.0]]), np.array([[3.0], [0.0]]))
    rb = b.step(np.array([[1], [4]], np.uint8), np.array([[3], [0]], np.uint8))
    np.testing.assert_array_equal(ra.collector_obs, rb.collector_obs)


def test_several_collectors_start_apart_and_fly_without_colliding():
    from uavswarm import Core, TaskSampler, WorldConfig

    cfg = WorldConfig(collectors=3, intruders=0)
    core = Core(cfg, 2)
    core.reset(TaskSampler(cfg).sample(2, seed=1), seed=0)
    np.testing.assert_allclose(core.pos[0, :, 0], [0.0, 2.0, 4.0])
    np.testing.assert_allclose(core.pos[0, :, 1], 0.0)
    res = core.step(np.full((2, 3), 2))  # all fly straight, in parallel, 2 m apart
    assert not res.terminated.any()


def test_collector_spacing_is_validated():
    from uavswarm import ConfigError, WorldConfig

    with pytest.raises(ConfigError, match="collector_spacing"):
        WorldConfig(collectors=3, collector_spacing=50.0)


def test_task_with_centre_outside_area_is_refused():
    from uavswarm import ConfigError, Core, Task, WorldConfig

    task = Task(gn_positions=[[1.0, 1.0]], gn_data=[1.0], cluster_center=[-5.0, 1.0])
    with pytest.raises(ConfigError, match="cluster_center"):
        Core(WorldConfig(), 1).reset(task, seed=0)


def test_seeds_reset_makes_the_internal_random_walk_reproducible():
    from uavswarm import Core, TaskSampler, WorldConfig

    cfg = WorldConfig()
    tasks = TaskSampler(cfg).sample(3, seed=2)
    runs = []
    for _ in range(2):
        core = Core(cfg, 3)
        core.reset(tasks, seeds=[5, 6, 7])
        for _ in range(5):
            core.step(np.full((3, 1), 2))
        runs.append(core.pos)
    np.testing.assert_array_equal(runs[0], runs[1])


def test_seeds_reset_does_not_replay_the_start_stream():
    """B = 1, reset(seeds=[s]): the core's own generator is not default_rng(s) again, so an
    autoreset episode does not restart the intruders where the first one did."""
    cfg = WorldConfig()
    core = Core(cfg, 1)
    core.reset(FAR_GN, seeds=[7])
    first = core.pos[0, 1:].copy()
    res = core.step([[0]], np.zeros((1, 3), int), autoreset=True)  # −60° from (0, 0): lost
    assert res.done[0]
    assert not np.array_equal(core.pos[0, 1:], first)


def test_set_tasks_requires_a_reset_before_the_next_step():
    from uavswarm import Core, TaskSampler, WorldConfig

    cfg = WorldConfig()
    core = Core(cfg, 2)
    core.reset(TaskSampler(cfg).sample(2, seed=0), seed=0)
    core.step(np.full((2, 1), 2))
    core.set_tasks(TaskSampler(cfg).sample(2, seed=1))
    with pytest.raises(RuntimeError, match="reset"):
        core.step(np.full((2, 1), 2))
    core.reset(seed=0)
    core.step(np.full((2, 1), 2))


def test_the_internal_random_walk_is_random_walk_actions():
    """``step`` without intruder actions plays ``random_walk_actions`` from the core's generator
    (the one implementation that ``wrappers.RandomWalk`` wraps too)."""
    from uavswarm import RandomWalk, random_walk_actions

    cfg = WorldConfig(intruders=4)
    tasks = TaskSampler(cfg).sample(5, seed=1)
    walked, given = Core(cfg, 5), Core(cfg, 5)
    walked.reset(tasks, seed=3)
    given.reset(tasks, seed=3)
    rng = copy.deepcopy(given.rng)
    a = np.full((5, 1), STRAIGHT)
    for _ in range(8):
        ia = random_walk_actions(rng, (5, 4), cfg)
        assert ia.shape == (5, 4) and ia.dtype == np.int64 and 0 <= ia.min() <= ia.max() < 8
        r1, r2 = walked.step(a), given.step(a, ia)  # no autoreset: it draws starts too
        np.testing.assert_array_equal(r1.intruder_obs, r2.intruder_obs)
    np.testing.assert_array_equal(walked.pos, given.pos)
    assert not walked.done.all()  # the intruders were still walking
    r1, r2 = np.random.default_rng(9), np.random.default_rng(9)
    np.testing.assert_array_equal(RandomWalk(cfg).act(np.zeros((7, 3)), r1),
                                  random_walk_actions(r2, (7,), cfg))


def test_check_seed_is_the_one_seed_check():
    from uavswarm.seeding import check_seed

    assert check_seed(np.int64(5)) == 5 and type(check_seed(np.int64(5))) is int
    assert check_seed(None) is None
    for bad in (-1, 1.0, True, "3"):
        with pytest.raises(ConfigError, match=f"seed must be None or a non-negative integer, "
                                              f"got {bad!r}"):
            check_seed(bad)
    with pytest.raises(ConfigError, match=r"seeds\[1\] must be a non-negative integer, got None"):
        check_seed(None, "seeds[1]", allow_none=False)


# ------------------------------------------------------------------ the border (docs/model.md §7)
def test_a_collector_back_on_the_border_is_not_lost():
    # from (0, 0) at π/4, turns +30°, −60°, −30°, −60° fly 75°, 15°, −15°, −75°: exact
    # arithmetic ends on y = 0, float32 at about −2e−6 m (outside by a rounding error): inside the
    # area (the border belongs to it), and put on the border
    core = core_at([(0.0, 0.0)], [PI / 4])
    for a in (3, 0, 1, 0):
        res = step(core, a)
    assert res.active[0, 0] and not res.terminated[0, 0] and CAUSES[core.cause[0, 0]] == "none"
    assert core.pos[0, 0, 1] == 0.0 and 0 < core.pos[0, 0, 0] <= 80
    assert res.collector_obs[0, 0, 1] == 0.0


@pytest.mark.parametrize("overshoot, lost", [(5e-5, False), (5e-4, True)])
def test_lost_means_beyond_the_border_by_more_than_the_tolerance(overshoot, lost):
    from uavswarm.core import BORDER_TOLERANCE
    assert 5e-5 < BORDER_TOLERANCE < 5e-4
    core = core_at([(1.0, 40.0)], [PI], collector_step=1.0 + overshoot)  # flies west to −overshoot
    res = step(core, STRAIGHT)
    assert (CAUSES[core.cause[0, 0]] == "lost") == lost
    if not lost:
        assert core.pos[0, 0, 0] == 0.0 and res.collector_reward[0, 0] > -2  # no P_lost


@pytest.mark.parametrize("action, shown", [(1e20, "1e+20"), (-3.0, "-3.0"), (7, "7")])
def test_an_out_of_range_action_is_reported_as_given(action, shown):
    core = core_at([(40.0, 40.0)], [0.0])
    with pytest.raises(ValueError, match=rf"collector action {re.escape(shown)} is outside"):
        core.step(np.array([[action]]), np.zeros((1, 0), np.int64))


@pytest.mark.parametrize("frame", ["absolute", "relative", "ego"])
def test_skipping_intruder_observations_changes_nothing_else(frame):
    """``step(..., intruder_obs=False)``: the intruders' observations are None, everything
    else (collectors' observations with their sensing of intruders, rewards, state, the
    random walk) is what a full step gives, for the same seeds."""
    cfg = WorldConfig(sensing_range=30.0, sensed_frame=frame)
    tasks = TaskSampler(cfg).sample(64, seed=2)
    full, lean = Core(cfg, 64), Core(cfg, 64)
    full.reset(tasks, seed=4), lean.reset(tasks, seed=4)
    rng = np.random.default_rng(0)
    sensed = 0
    for _ in range(2 * cfg.horizon):
        a = rng.integers(0, cfg.n_actions, (64, 1))
        r0, r1 = full.step(a, autoreset=True), lean.step(a, autoreset=True, intruder_obs=False)
        assert r1.intruder_obs is None and r0.intruder_obs.shape == (64, 3, 14)
        for name in r0._fields:
            if name != "intruder_obs":
                np.testing.assert_array_equal(getattr(r0, name), getattr(r1, name), name)
        sensed += int(r0.collector_obs[:, 0, full.collector_obs_layout.sensed].any(-1).sum())
        np.testing.assert_array_equal(full.pos, lean.pos)
    assert sensed > 0  # the collectors did sense intruders
    assert lean.observe(intruders=False)[1] is None
    np.testing.assert_array_equal(lean.observe()[1], full.observe()[1])


def test_intruder_obs_must_be_a_bool():
    core = Core(WorldConfig(), 2)
    core.reset(TaskSampler(WorldConfig()).sample(2, seed=0), seed=0)
    with pytest.raises(TypeError, match="intruder_obs must be True or False, got 'no'"):
        core.step(np.full((2, 1), STRAIGHT), intruder_obs="no")
