"""``sensed_frame = "relative"``: sensed positions relative to the observer (docs/model.md §4).

Hand-built situations check the documented fields; random episodes check that the option
changes nothing but those fields; the env passes PettingZoo's API tests with it; the scripted
avoider and pursuer act alike in both frames."""

import numpy as np
import pytest
from pettingzoo.test import api_test, parallel_api_test

import uavswarm
from tests._frames import avoider_runs
from uavswarm import ConfigError, Core, Task, TaskSampler, WorldConfig
from uavswarm.layout import observation_layout
from uavswarm.swarm_env import observation_bounds

L = 80.0
FAR_GN = Task(gn_positions=[[79.0, 1.0]], gn_data=[100.0], cluster_center=[40.0, 40.0])
EAST, NORTH = 0, 2


def placed(collectors, intruders, frame, B=1, **kw) -> Core:
    """A core with B rows; row b has collectors ``collectors[b]`` and intruders
    ``intruders[b]`` (metres), collectors heading east, intruders with action EAST."""
    cfg = WorldConfig(collectors=len(collectors[0]), intruders=len(intruders[0]),
                      sensed_frame=frame, **kw)
    core = Core(cfg, batch_size=B)
    core.reset(FAR_GN, intruder_positions=np.array(intruders, float),
               intruder_actions=np.zeros((B, cfg.intruders)),
               collector_positions=np.array(collectors, float),
               collector_headings=np.zeros((B, cfg.collectors)))
    return core


def slots(obs_row: np.ndarray, lay) -> np.ndarray:
    """[K, 5] the sensing slots of one observation."""
    return np.stack([obs_row[lay.slot(k).values] for k in range(lay.max_sensed)])


def test_the_option_is_validated_and_documented():
    assert WorldConfig().sensed_frame == "absolute"
    with pytest.raises(ConfigError, match=r"sensed_frame must be one of .*'egocentric'"):
        WorldConfig(sensed_frame="egocentric")
    rel = observation_layout(WorldConfig(sensed_frame="relative"), "collector")
    ab = observation_layout(WorldConfig(), "collector")
    assert rel.relative and not ab.relative and rel.names == ab.names and rel.dim == ab.dim
    assert "Δx/L, Δy/L" in rel.markdown() and "Δ = sensed − own position" in rel.markdown()
    assert "Δ" not in ab.markdown()
    assert "Δx/L" in observation_layout(WorldConfig(sensed_frame="relative"),
                                        "intruder").markdown()


def test_hand_built_relative_positions_nearest_first():
    # collector at (40, 40); intruders 5 m east, 8 m north, 12 m south (out of range)
    intr = [[(45, 40), (40, 48), (40, 28)]]
    core = placed([[(40, 40)]], intr, "relative")
    co, io = core.observe()
    lc, li = core.collector_obs_layout, core.intruder_obs_layout
    np.testing.assert_allclose(slots(co[0, 0], lc), [[1, 5 / L, 0, 0, 0], [1, 0, 8 / L, 0, 0]],
                               atol=1e-7)
    # intruder 0 at (45, 40) senses the collector 5 m west, then intruder 1 at Δ = (−5, 8)
    np.testing.assert_allclose(slots(io[0, 0], li), [[1, -5 / L, 0, 0, 0],
                                                     [1, -5 / L, 8 / L, 0, 0]], atol=1e-7)
    # the intruder at (40, 28) senses nobody: its slots stay all zeros
    np.testing.assert_array_equal(slots(io[0, 2], li), 0)
    # every other field is the absolute frame's
    ab_co, ab_io = placed([[(40, 40)]], intr, "absolute").observe()
    rest = np.ones(lc.dim, bool)
    rest[[lc.slot(k).x for k in range(2)] + [lc.slot(k).y for k in range(2)]] = False
    np.testing.assert_array_equal(co[0, 0, rest], ab_co[0, 0, rest])


def test_a_uav_at_the_observers_point_reads_exactly_zero():
    core = placed([[(33.3, 61.7)]], [[(33.3, 61.7)]], "relative")
    co, io = core.observe()
    s = core.collector_obs_layout.slot(0)
    assert co[0, 0, s.present] == 1 and co[0, 0, s.x] == 0 and co[0, 0, s.y] == 0


def test_after_a_move_velocities_stay_world_frame():
    # collector (40,40) → (50,40); intruder (52,44) → (52,49)
    res = []
    for frame in ("absolute", "relative"):
        core = placed([[(40, 40)]], [[(52, 44)]], frame)
        res.append(core.step(np.array([[2]]), np.array([[NORTH]])))
    lc = core.collector_obs_layout
    np.testing.assert_allclose(slots(res[1].collector_obs[0, 0], lc)[0],
                               [1, 2 / L, 9 / L, 0, 0.5], atol=1e-6)
    np.testing.assert_allclose(slots(res[1].intruder_obs[0, 0], core.intruder_obs_layout)[0],
                               [1, -2 / L, -9 / L, 1.0, 0], atol=1e-6)
    for k in (0, 3, 4):  # present, v_x, v_y unchanged
        i = lc.slot(0).present + k
        assert res[0].collector_obs[0, 0, i] == res[1].collector_obs[0, 0, i]


def test_rows_are_independent():
    cols = [[(40, 40)], [(10, 70)], [(75, 5)]]
    intr = [[(43, 44), (60, 60)], [(5, 70), (12, 72)], [(0, 0), (79, 9)]]
    core = placed(cols, intr, "relative", B=3)
    co, io = core.observe()
    for b in range(3):
        one_c, one_i = placed([cols[b]], [intr[b]], "relative").observe()
        np.testing.assert_array_equal(co[b], one_c[0])
        np.testing.assert_array_equal(io[b], one_i[0])


@pytest.mark.parametrize("kw", [{}, {"collectors": 2, "intruders": 4, "max_sensed": 3,
                                     "sensing_range": 30.0, "dtype": np.float64}])
def test_random_episodes_change_only_the_sensed_positions(kw):
    kw = dict(kw)
    dtype = kw.pop("dtype", np.float32)
    cores = [Core(WorldConfig(sensed_frame=f, **kw), batch_size=16, dtype=dtype)
             for f in ("absolute", "relative")]
    tasks = TaskSampler(cores[0].cfg).sample(16, 3)
    outs = [c.reset(tasks, seed=5) for c in cores]
    rng = np.random.default_rng(0)
    lays = cores[1].collector_obs_layout, cores[1].intruder_obs_layout
    for _ in range(30):
        for (ab, rel), lay in zip(((outs[0][0], outs[1][0]), (outs[0][1], outs[1][1])), lays):
            want = ab.copy()
            own = ab[..., lay.position]
            for k in range(lay.max_sensed):
                s = lay.slot(k)
                on = ab[..., s.present] > 0
                for i, j in ((s.x, 0), (s.y, 1)):
                    want[..., i] = np.where(on, ab[..., i] - own[..., j], ab[..., i])
                assert np.all(rel[..., [s.x, s.y]][~on] == 0)
            np.testing.assert_allclose(rel, want, atol=2e-7)
        a = rng.integers(0, 5, (16, cores[0].C))
        outs = [c.step(a, autoreset=True) for c in cores]
        np.testing.assert_array_equal(cores[0].pos, cores[1].pos)  # the world is the same
        np.testing.assert_array_equal(outs[0].collector_reward, outs[1].collector_reward)


def test_env_spaces_bound_relative_positions_and_pass_the_api_tests():
    cfg = WorldConfig(sensed_frame="relative")
    for kind in ("collector", "intruder"):
        lay = observation_layout(cfg, kind)
        low, high = observation_bounds(cfg, kind)
        s = lay.slot(0)
        assert low[s.x] < -1 and high[s.y] > 1 and low[s.present] == 0
        ab_low, ab_high = observation_bounds(WorldConfig(), kind)
        assert ab_low[s.x] == 0 and ab_high[s.x] == 1
    kw = {"sensed_frame": "relative", "intruders": 4, "sensing_range": 30.0}
    parallel_api_test(uavswarm.parallel_env(**kw), num_cycles=60)
    api_test(uavswarm.env(**kw), num_cycles=60)
    env = uavswarm.parallel_env(**kw)
    seen_negative = False
    for seed in range(5):
        obs, _ = env.reset(seed=seed)
        while env.agents:
            for agent, o in obs.items():
                assert env.observation_space(agent).contains(o), (agent, o)
                seen_negative |= bool((o < 0).any())
            obs, *_ = env.step({a: env.action_space(a).sample() for a in env.agents})
    assert seen_negative  # a relative position to the west or south occurred


def test_a_policy_of_one_frame_is_refused_in_the_other(tmp_path):
    from agents.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
    from agents.policy import PolicySpec, init_params
    rel, ab = WorldConfig(sensed_frame="relative"), WorldConfig()
    assert PolicySpec.for_collector(ab, (8, 6)).layout.endswith("center=0")  # absolute frame
    spec = PolicySpec.for_collector(rel, (8, 6))
    assert spec.layout.endswith(",frame=relative")
    assert PolicySpec.for_intruder(rel, (8, 6)).layout.endswith(",frame=relative")
    save_checkpoint(tmp_path / "rel.pt", spec=spec, cfg=rel, params=init_params(spec, 1, 0))
    with pytest.raises(CheckpointError, match="frame=relative"):
        load_checkpoint(tmp_path / "rel.pt", PolicySpec.for_collector(ab, (8, 6)))
    assert load_checkpoint(tmp_path / "rel.pt", spec).spec == spec


def test_the_scripted_policies_read_both_frames():
    runs = avoider_runs(("absolute", "relative"))
    a, r = runs["absolute"], runs["relative"]
    assert a.actions.equal(r.actions)
    np.testing.assert_array_equal(a.episode_return, r.episode_return)
    assert a.encounters.sum() > 0  # the avoider did sense UAVs and pursuers chased
