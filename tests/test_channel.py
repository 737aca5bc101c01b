"""The channel of eqs. (1)–(4) against docs/model.md §1's sanity values, and the core's rate."""

import math

import numpy as np
import pytest

from uavswarm import Core, Task, WorldConfig, channel


@pytest.mark.parametrize("d, snr, rate", [
    (0.0, 10.0, math.log2(11.0)),
    (10.0, 1.7678, 1.4687),
    (20.0, 0.17889, 0.23742),
])
def test_sanity_values_of_spec(d, snr, rate):
    assert channel.snr(d) == pytest.approx(snr, rel=1e-4)
    assert channel.rate(d) == pytest.approx(rate, rel=1e-4)


def test_snr_is_gain_over_path_loss():
    d = np.linspace(0, 100, 11)
    for P, s2, g, H in [(0.1, 1e-6, 4.0, 10.0), (0.3, 1e-7, 2.5, 25.0)]:
        expect = P / s2 * channel.antenna_gain(d, H) / channel.path_loss(d, H, g)
        np.testing.assert_allclose(channel.snr(d, P, s2, g, H), expect, rtol=1e-12)
        np.testing.assert_allclose(channel.rate(d, P, s2, g, H), np.log2(1 + expect),
                                   rtol=1e-12)


def test_channel_broadcasts_and_decreases_with_distance():
    d = np.arange(0.0, 80.0, 0.5)[:, None]
    r = channel.rate(d, altitude=np.array([5.0, 10.0, 20.0]))
    assert r.shape == (d.shape[0], 3)
    assert np.all(np.diff(r, axis=0) < 0)
    assert channel.antenna_gain(0.0) == pytest.approx(1.0)


def _one_step_rate(task: Task, start, heading, cfg: WorldConfig) -> tuple[float, np.ndarray]:
    core = Core(cfg.replace(intruders=0), batch_size=1)
    core.reset(task, collector_positions=[[start]], collector_headings=[[heading]])
    res = core.step([[cfg.n_actions // 2]])  # straight on
    return float(res.collected[0, 0]), core.pos[0, 0].astype(np.float64)


@pytest.mark.parametrize("consts", [
    {},  # the paper's channel
    {"tx_power": 0.5, "noise_power": 3e-7, "path_loss_exponent": 2.7, "altitude": 22.0},
    {"tx_power": 0.02, "noise_power": 1e-5, "path_loss_exponent": 3.3, "altitude": 4.0},
])
def test_core_rate_equals_channel_rate_at_new_position(consts):
    cfg = WorldConfig()
    gn = np.array([23.0, 9.0])
    task = Task(gn_positions=[gn], gn_data=[1e6], cluster_center=gn, **consts)
    got, p = _one_step_rate(task, (3.0, 4.0), 0.3, cfg)
    np.testing.assert_allclose(p, [3 + 10 * math.cos(0.3), 4 + 10 * math.sin(0.3)], rtol=1e-6)
    expect = channel.rate(np.hypot(*(p - gn)), task.tx_power, task.noise_power,
                          task.path_loss_exponent, task.altitude)
    assert got == pytest.approx(float(expect), rel=2e-5)


def test_batch_rows_use_their_own_channel():
    gn = np.array([[10.0, 10.0]])
    tasks = [Task(gn_positions=gn, gn_data=[1e6], cluster_center=gn[0], altitude=h,
                  path_loss_exponent=g) for h, g in [(10.0, 4.0), (30.0, 2.0), (5.0, 3.0)]]
    core = Core(WorldConfig(intruders=0), batch_size=3)
    core.reset(tasks)
    res = core.step(np.full((3, 1), 2))
    d = np.hypot(*(core.pos[0, 0].astype(np.float64) - gn[0]))
    for b, t in enumerate(tasks):
        assert res.collected[b, 0] == pytest.approx(
            float(channel.rate(d, t.tx_power, t.noise_power, t.path_loss_exponent, t.altitude)),
            rel=2e-5)


def test_snr_and_rate_are_the_terms_form():
    d = np.linspace(0, 60, 13)
    for consts in [(0.1, 1e-6, 4.0, 10.0), (0.3, 1e-7, 2.5, 25.0)]:
        terms = channel.snr_terms(*consts)
        np.testing.assert_array_equal(channel.snr(d, *consts), channel.snr_at(d * d, *terms))
        np.testing.assert_array_equal(channel.rate(d, *consts), channel.rate_at(d * d, *terms))


def test_core_rate_is_channel_rate_at_bit_for_bit():
    """The core collects ``channel.rate_at`` of its float32 squared distance and float32 terms:
    the same float operations, hence the same bits."""
    gn = np.array([[23.0, 9.0]])
    consts = [(0.1, 1e-6, 4.0, 10.0), (0.5, 3e-7, 2.7, 22.0), (0.02, 1e-5, 3.3, 4.0)]
    tasks = [Task(gn_positions=gn, gn_data=[1e6], cluster_center=gn[0], tx_power=P,
                  noise_power=s2, path_loss_exponent=g, altitude=H) for P, s2, g, H in consts]
    core = Core(WorldConfig(intruders=0), batch_size=3)
    core.reset(tasks, collector_positions=[[[3.0, 4.0]]] * 3, collector_headings=[[0.3]] * 3)
    res = core.step(np.full((3, 1), 2))
    p, g = core.pos[:, 0].T[:, None], core.gn_pos[:, 0].T[:, None]  # [2, 1, B] float32
    d2 = (p[0] - g[0]) ** 2 + (p[1] - g[1]) ** 2
    terms = [np.array(v, np.float64).astype(np.float32)[None]
             for v in channel.snr_terms(*np.array(consts).T)]
    expect = channel.rate_at(d2, *terms)
    assert expect.dtype == np.float32
    np.testing.assert_array_equal(res.collected.T, expect.astype(np.float64))
