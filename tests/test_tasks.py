"""Tasks and p(T): reproducible sampling, the distribution's ranges, JSON files, validation."""

import json

import numpy as np
import pytest

from uavswarm import ConfigError, Task, TaskSampler, WorldConfig, load_tasks, save_tasks


def test_sampler_reproducible_from_seed():
    s = TaskSampler(WorldConfig())
    a, b, c = s.sample(20, seed=3), s.sample(20, seed=3), s.sample(20, seed=4)
    assert a == b
    assert a != c
    rng1, rng2 = np.random.default_rng(9), np.random.default_rng(9)
    assert s.sample(5, rng1) == s.sample(5, rng2)


def test_sampled_tasks_follow_the_config():
    cfg = WorldConfig(area_size=50.0, gn_min=3, gn_max=8, gn_data=2.5, cluster_std=40.0)
    tasks = TaskSampler(cfg).sample(400, seed=0)
    g = np.array([t.n_gns for t in tasks])
    assert g.min() == 3 and g.max() == 8  # both ends are drawn
    for t in tasks:
        assert np.all((t.gn_positions >= 0) & (t.gn_positions <= 50.0))  # clipped
        assert np.all((t.cluster_center >= 0) & (t.cluster_center <= 50.0))
        np.testing.assert_array_equal(t.gn_data, 2.5)
        assert (t.tx_power, t.noise_power, t.path_loss_exponent, t.altitude) == \
            (cfg.tx_power, cfg.noise_power, cfg.path_loss_exponent, cfg.altitude)


def test_gns_cluster_around_the_centre():
    tasks = TaskSampler(WorldConfig(cluster_std=5.0)).sample(300, seed=1)
    off = np.concatenate([t.gn_positions - t.cluster_center for t in tasks
                          if np.all((t.cluster_center > 20) & (t.cluster_center < 60))])
    assert abs(off.mean()) < 0.6
    assert 4.5 < off.std() < 5.5


def test_channel_ranges_are_honoured():
    cfg = WorldConfig(tx_power_range=(0.05, 0.2), noise_power_range=(1e-8, 1e-4),
                      path_loss_exponent_range=(2.0, 4.0), altitude_range=(5.0, 30.0))
    tasks = TaskSampler(cfg).sample(600, seed=2)
    P = np.array([t.tx_power for t in tasks])
    s2 = np.array([t.noise_power for t in tasks])
    gam = np.array([t.path_loss_exponent for t in tasks])
    H = np.array([t.altitude for t in tasks])
    for v, (lo, hi) in [(P, cfg.tx_power_range), (s2, cfg.noise_power_range),
                        (gam, cfg.path_loss_exponent_range), (H, cfg.altitude_range)]:
        assert v.min() >= lo and v.max() <= hi
        assert len(np.unique(v)) == len(v)
    # σ² is log-uniform: log10 σ² is uniform on [-8, -4] (a uniform σ² would sit near 1e-4)
    lg = np.log10(s2)
    assert abs(np.median(lg) + 6) < 0.3
    assert np.mean(lg < -7) == pytest.approx(0.25, abs=0.06)
    assert abs(np.median(P) - 0.125) < 0.015  # uniform, not log-uniform


def test_json_round_trip(tmp_path):
    tasks = TaskSampler(WorldConfig(altitude_range=(5.0, 15.0))).sample(7, seed=5)
    p = tmp_path / "tasks.json"
    save_tasks(tasks, p, meta={"seed": 5})
    back = load_tasks(p)
    assert back == tasks
    for a, b in zip(back, tasks):
        np.testing.assert_array_equal(a.gn_positions, b.gn_positions)
        assert a.altitude == b.altitude
    assert json.loads(p.read_text())["meta"] == {"seed": 5}
    assert [f.name for f in tmp_path.iterdir()] == ["tasks.json"]  # no temp file left


@pytest.mark.parametrize("content", [
    "not json {",
    '{"format": "someone-else/2", "tasks": []}',
    "[1, 2, 3]",
    '{"format": "uavswarm-tasks/1"}',
    '{"format": "uavswarm-tasks/1", "tasks": 5}',
    '{"format": "uavswarm-tasks/1", "tasks": [7]}',
    '{"format": "uavswarm-tasks/1", "tasks": [{"gn_positions": [[1, 2]]}]}',
    '{"format": "uavswarm-tasks/1", "tasks": [{"gn_positions": [[1, 2]], "gn_data": [1],'
    ' "cluster_center": [0, 0], "colour": "red"}]}',
])
def test_corrupt_or_foreign_file_is_a_config_error(tmp_path, content):
    p = tmp_path / "t.json"
    p.write_text(content)
    with pytest.raises(ConfigError, match="t.json"):
        load_tasks(p)


def test_binary_file_is_a_config_error(tmp_path):
    p = tmp_path / "t.json"
    p.write_bytes(b"\xff\xfe\x00\x81garbage")
    with pytest.raises(ConfigError):
        load_tasks(p)


def _task(**kw):
    d = {"gn_positions": [[1.0, 2.0], [3.0, 4.0]], "gn_data": [1.0, 1.0],
         "cluster_center": [2.0, 3.0]}
    d.update(kw)
    return Task(**d)


@pytest.mark.parametrize("kw, match", [
    ({"gn_positions": [1.0, 2.0]}, "gn_positions must have shape"),
    ({"gn_positions": np.zeros((0, 2)), "gn_data": []}, "gn_positions must have shape"),
    ({"gn_data": [1.0]}, r"gn_data must have shape \[2\]"),
    ({"cluster_center": [1.0]}, "cluster_center must have shape"),
    ({"gn_positions": [[1.0, np.nan], [0, 0]]}, "gn_positions must be finite"),
    ({"gn_data": [1.0, -1.0]}, "gn_data must be >= 0"),
    ({"tx_power": 0.0}, "tx_power must be a positive number, got 0.0"),
    ({"noise_power": -1e-6}, "noise_power must be a positive number"),
    ({"altitude": float("inf")}, "altitude must be a positive number"),
    ({"path_loss_exponent": "4"}, "path_loss_exponent must be a positive number, got '4'"),
    ({"altitude": True}, "altitude must be a positive number, got True"),
])
def test_task_validation(kw, match):
    with pytest.raises(ConfigError, match=match):
        _task(**kw)


def test_task_is_immutable_data():
    src = np.array([[1.0, 2.0], [3.0, 4.0]])
    t = _task(gn_positions=src, altitude=np.float32(12.0))
    src[0, 0] = 99.0
    assert t.gn_positions[0, 0] == 1.0  # copied
    assert t.altitude == 12.0 and isinstance(t.altitude, float)
    with pytest.raises(ValueError):
        t.gn_positions[0, 0] = 5.0
    assert "G=2" in repr(t)


def test_task_must_fit_the_id_bits():
    t = Task(gn_positions=np.zeros((9, 2)), gn_data=np.ones(9), cluster_center=[0, 0])
    with pytest.raises(ConfigError, match="9 GNs"):
        t.check_fits(WorldConfig())
    t.check_fits(WorldConfig(id_bits=4))


def test_sample_count_validation():
    with pytest.raises(ConfigError, match="got -1"):
        TaskSampler().sample(-1)
    assert TaskSampler().sample(0, seed=1) == []
