"""Adaptation and the Table II evaluation: shapes, the curve's meaning, 'no update', the 95 %
confidence interval, the report formats, and that adaptation raises reward on unseen tasks."""

import csv
import io
import json
import math

import numpy as np
import pytest
import torch

from agents.adapt import EvalResult, adapt, ci95, evaluate, t_quantile
from agents.policy import PolicySpec, init_params, repeat_params
from uavswarm import CAUSES, ConfigError, TaskSampler, WorldConfig

CFG = WorldConfig()
SPEC = PolicySpec.for_collector(CFG)
UNSEEN = TaskSampler(CFG).sample(8, seed=100)


def test_adapt_shapes_and_zero_updates():
    phi = init_params(SPEC, 1, seed=0)
    r = adapt(CFG, UNSEEN[:3], phi, updates=2, episodes=3, seed=0)
    assert r.curve.shape == r.success_curve.shape == r.data_curve.shape == (3, 3)
    assert r.params["w1"].shape == (3, *phi["w1"].shape[1:])
    assert not torch.equal(r.params["w1"][0], phi["w1"][0])
    r0 = adapt(CFG, UNSEEN[:3], phi, updates=0, episodes=3, seed=0)
    assert r0.curve.shape == (1, 3)
    assert all(torch.equal(r0.params[n], repeat_params(phi, 3)[n]) for n in phi)
    # row 0 is the first rollout, with φ itself: the same whether or not updates follow
    np.testing.assert_array_equal(r0.curve[0], r.curve[0])
    with pytest.raises(ConfigError, match="updates"):
        adapt(CFG, UNSEEN[:3], phi, updates=-1)


def test_adaptation_raises_reward_on_unseen_tasks():
    """From a fresh initialisation, 8 Adam(0.02) updates × 10 episodes per task raise the mean
    reward over 8 unseen tasks well above 'no update' (both measured greedily, Table II)."""
    phi = init_params(SPEC, 1, seed=0)
    r = adapt(CFG, UNSEEN, phi, updates=8, episodes=10, seed=0)
    assert r.curve[-1].mean() > r.curve[0].mean() + 15
    none = evaluate(CFG, UNSEEN, phi, updates=0, eval_episodes=10, seed=0).summary()
    adapted = evaluate(CFG, UNSEEN, phi, updates=8, episodes=10, eval_episodes=10,
                       seed=0).summary()
    assert adapted["reward"] > none["reward"] + 40
    assert adapted["data_collected"] > none["data_collected"]


def test_evaluate_report():
    phi = init_params(SPEC, 1, seed=1)
    ev = evaluate(CFG, UNSEEN[:4], phi, updates=1, episodes=3, eval_episodes=5, seed=3)
    assert ev.n_tasks == 4 and ev.adaptation.curve.shape == (1, 4)
    s = ev.summary()
    for m in ("data_collected", "success_rate", "reward"):
        assert s[m] == pytest.approx(ev.per_task[m].mean())
        assert s[m + "_ci"] == pytest.approx(ci95(ev.per_task[m]))
    assert sum(s[f"cause_{c}"] for c in CAUSES[1:]) == 4 * 5  # every episode ended somehow
    assert np.all((0 <= ev.per_task["success_rate"]) & (ev.per_task["success_rate"] <= 1))
    doc = json.loads(ev.to_json())
    assert doc["summary"]["reward"] == pytest.approx(s["reward"])
    assert doc["settings"]["eval_episodes"] == 5 and len(doc["per_task"]["reward"]) == 4
    rows = ev.to_csv_rows()
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rows[0]))
    w.writeheader()
    w.writerows(rows)
    assert len(buf.getvalue().splitlines()) == 5 and rows[2]["task"] == 2
    assert isinstance(rows[0]["cause_lost"], int)
    # greedy evaluation from a fixed seed is reproducible
    again = evaluate(CFG, UNSEEN[:4], phi, updates=1, episodes=3, eval_episodes=5, seed=3)
    np.testing.assert_array_equal(again.per_task["reward"], ev.per_task["reward"])


def test_confidence_interval_is_student_t():
    assert t_quantile(0.975, 1) == pytest.approx(12.7062047, rel=1e-6)
    assert t_quantile(0.975, 10) == pytest.approx(2.2281389, rel=1e-6)
    assert t_quantile(0.975, 199) == pytest.approx(1.9719565, rel=1e-6)
    v = np.array([1.0, 2.0, 4.0, 7.0])
    assert ci95(v) == pytest.approx(3.1824463 * v.std(ddof=1) / 2, rel=1e-6)
    assert math.isnan(ci95(np.array([3.0])))
    one = EvalResult({"data_collected": np.ones(1), "success_rate": np.ones(1),
                      "reward": np.ones(1), **{f"cause_{c}": np.ones(1, int) for c in CAUSES[1:]}})
    assert json.loads(one.to_json())["summary"]["reward_ci"] is None  # NaN → null, valid JSON


def test_every_initialisation_is_measured_on_the_same_episodes():
    """Table II rows are paired: with one seed, the measured episodes' intruders are the same
    whatever the initialisation and however many updates it was adapted with."""
    from agents.adapt import evaluate
    from agents.policy import PolicySpec, init_params
    from uavswarm import TaskSampler, WorldConfig

    # a crowded little world: whether the straight path collides depends on the intruders
    cfg = WorldConfig(horizon=8, area_size=30.0, final_area_size=5.0, intruders=10,
                      uav_radius=1.5, collector_step=4.0, intruder_step=4.0)
    tasks = TaskSampler(cfg).sample(2, seed=3)
    spec = PolicySpec.for_collector(cfg)
    straight = init_params(spec, 1, seed=0)
    for name in ("w3",):
        straight[name] = straight[name] * 0
    straight["b3"] = straight["b3"] * 0
    straight["b3"][..., 2] = 10.0  # always "no turn": the same path in every episode
    a = evaluate(cfg, tasks, straight, updates=0, eval_episodes=16, seed=7)
    b = evaluate(cfg, tasks, straight, updates=2, episodes=2, lr=0.0, eval_episodes=16, seed=7)
    assert 0 < a.per_task["cause_collision"].sum() < 32  # the intruders matter here
    for k in ("reward", "cause_collision", "cause_goal"):
        np.testing.assert_array_equal(a.per_task[k], b.per_task[k])


def test_protocol_streams_are_evaluates_adaptation_and_measurement():
    """``evaluate`` = adapt on ``protocol_streams(seed)[0]`` then the measured episodes on
    ``[1]`` (the figures' greedy episode draws from ``[1]`` too); the two streams differ."""
    from agents.adapt import protocol_streams
    from agents.rollout import rollout
    cfg = WorldConfig(horizon=12)
    tasks = TaskSampler(cfg).sample(2, seed=3)
    phi = init_params(PolicySpec.for_collector(cfg, (8, 6)), 1, seed=0)
    a, m = protocol_streams(7)
    assert a.integers(2 ** 62) != m.integers(2 ** 62)
    res = evaluate(cfg, tasks, phi, updates=2, episodes=3, lr=0.02, eval_episodes=4, seed=7)
    a, m = protocol_streams(7)
    ad = adapt(cfg, tasks, phi, 2, 3, 0.02, a, final_rollout=False)
    ev = rollout(cfg, tasks, ad.params, 4, m, greedy=True)
    np.testing.assert_array_equal(res.per_task["data_collected"], ev.data_collected.mean(1))
