"""The one observation layout: its fields, the core's observations read through it, the env's
bounds set by it, and docs/model.md's and the env docstring's tables rendered from it."""

import copy
import inspect
import itertools
import pickle
from pathlib import Path

import numpy as np
import pytest

import uavswarm
from uavswarm import Core, TaskSampler, UAVSwarmEnv, WorldConfig, observation_layout
from uavswarm.layout import SENSED_FIELDS, SENSED_WIDTH
from uavswarm.swarm_env import observation_bounds

MODEL = Path(__file__).resolve().parents[1] / "docs" / "model.md"
CONFIGS = [WorldConfig(knows_center=kc, max_sensed=k, id_bits=m, gn_max=4, collectors=c,
                       intruders=n)
           for kc, k, m, c, n in itertools.product([False, True], [0, 1, 3], [2, 4], [1, 2],
                                                   [0, 3])]


def test_default_fields_and_indices():
    c = observation_layout(WorldConfig(knows_center=True), "collector")
    assert c.names == ("position", "time", "goal_distance", "heading", "gn_data", "gn_id",
                       "sensed", "center")
    assert (c.position, c.time, c.goal_distance, c.heading, c.gn_data, c.gn_id, c.sensed,
            c.center) == (slice(0, 2), slice(2, 3), slice(3, 4), slice(4, 5), slice(5, 6),
                          slice(6, 9), slice(9, 19), slice(19, 21))
    assert c.dim == 21 and c.slot(1) == (14, 15, 16, 17, 18) and c.slot(1).values == slice(14, 19)
    i = observation_layout(WorldConfig(), "intruder")
    assert i.names == ("position", "heading", "time", "sensed") and i.dim == 14
    assert (i.heading, i.time, i.sensed) == (slice(2, 3), slice(3, 4), slice(4, 14))
    assert observation_layout(WorldConfig(), "collector").dim == 19  # no centre by default


@pytest.mark.parametrize("cfg", CONFIGS, ids=range(len(CONFIGS)))
def test_fields_tile_the_vector_and_match_the_core(cfg):
    core = Core(cfg, batch_size=2)
    res = core.reset(TaskSampler(cfg).sample(2, seed=0), seed=0)
    for kind, obs in [("collector", res.collector_obs), ("intruder", res.intruder_obs)]:
        lay = observation_layout(cfg, kind)
        assert lay.fields[0].slice.start == 0
        for a, b in zip(lay.fields, lay.fields[1:]):
            assert a.slice.stop == b.slice.start
        assert obs.shape[-1] == lay.dim == observation_bounds(cfg, kind)[0].size
        assert lay.sensed.stop - lay.sensed.start == SENSED_WIDTH * cfg.max_sensed
    assert uavswarm.collector_obs_dim(cfg) == core.collector_obs_layout.dim
    assert uavswarm.intruder_obs_dim(cfg) == core.intruder_obs_layout.dim
    assert ("center" in core.collector_obs_layout) == cfg.knows_center


def test_core_observations_read_through_the_layout():
    cfg = WorldConfig(knows_center=True, intruders=3, max_sensed=3)
    core = Core(cfg, batch_size=64)
    core.reset(TaskSampler(cfg).sample(64, seed=1), seed=1)
    rng = np.random.default_rng(0)
    lc, li = core.collector_obs_layout, core.intruder_obs_layout
    L = cfg.area_size
    for _ in range(15):
        res = core.step(rng.integers(0, cfg.n_actions, (64, 1)), autoreset=True)
        co, io, pos = res.collector_obs[:, 0], res.intruder_obs, core.pos
        np.testing.assert_allclose(co[:, lc.position] * L, pos[:, 0], rtol=1e-6, atol=1e-4)
        np.testing.assert_allclose(io[..., li.position] * L, pos[:, 1:], rtol=1e-6, atol=1e-4)
        np.testing.assert_allclose(co[:, lc.heading][:, 0] * np.pi, core.heading[:, 0],
                                   rtol=1e-6)
        np.testing.assert_allclose(co[:, lc.time][:, 0], core.t / cfg.horizon, rtol=1e-6)
        np.testing.assert_allclose(co[:, lc.center] * L, [t.cluster_center for t in core.tasks],
                                   rtol=1e-6)
        bits = co[:, lc.gn_id] @ (2 ** np.arange(cfg.id_bits)[::-1])
        np.testing.assert_array_equal(np.where(core.connected[:, 0] >= 0, bits, 0),
                                      np.maximum(core.connected[:, 0], 0))
        for k in range(cfg.max_sensed):  # a present slot names a UAV at its position
            s = lc.slot(k)
            seen = co[:, s.present] == 1
            xy = co[seen][:, [s.x, s.y]] * L
            d = np.abs(pos[seen][:, 1:] - xy[:, None]).max(-1)
            assert (d.min(-1) < 1e-3).all()
            np.testing.assert_array_equal(co[~seen][:, s.values], 0)


def test_bounds_are_set_field_by_field():
    cfg = WorldConfig(intruder_step=15.0, knows_center=True)
    lay = observation_layout(cfg, "collector")
    low, high = observation_bounds(cfg, "collector")
    assert low[lay.heading] == -1 and high[lay.heading] == 1
    assert (low[lay.position] < 0).all() and (high[lay.position] > 1).all()
    assert (low[lay.gn_id] == 0).all() and (high[lay.center] == 1).all()
    s = lay.slot(1)
    assert low[s.present] == 0 and high[s.x] == 1
    assert low[s.vx] == low[s.vy] == pytest.approx(-1.5, abs=1e-3)


def test_unknown_fields_kinds_and_slots_are_refused():
    lay = observation_layout(WorldConfig(), "intruder")
    with pytest.raises(AttributeError, match="intruder observation has no field 'gn_id'"):
        _ = lay.gn_id
    with pytest.raises(IndexError, match="sensing slot 2"):
        lay.slot(2)
    with pytest.raises(ValueError, match="kind must be one of"):
        observation_layout(WorldConfig(), "ground_node")
    assert pickle.loads(pickle.dumps(lay)) == lay == copy.deepcopy(lay)
    assert SENSED_FIELDS == ("present", "x", "y", "vx", "vy")


def _tables() -> list[str]:
    return [observation_layout(WorldConfig(knows_center=True), "collector").markdown(),
            observation_layout(WorldConfig(), "intruder").markdown()]


def test_model_doc_tables_are_the_layout():
    """docs/model.md's §4 shows exactly the layout's tables (regenerate them with
    ``observation_layout(cfg, kind).markdown()`` when the layout changes)."""
    text = MODEL.read_text(encoding="utf-8")
    section = text[text.index("## 4. "):text.index("## 5. ")]
    for table in _tables():
        assert table in section, f"docs/model.md's §4 should contain\n{table}"
    assert section.count("| index | field |") == 2


def test_env_docstring_tables_are_the_layout():
    doc = inspect.cleandoc(UAVSwarmEnv.__doc__)
    section = doc[doc.index("## Observation Space"):doc.index("## Rewards")]
    for table in _tables():
        assert table in section, f"UAVSwarmEnv's docstring should contain\n{table}"
    assert section.count("| index |") == 2
