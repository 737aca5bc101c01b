"""Levers for learned avoidance: ``sensed_frame = "ego"`` (sensed offsets ÷ r_A and
velocities in the observer's heading frame, docs/model.md §4) and the training-only
``proximity_penalty`` (docs/model.md §5), on hand-built situations."""

import math

import numpy as np
import pytest

from agents.config import TrainConfig
from agents.learners.base import training_world
from tests._frames import avoider_runs, check_env_of_frame
from uavswarm import ConfigError, Core, Task, TaskSampler, WorldConfig
from uavswarm.layout import observation_layout, sensed_offset
from uavswarm.swarm_env import observation_bounds

FAR_GN = Task(gn_positions=[[79.0, 1.0]], gn_data=[100.0], cluster_center=[40.0, 40.0])
EAST, NORTH, WEST = 0, 2, 4  # intruder actions (8 headings)


def placed(collector, heading, intruders, intruder_actions=None, **kw) -> Core:
    """One row: a collector at ``collector`` (metres) heading ``heading`` (radians) and
    intruders at ``intruders``; ``kw`` goes to the WorldConfig (ego frame by default)."""
    kw.setdefault("sensed_frame", "ego")
    kw.setdefault("max_sensed", len(intruders))
    cfg = WorldConfig(intruders=len(intruders), **kw)
    core = Core(cfg, batch_size=1)
    ia = np.zeros((1, cfg.intruders)) if intruder_actions is None else intruder_actions
    core.reset(FAR_GN, intruder_positions=np.array([intruders], float), intruder_actions=ia,
               collector_positions=np.array([[collector]], float),
               collector_headings=np.array([[heading]]))
    return core


def slots(core: Core, obs_row: np.ndarray, kind: str = "collector") -> np.ndarray:
    lay = observation_layout(core.cfg, kind)
    return np.stack([obs_row[lay.slot(k).values] for k in range(lay.max_sensed)])


def test_the_option_is_validated_and_documented():
    ego = observation_layout(WorldConfig(sensed_frame="ego"), "collector")
    ab = observation_layout(WorldConfig(), "collector")
    assert ego.ego and not ego.relative and not ab.ego
    assert ego.names == ab.names and ego.dim == ab.dim
    assert "Δf/r_A, Δl/r_A, v_f, v_l" in ego.markdown()
    with pytest.raises(ConfigError, match=r"sensed_frame must be one of .*'ego'.*got 'egocentric'"):
        WorldConfig(sensed_frame="egocentric")


def test_heading_east_ahead_left_behind():
    # collector at (40, 40) heading east (0); r_A = 10: a UAV 5 m ahead, 8 m to the left
    # (north), 9 m behind (west)
    core = placed((40, 40), 0.0, [(45, 40), (40, 48), (31, 40)], max_sensed=3)
    co, _ = core.observe()
    np.testing.assert_allclose(slots(core, co[0, 0]), [[1, 0.5, 0, 0, 0], [1, 0, 0.8, 0, 0],
                                                      [1, -0.9, 0, 0, 0]], atol=1e-6)


def test_heading_north_rotates_the_offsets():
    # heading 90°: the UAV 5 m east is to the right (lateral −0.5), the one 8 m north dead
    # ahead, the one 8 m west to the left
    core = placed((40, 40), math.pi / 2, [(45, 40), (40, 48), (32, 40)])
    co, io = core.observe()
    np.testing.assert_allclose(slots(core, co[0, 0]), [[1, 0, -0.5, 0, 0], [1, 0.8, 0, 0, 0],
                                                      [1, 0, 0.8, 0, 0]], atol=1e-6)
    # the intruders see in their own heading frame: intruder 0 (east, heading its start
    # heading) has the collector 5 m west of it
    lay = core.intruder_obs_layout
    h = io[0, 0, lay.heading.start] * np.pi
    want = np.array([-5 * np.cos(h), 5 * np.sin(h)]) / 10
    np.testing.assert_allclose(slots(core, io[0, 0], "intruder")[0, 1:3], want, atol=1e-6)


def test_velocities_are_rotated_and_scaled_offsets_span_the_sensing_range():
    # collector (40,40) heading east moves to (50,40); the intruder (52,44) flies north to
    # (52,49): in the collector's frame it is 2 m ahead, 9 m left, flying left at 0.5
    core = placed((40, 40), 0.0, [(52, 44)])
    res = core.step(np.array([[2]]), np.array([[NORTH]]))
    np.testing.assert_allclose(slots(core, res.collector_obs[0, 0])[0], [1, 0.2, 0.9, 0, 0.5],
                               atol=1e-6)
    # a 20 m sensing range halves the offsets
    core = placed((40, 40), 0.0, [(52, 44)], sensing_range=20.0)
    res = core.step(np.array([[2]]), np.array([[NORTH]]))
    np.testing.assert_allclose(slots(core, res.collector_obs[0, 0])[0], [1, 0.1, 0.45, 0, 0.5],
                               atol=1e-6)


def test_blind_and_empty_slots_stay_zero():
    core = placed((40, 40), 0.3, [(45, 40), (70, 70)], sensing_range=0.0)
    co, io = core.observe()
    assert np.all(slots(core, co[0, 0]) == 0) and np.all(slots(core, io[0, 1], "intruder") == 0)
    core = placed((40, 40), 0.3, [(45, 40), (70, 70)])
    co, _ = core.observe()
    assert slots(core, co[0, 0])[0, 0] == 1 and np.all(slots(core, co[0, 0])[1] == 0)


def test_the_world_is_unchanged_and_sensed_offset_inverts_every_frame():
    kw = {"intruders": 4, "max_sensed": 3, "sensing_range": 30.0}
    cores = {f: Core(WorldConfig(sensed_frame=f, **kw), batch_size=16)
             for f in ("absolute", "relative", "ego")}
    tasks = TaskSampler(cores["ego"].cfg).sample(16, 3)
    outs = {f: c.reset(tasks, seed=5) for f, c in cores.items()}
    rng = np.random.default_rng(0)
    lay = cores["ego"].collector_obs_layout
    for _ in range(30):
        got = {}
        for f, c in cores.items():
            obs = outs[f].collector_obs[:, 0].astype(np.float64)
            got[f] = [sensed_offset(c.cfg, c.collector_obs_layout, obs, k) for k in range(3)]
        on = outs["ego"].collector_obs[:, 0, [lay.slot(k).present for k in range(3)]] > 0
        for k in range(3):
            for want, ego in zip(got["absolute"][k], got["ego"][k]):
                np.testing.assert_allclose(ego[on[:, k]], want[on[:, k]], atol=2e-4)
        a = rng.integers(0, 5, (16, 1))
        outs = {f: c.step(a, autoreset=True) for f, c in cores.items()}
        np.testing.assert_array_equal(cores["absolute"].pos, cores["ego"].pos)
        np.testing.assert_array_equal(outs["absolute"].collector_reward,
                                      outs["ego"].collector_reward)
    assert on.any()


def test_env_bounds_hold_and_api_tests_pass():
    kw = {"sensed_frame": "ego", "intruders": 4, "sensing_range": 30.0}
    low, high = observation_bounds(WorldConfig(**kw), "collector")
    s = observation_layout(WorldConfig(**kw), "collector").slot(0)
    assert low[s.x] <= -1 and high[s.y] >= 1
    check_env_of_frame(kw)


def test_the_scripted_policies_read_the_ego_frame():
    runs = avoider_runs(("absolute", "ego"))
    a, e = runs["absolute"], runs["ego"]
    assert a.encounters.sum() > 0
    # float32 rounding of the rotation may flip a near-tie, so most, not all, actions agree
    assert (a.actions == e.actions).float().mean() > 0.95
    assert abs(float(a.episode_return.mean()) - float(e.episode_return.mean())) < 10


# ---------------------------------------------------------------- proximity penalty
def test_proximity_penalty_is_validated_off_by_default_and_training_only():
    assert WorldConfig().proximity_penalty == 0 and TrainConfig().train_proximity_penalty == 0
    with pytest.raises(ConfigError, match=r"proximity_penalty must be >= 0, got -1.0"):
        WorldConfig(proximity_penalty=-1.0)
    with pytest.raises(ConfigError, match=r"proximity_margin must be > 0, got 0.0"):
        WorldConfig(proximity_margin=0.0)
    with pytest.raises(ConfigError,
                       match=r"train_proximity_penalty must be in \[0, 1e\+06\], got -2.0"):
        TrainConfig(train_proximity_penalty=-2.0)
    cfg = WorldConfig()
    assert training_world(cfg, TrainConfig()) is cfg
    tw = training_world(cfg, TrainConfig(train_proximity_penalty=20.0))
    assert tw == cfg.replace(proximity_penalty=20.0)


@pytest.mark.parametrize("start, action, want", [
    ((53, 44), WEST, 20 * (1 - math.sqrt(20) / 5)),  # ends 4.47 m away: penalised
    ((53, 40), EAST, 0.0),  # ends 8 m away: beyond the margin
])
def test_proximity_penalty_on_hand_built_slots(start, action, want):
    # collector (40,40) east → (50,40); the intruder ends at (48,44) or (58,40)
    base, pen = (placed((40, 40), 0.0, [start], sensed_frame="absolute", proximity_penalty=p,
                        proximity_margin=5.0) for p in (0.0, 20.0))
    r0 = base.step(np.array([[2]]), np.array([[action]]))
    r1 = pen.step(np.array([[2]]), np.array([[action]]))
    assert not r1.terminated.any()
    np.testing.assert_allclose(r0.collector_reward - r1.collector_reward, want, rtol=1e-9)
    np.testing.assert_allclose(np.subtract(base.row_info(0)["episode_return"],
                                           pen.row_info(0)["episode_return"]), want, rtol=1e-6)
    np.testing.assert_array_equal(base.pos, pen.pos)


def test_a_colliding_collector_gets_only_the_collision_penalty():
    # head-on: collector (40,40) east, intruder (53,40) west: they meet within the slot
    base, pen = (placed((40, 40), 0.0, [(53, 40)], proximity_penalty=p) for p in (0.0, 20.0))
    r0 = base.step(np.array([[2]]), np.array([[WEST]]))
    r1 = pen.step(np.array([[2]]), np.array([[WEST]]))
    assert r1.terminated.all()
    np.testing.assert_array_equal(r0.collector_reward, r1.collector_reward)


def test_the_ego_preset_is_paper_adapt_with_the_two_levers():
    """paper_avoid's 'ego' preset: same tasks, losses and protocol as paper_adapt; the
    evaluation world keeps the paper's 3 intruders and reward (no proximity penalty), only the
    training world gets it."""
    from scenarios.scenario import load_scenario
    pe, pa = load_scenario("paper_avoid", preset="ego"), load_scenario("paper_adapt")
    assert pe.world == pa.world.replace(sensed_frame="ego", proximity_margin=5.0)
    assert pe.world.proximity_penalty == 0 and pe.world.intruders == 3
    assert pe.tasks == pa.tasks and pe.eval == pa.eval and pe.loss_config() == pa.loss_config()
    tc = pe.train_config("fomaml")
    assert tc == pa.train_config("fomaml").replace(train_proximity_penalty=20.0,
                                                   collision_beta=50.0)  # unread: no head
    assert tc.collision_hidden == 0
    assert training_world(pe.world, tc).proximity_penalty == 20.0
