"""The avoidance options beside the collision head: its calibration metric on a hand-made
batch, the hard mask (never every action), the 'collision_or_lost' label, faster intruders in
training, and the one-line errors for bad values."""

import numpy as np
import pytest
import torch

from agents.calibration import calibration, head_calibration
from agents.config import LossConfig, TrainConfig
from agents.learners.base import training_world
from agents.loss import collision_labels
from agents.policy import (
    HEAD_NAMES,
    PARAM_NAMES,
    Actor,
    PolicySpec,
    TorchPolicy,
    init_params,
    risky_actions,
)
from agents.rollout import Rollout, rollout
from uavswarm import ConfigError, TaskSampler, WorldConfig
from uavswarm.core import COLLISION, GOAL, LOST

torch.set_num_threads(1)
CFG = WorldConfig(horizon=15)


def hand_head(cb2, b3=(0.0, 0.0, 0.0, 0.0, 2.0), beta=0.0):
    """A net of 2 inputs and 5 actions whose outputs do not depend on the input: policy
    logits ``b3``, collision logits ``cb2`` (per action)."""
    spec = PolicySpec(2, 5, (2, 2), "", 2, beta)
    p = init_params(spec, 1, seed=0)
    for n in PARAM_NAMES + HEAD_NAMES[:-1]:
        p[n] = torch.zeros_like(p[n])
    p["b3"] = torch.tensor([[list(b3)]], dtype=torch.float32)
    p["cb2"] = torch.tensor([[list(cb2)]], dtype=torch.float32)
    return spec, p


def test_calibration_on_a_hand_made_batch():
    # bins [0, 0.5) and [0.5, 1]: predictions 0.1, 0.1 (one positive) and 0.9, 0.7 (both)
    cal = calibration([0.1, 0.1, 0.9, 0.7], [0, 1, 1, 1], [0, 1, 1, 1], 2, edges=(0, 0.5, 1))
    assert cal.count.tolist() == [2, 2]
    np.testing.assert_allclose(cal.predicted, [0.1, 0.8])
    np.testing.assert_allclose(cal.observed, [0.5, 1.0])
    assert cal.ece == pytest.approx(0.5 * 0.4 + 0.5 * 0.2)
    assert cal.brier == pytest.approx((0.01 + 0.81 + 0.01 + 0.09) / 4)
    assert cal.action_count.tolist() == [1, 3]
    np.testing.assert_allclose(cal.action_predicted, [0.1, (0.1 + 0.9 + 0.7) / 3])
    np.testing.assert_allclose(cal.action_observed, [0.0, 1.0])
    assert [r["bin"] for r in cal.rows()] == ["[0, 0.5)", "[0.5, 1]"]
    # perfectly calibrated bins: ECE 0; an empty bin is left out
    ok = calibration([0.25] * 4 + [1.0], [1, 0, 0, 0, 1], edges=(0, 0.5, 0.9, 1))
    assert ok.ece == pytest.approx(0.0) and ok.count.tolist() == [4, 0, 1]
    assert np.isnan(ok.predicted[1]) and len(ok.rows()) == 2
    with pytest.raises(ValueError, match=r"probabilities in \[0, 1\], got the range \[0, 1.5\]"):
        calibration([0.0, 1.5], [0, 1])
    with pytest.raises(ValueError, match="one label per prediction, got 2 predictions and 1"):
        calibration([0.0, 0.5], [0])
    with pytest.raises(ValueError, match=r"bin edges must rise from 0 to 1, got \[0.0, 0.5\]"):
        calibration([0.1], [0], edges=(0, 0.5))


def test_head_calibration_reads_the_taken_actions_of_flown_slots():
    _, p = hand_head([np.log(0.2 / 0.8), 0.0, 0.0, 0.0, np.log(0.1 / 0.9)])
    mask = torch.tensor([[[1, 1, 0], [1, 0, 0]]], dtype=torch.bool)
    actions = torch.tensor([[[4, 0, 2], [0, 1, 1]]])
    z = np.zeros((1, 2))
    batch = Rollout(obs=torch.zeros(1, 2, 3, 2), actions=actions, rewards=torch.zeros(1, 2, 3),
                    mask=mask, data_collected=z, success=z, cause=np.array([[COLLISION, LOST]]),
                    episode_return=z, length=mask.sum(-1).numpy())
    cal = head_calibration(p, batch, edges=(0, 0.15, 1))
    # flown: (4 → p 0.1, y 0), (0 → 0.2, y 1: the collision's last slot), (0 → 0.2, y 0: lost)
    assert cal.count.tolist() == [1, 2]
    np.testing.assert_allclose(cal.predicted, [0.1, 0.2], rtol=1e-6)
    np.testing.assert_allclose(cal.observed, [0.0, 0.5])
    assert cal.action_count.tolist() == [2, 0, 0, 0, 1]
    lost = head_calibration(p, batch, "collision_or_lost", edges=(0, 0.15, 1))
    np.testing.assert_allclose(lost.observed, [0.0, 1.0])
    with pytest.raises(ValueError, match="needs a collision head"):
        head_calibration(init_params(PolicySpec(2, 5), 1), batch)


def test_labels_collision_or_lost():
    mask = torch.ones(1, 3, 2, dtype=torch.bool)
    z = np.zeros((1, 3))
    batch = Rollout(obs=torch.zeros(1, 3, 2, 1), actions=torch.zeros(1, 3, 2, dtype=torch.int64),
                    rewards=torch.zeros(1, 3, 2), mask=mask, data_collected=z, success=z,
                    cause=np.array([[COLLISION, LOST, GOAL]]), episode_return=z,
                    length=np.full((1, 3), 2))
    assert collision_labels(batch).tolist() == [[[0, 1], [0, 0], [0, 0]]]
    assert collision_labels(batch, "collision_or_lost").tolist() == [[[0, 1], [0, 1], [0, 0]]]
    with pytest.raises(ValueError, match="got 'lost'"):
        collision_labels(batch, "lost")
    with pytest.raises(ConfigError, match=r"collision_label must be one of .*got 'lost'"):
        LossConfig(collision_label="lost")


@pytest.mark.parametrize("cb2, removed", [
    ([3.0, -3.0, 0.0, -3.0, 3.0], [True, False, True, False, True]),    # σ: .95 .05 .5 .05 .95
    ([3.0, 3.0, 2.0, 3.0, 3.0], [True, True, False, True, True]),       # all risky: least stays
    ([3.0, 2.0, 2.0, 3.0, 3.0], [True, False, False, True, True]),      # a tie of the least
    ([-5.0] * 5, [False] * 5),                                          # none risky
])
def test_the_mask_never_removes_every_action(cb2, removed):
    spec, p = hand_head(cb2)
    obs = torch.zeros(1, 3, 2)
    bad = risky_actions(p, obs, 0.4)
    assert bad.shape == (1, 3, 5) and bad[0, 0].tolist() == removed
    assert not bad.all(-1).any()
    greedy = Actor(p, None, greedy=True, collision_mask=0.4)(obs)
    assert not any(removed[a] for a in greedy[0].tolist())
    sampled = Actor(p, torch.Generator().manual_seed(0), collision_mask=0.4)(
        torch.zeros(1, 200, 2))
    assert not any(removed[a] for a in sampled[0].tolist())
    pol = TorchPolicy(p, spec, greedy=True, collision_mask=0.4)
    assert not removed[int(pol.act(np.zeros((1, 2), np.float32), np.random.default_rng(0))[0])]


def test_the_mask_on_random_heads_keeps_an_action_in_every_row():
    spec = PolicySpec.for_collector(CFG, (8, 8), 6, 1.0)
    p = init_params(spec, 3, seed=4)
    p["c2"] = torch.randn(p["c2"].shape, generator=torch.Generator().manual_seed(1)) * 3
    obs = torch.rand(3, 50, spec.obs_dim, generator=torch.Generator().manual_seed(2))
    for thr in (1e-6, 0.1, 0.5, 1.0):
        assert not risky_actions(p, obs, thr).all(-1).any()
    assert not risky_actions(p, obs, 1.0).any()  # 1: nothing is above it
    # in a rollout: a masked greedy policy is played end to end
    tasks = TaskSampler(CFG).sample(3, seed=0)
    cfg = CFG.replace(intruders=6)
    out = rollout(cfg, tasks, p, 4, 0, greedy=True, collision_mask=0.01)
    assert out.mask.any()


@pytest.mark.parametrize("thr, match", [
    (0.0, r"probability in \(0, 1\], got 0.0"), (1.5, r"got 1.5"), (-0.1, r"got -0.1"),
    (True, r"got True")])
def test_bad_mask_thresholds_name_the_value(thr, match):
    _, p = hand_head([0.0] * 5)
    with pytest.raises(ValueError, match=match):
        Actor(p, None, greedy=True, collision_mask=thr)


def test_a_mask_needs_a_head():
    p = init_params(PolicySpec(2, 5), 1)
    with pytest.raises(ValueError, match="threshold 0.2 needs a collision head"):
        Actor(p, None, greedy=True, collision_mask=0.2)
    assert not risky_actions(p, torch.zeros(1, 2, 2), 0.2).any()


def test_faster_intruders_only_in_training():
    tc = TrainConfig(train_intruder_step=10.0, train_intruder_count=5)
    w = training_world(CFG, tc)
    assert (w.intruder_step, w.intruders) == (10.0, 5)
    assert training_world(CFG, TrainConfig()) is CFG
    with pytest.raises(ConfigError, match=r"train_intruder_step must be <= area_size "
                                          r"\(80.0\), got 100.0"):
        training_world(CFG, TrainConfig(train_intruder_step=100.0))
    with pytest.raises(ConfigError, match=r"train_intruder_step must be in .*got -1.0"):
        TrainConfig(train_intruder_step=-1.0)


def test_a_head_in_a_world_without_intruders_names_its_size():
    head = dict(collision_hidden=16, loss=LossConfig(collision_coef=1.0))
    with pytest.raises(ConfigError, match=r"collision_hidden = 16 needs intruders in the "
                                          r"training world \(intruders = 0"):
        training_world(CFG.replace(intruders=0), TrainConfig(**head))
    with pytest.raises(ConfigError, match=r"collision_hidden = 16 needs intruders.*"
                                          r"train_intruder_count = 0"):
        training_world(CFG, TrainConfig(**head, train_intruder_count=0))
    # intruders in training only, or a head that also learns the flights out of the area
    training_world(CFG.replace(intruders=0), TrainConfig(**head, train_intruder_count=3))
    training_world(CFG.replace(intruders=0), TrainConfig(
        collision_hidden=16, loss=LossConfig(collision_coef=1.0,
                                             collision_label="collision_or_lost")))


def test_the_eval_mask_touches_the_measured_episodes_only():
    from agents.adapt import evaluate
    cfg = CFG.replace(intruders=4)
    tasks = TaskSampler(cfg).sample(3, seed=5)
    spec = PolicySpec.for_collector(cfg, (8, 8), 4, 1.0)
    p = init_params(spec, 1, seed=1)
    p["cb2"] = torch.tensor([[[9.0, 9.0, 9.0, 9.0, -9.0]]])  # only action 4 is 'safe'
    p["w3"] = torch.zeros_like(p["w3"])
    p["b3"] = torch.tensor([[[0.0, 0.0, 30.0, 0.0, 0.0]]])  # unmasked: straight on (action 2)
    kw = dict(updates=2, episodes=3, lr=0.01, eval_episodes=4, seed=3)
    plain, masked = evaluate(cfg, tasks, p, **kw), evaluate(cfg, tasks, p, **kw,
                                                             collision_mask=0.5)
    np.testing.assert_array_equal(plain.adaptation.curve, masked.adaptation.curve)
    assert masked.settings["collision_mask"] == 0.5 and "collision_mask" not in plain.settings
    # from (0, 0) heading 45°, a turn of +60° leaves the area in the first slot
    m = masked.summary()
    assert m["cause_lost"] + m["cause_collision"] == 12 and m["cause_lost"] >= 10
    assert plain.summary()["cause_lost"] == 0 < plain.summary()["cause_goal"]
    s = plain.summary()
    assert 0 <= s["cause_collision_unsensed"] <= s["cause_collision"]


def test_adaptation_options_of_the_eval_table():
    from scenarios.scenario import load_scenario
    base = load_scenario("paper_avoid")
    assert base.loss_config() == LossConfig() and base.adapt_paths() is None
    head = load_scenario("paper_avoid", ["eval.adapt_collision_coef=2.0",
                                         "train.loss.collision_label=collision_or_lost"])
    assert head.loss_config() == LossConfig(collision_coef=2.0,
                                            collision_label="collision_or_lost")
    paths = load_scenario("paper_avoid", ["eval.adapt_intruder_paths=per_task"])
    assert paths.adapt_paths() == "per_task" and paths.world.intruder_paths == "per_episode"
    with pytest.raises(ConfigError, match=r"adapt_intruder_paths must be one of .*got 'fixed'"):
        load_scenario("paper_avoid", ["eval.adapt_intruder_paths=fixed"])


def test_per_task_paths_in_adaptation_only():
    from agents.adapt import evaluate
    cfg = CFG.replace(intruders=4)
    tasks = TaskSampler(cfg).sample(2, seed=5)
    p = init_params(PolicySpec.for_collector(cfg), 1, seed=1)
    kw = dict(updates=1, episodes=3, lr=0.01, eval_episodes=3, seed=3)
    world = evaluate(cfg, tasks, p, **kw)
    fixed = evaluate(cfg, tasks, p, **kw, adapt_intruder_paths="per_task")
    again = evaluate(cfg.replace(intruder_paths="per_task"), tasks, p, **kw)
    assert fixed.settings["adapt_intruder_paths"] == "per_task"
    # the adaptation met the tasks' own walks, as in a per_task world ...
    np.testing.assert_array_equal(fixed.adaptation.curve, again.adaptation.curve)
    assert not np.array_equal(fixed.adaptation.curve, world.adaptation.curve)
