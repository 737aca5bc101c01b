"""Rules that a planted fault once slipped past: the exact collision threshold, ended collectors
that no longer collide, the sampler's distribution, and an autoreset after data was collected."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from uavswarm import CAUSES, Core, Task, WorldConfig

PI = math.pi
STRAIGHT, LEFT_60 = 2, 4  # collector actions 0..4 turn by -60°, -30°, 0, 30°, 60°
EAST = 0  # intruder action k: heading 2πk/8


def task(*gns, data=1.0) -> Task:
    gns = np.array(gns, dtype=float).reshape(-1, 2)
    return Task(gn_positions=gns, gn_data=np.full(len(gns), data), cluster_center=(40.0, 40.0))


FAR_GN = task((79.0, 1.0), data=100.0)


def placed(collectors, headings, intruders=(), tasks=FAR_GN, **cfg_kw) -> Core:
    """A B = 1 core with every UAV placed by hand (intruders' headings east)."""
    cfg = WorldConfig(collectors=len(collectors), intruders=len(intruders), **cfg_kw)
    core = Core(cfg, batch_size=1)
    core.reset(tasks, intruder_positions=np.array(intruders, float).reshape(1, -1, 2),
               intruder_actions=np.zeros((1, len(intruders))),
               collector_positions=np.array(collectors, float)[None],
               collector_headings=np.array(headings, float)[None])
    return core


def causes(core) -> list[str]:
    return [CAUSES[c] for c in core.cause[0]]


@pytest.mark.parametrize("check", ["swept", "endpoint"])
@pytest.mark.parametrize("gap, collides", [(1.0, False), (0.999, True)])
def test_collision_means_closer_than_two_radii(check, gap, collides):
    # the collector flies east from (40, 40) at 10 m a slot, the intruder east from (40, 40+gap)
    # at 5 m: the closest approach is the start (gap); for the end-of-slot check the intruder
    # starts 5 m ahead, so the two end level, gap apart. r_u = 0.5: 2·r_u = 1 exactly.
    start = 40.0 if check == "swept" else 45.0
    core = placed([(40.0, 40.0)], [0.0], [(start, 40.0 + gap)], collision_check=check)
    res = core.step(np.array([[STRAIGHT]]), np.array([[EAST]]))
    assert core.cfg.uav_radius == 0.5
    assert (causes(core) == ["collision"]) == collides
    assert bool(res.terminated[0, 0]) == collides


def test_an_ended_collector_is_no_obstacle():
    # collector 1 reaches the final area at (72, 70) in slot 1 and ends there; in slot 2
    # collector 0 flies from (62, 70) onto that very point: no collision, it arrives too
    core = placed([(52.0, 70.0), (72.0, 60.0)], [0.0, PI / 2])
    core.step(np.array([[STRAIGHT, STRAIGHT]]), np.zeros((1, 0), np.int64))
    assert causes(core) == ["none", "goal"]
    frozen = core.pos[0, 1].copy()
    core.step(np.array([[STRAIGHT, STRAIGHT]]), np.zeros((1, 0), np.int64))
    np.testing.assert_allclose(core.pos[0, 0], frozen, atol=1e-4)  # flew right through it
    assert causes(core) == ["goal", "goal"]


def test_sampling_follows_the_softmax():
    # 200k draws of 5 actions: every frequency within 5 standard errors of softmax(logits);
    # a sign error in the Gumbel noise (or sampling the argmin) is off by far more
    from agents.policy import sample_actions
    logits = torch.tensor([1.0, 0.0, -1.0, 2.0, 0.5])
    n = 200_000
    draws = sample_actions(logits.expand(n, -1), torch.Generator().manual_seed(0))
    freq = torch.bincount(draws, minlength=5).double() / n
    p = torch.softmax(logits.double(), -1)
    se = torch.sqrt(p * (1 - p) / n)
    assert torch.all((freq - p).abs() < 5 * se), (freq, p)
    assert sample_actions(logits[None], None, greedy=True).item() == 3


def test_autoreset_after_collecting_starts_clean():
    # slot 1: straight onto the GN at (7.07, 7.07), collecting all its 0.3; slots 2-3: two
    # 60° turns fly it out over x = 0 (lost); autoreset must restore the GN's data and clear
    # the episode's totals, so the new episode collects the 0.3 again in its first slot
    g = task((7.07, 7.07), data=0.3)
    core = Core(WorldConfig(intruders=0), batch_size=1)
    core.reset(g, seed=0)
    res = core.step(np.array([[STRAIGHT]]), autoreset=True)
    assert res.collected[0, 0] == pytest.approx(0.3, rel=1e-6)
    assert core.gn_remaining[0, 0] == 0 and core.data_collected[0, 0] > 0
    for _ in range(2):
        res = core.step(np.array([[LEFT_60]]), autoreset=True)
    assert res.done[0] and res.terminated[0, 0]  # lost, and the row restarted
    assert core.t[0] == 0 and causes(core) == ["none"]
    assert core.data_collected[0, 0] == 0 and core.episode_return[0, 0] == 0
    assert core.gn_remaining[0, 0] == pytest.approx(0.3) and core.connected[0, 0] == 0
    np.testing.assert_array_equal(core.pos[0, 0], [0.0, 0.0])
    res = core.step(np.array([[STRAIGHT]]), autoreset=True)
    assert res.collected[0, 0] == pytest.approx(0.3, rel=1e-6)
