"""The collision head (a learned safety layer, docs/model.md §5): off by default and then the
paper's net bit for bit; the logits h − β·softplus(c); the labels; a supervised term that
trains the head alone; checkpoints and learners carry it; a short training learns to avoid an
action that collides."""

import numpy as np
import pytest
import torch

from agents.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from agents.config import LossConfig, TrainConfig
from agents.learners import make_learner
from agents.loss import collision_labels, collision_loss, reinforce_loss
from agents.policy import (
    HEAD_NAMES,
    PARAM_NAMES,
    Actor,
    PolicySpec,
    TorchPolicy,
    check_params,
    collision_logits,
    init_params,
    logits,
)
from agents.rollout import Rollout, rollout
from uavswarm import ConfigError, TaskSampler, WorldConfig
from uavswarm.core import COLLISION, GOAL, LOST

CFG = WorldConfig(horizon=15)
SPEC = PolicySpec.for_collector(CFG)
HEAD = PolicySpec.for_collector(CFG, (50, 20), 8, 5.0)


def test_off_by_default_is_the_papers_net():
    assert TrainConfig().collision_hidden == 0 and LossConfig().collision_coef == 0
    assert SPEC.collision_hidden == 0 and "collision_hidden" not in SPEC.to_dict()
    assert set(SPEC.to_dict()) == {"obs_dim", "n_actions", "hidden", "layout"}
    p, q = init_params(SPEC, 2, seed=3), init_params(HEAD, 2, seed=3)
    assert tuple(p) == PARAM_NAMES and tuple(q) == PARAM_NAMES + HEAD_NAMES
    for n in PARAM_NAMES:  # the head is drawn after the policy's layers
        assert torch.equal(p[n], q[n])
    obs = torch.rand(2, 6, SPEC.obs_dim, generator=torch.Generator().manual_seed(0))
    h = torch.relu(torch.relu(obs @ p["w1"] + p["b1"]) @ p["w2"] + p["b2"]) @ p["w3"] + p["b3"]
    assert torch.allclose(logits(p, obs), h, atol=1e-6)
    # the head starts at c = 0: every logit lowered by β·log 2, the same policy
    assert not q["c2"].any() and not q["cb2"].any()
    assert torch.allclose(logits(q, obs), h - 5.0 * np.log(2.0), atol=1e-5)
    assert PolicySpec.from_dict(SPEC.to_dict()) == SPEC
    assert PolicySpec.from_dict(HEAD.to_dict()) == HEAD


def test_logits_formula_on_hand_built_values():
    p = init_params(PolicySpec(2, 3, (2, 2), "", 2, 2.0), 1, seed=0)
    for n in PARAM_NAMES + HEAD_NAMES[:-1]:
        p[n] = torch.zeros_like(p[n])
    p["b3"] = torch.tensor([[[1.0, 0.0, -1.0]]])  # h = (1, 0, −1) whatever the input
    p["cb2"] = torch.tensor([[[3.0, -3.0, 0.0]]])  # c = (3, −3, 0)
    obs = torch.zeros(1, 1, 2)
    sp = torch.log1p(torch.exp(torch.tensor([3.0, -3.0, 0.0])))  # softplus = −log(1 − σ(c))
    want = torch.tensor([1.0, 0.0, -1.0]) - 2.0 * sp
    assert torch.allclose(logits(p, obs)[0, 0], want, atol=1e-6)
    assert torch.allclose(sp, -torch.log(1 - torch.sigmoid(torch.tensor([3.0, -3.0, 0.0]))))
    assert torch.allclose(collision_logits(p, obs)[0, 0], torch.tensor([3.0, -3.0, 0.0]))
    # the Actor (buffers, inference mode) and TorchPolicy play the same logits: greedy → 1
    assert int(Actor(p, None, greedy=True)(obs)[0, 0]) == 1
    assert TorchPolicy(p, PolicySpec(2, 3, (2, 2), "", 2, 2.0)).act(
        np.zeros((1, 2), np.float32), np.random.default_rng(0))[0] == 1
    p["cbeta"] = torch.zeros(1, 1, 1)  # β = 0: the policy's own logits
    assert torch.allclose(logits(p, obs)[0, 0], torch.tensor([1.0, 0.0, -1.0]))


def hand_batch(T=4, D=3, A=5, seed=0):
    """K = 1, M = 3 episodes: a collision at slot 2 (length 3), a goal (length 4), a loss of
    the area at slot 0 (length 1)."""
    g = torch.Generator().manual_seed(seed)
    mask = torch.tensor([[[1, 1, 1, 0], [1, 1, 1, 1], [1, 0, 0, 0]]], dtype=torch.bool)
    n = np.zeros((1, 3))
    return Rollout(obs=torch.rand(1, 3, T, D, generator=g),
                   actions=torch.randint(A, (1, 3, T), generator=g),
                   rewards=torch.rand(1, 3, T, generator=g) * mask, mask=mask,
                   data_collected=n, success=n, cause=np.array([[COLLISION, GOAL, LOST]]),
                   episode_return=n, length=mask.sum(-1).numpy())


def test_labels_mark_a_collision_episodes_last_flown_slot():
    y = collision_labels(hand_batch())
    assert y.shape == (1, 3, 4)
    assert y.tolist() == [[[0, 0, 1, 0], [0, 0, 0, 0], [0, 0, 0, 0]]]


def test_rollout_keeps_the_encounter_slots():
    tasks = TaskSampler(CFG).sample(2, seed=1)
    cfg = CFG.replace(intruders=6)
    batch = rollout(cfg, tasks, init_params(PolicySpec.for_collector(cfg), 2, seed=0), 5, 3)
    assert batch.sensed.shape == batch.mask.shape and batch.sensed.any()
    assert not (batch.sensed & ~batch.mask).any()
    np.testing.assert_array_equal(batch.sensed.sum(-1).numpy(), batch.encounters)
    sub = batch.subset(tasks=1, rows=slice(1, 3))
    assert torch.equal(sub.sensed, batch.sensed[1:2, 1:3])


def test_the_supervised_term_trains_only_the_head_and_never_beta():
    spec = PolicySpec(3, 5, (6, 4), "", 7, 3.0)
    p = init_params(spec, 1, seed=1)
    p["c2"] = torch.rand(p["c2"].shape, generator=torch.Generator().manual_seed(1)) - 0.5
    p = {n: v.requires_grad_(True) for n, v in p.items()}  # (c2 = 0 would stop c1's gradient)
    batch = hand_batch()
    grads = torch.autograd.grad(collision_loss(p, batch, 2.0).sum(), list(p.values()),
                                allow_unused=True)
    g = dict(zip(p, grads))
    assert all(g[n] is None for n in PARAM_NAMES)  # the policy's layers: not in the term
    assert all(g[n].abs().sum() > 0 for n in ("c1", "cb1", "c2", "cb2"))
    assert torch.equal(g["cbeta"], torch.zeros(1, 1, 1))
    # eq. (6)'s part gives the head nothing: with collision_coef 0 its gradients are zero
    full = dict(zip(p, torch.autograd.grad(reinforce_loss(p, batch, LossConfig())[0].sum(),
                                           list(p.values()))))
    assert all(not full[n].any() for n in HEAD_NAMES)
    assert all(full[n].abs().sum() > 0 for n in PARAM_NAMES)
    # and the term's value: coef × the mean BCE of the taken action over the 8 flown slots
    c = collision_logits(p, batch.obs.reshape(1, 12, 3)).view(1, 3, 4, 5)
    ca = c.gather(-1, batch.actions.unsqueeze(-1)).squeeze(-1)[batch.mask]
    y = collision_labels(batch)[batch.mask]
    bce = -(y * torch.log(torch.sigmoid(ca)) + (1 - y) * torch.log(1 - torch.sigmoid(ca)))
    assert torch.allclose(collision_loss(p, batch, 2.0), 2.0 * bce.mean(), atol=1e-6)
    # collision_slots = "encounter": only the flown slots that sensed a UAV
    with pytest.raises(ValueError, match="'encounter' needs a batch with its encounter slots"):
        collision_loss(p, batch, 2.0, "encounter")
    batch.sensed = torch.tensor([[[0, 1, 1, 0], [1, 0, 0, 0], [0, 0, 0, 0]]], dtype=torch.bool)
    enc = batch.sensed[batch.mask]
    assert torch.allclose(collision_loss(p, batch, 2.0, "encounter"), 2.0 * bce[enc].mean(),
                          atol=1e-6)
    with pytest.raises(ConfigError, match=r"collision_slots must be one of .*got 'all'"):
        LossConfig(collision_slots="all")


def test_checkpoint_round_trip_and_refusal(tmp_path):
    p = init_params(HEAD, 1, seed=2)
    save_checkpoint(tmp_path / "h.pt", spec=HEAD, cfg=CFG, params=p)
    ck = load_checkpoint(tmp_path / "h.pt", expect_layout=HEAD)
    assert ck.spec == HEAD and all(torch.equal(ck.params[n], p[n]) for n in p)
    with pytest.raises(ValueError, match=r"parameters \['c1', 'c2', 'cb1', 'cb2', 'cbeta'\] "
                                         r"are not in"):
        check_params(p, SPEC)
    with pytest.raises(ValueError, match="parameter 'c1' missing"):
        check_params(init_params(SPEC, 1, seed=2), HEAD)
    with pytest.raises(ValueError, match="expected the spec's collision_beta = 4.0"):
        check_params(p, PolicySpec.for_collector(CFG, (50, 20), 8, 4.0))
    with pytest.raises(ValueError, match="parameter c1 has shape"):
        check_params(p, PolicySpec.for_collector(CFG, (50, 20), 9, 5.0))
    doc = torch.load(tmp_path / "h.pt", weights_only=True)
    doc["spec"] = SPEC.to_dict()  # a spec without the head over parameters with it
    torch.save(doc, tmp_path / "s.pt")
    with pytest.raises(CheckpointError, match="malformed checkpoint.*are not in"):
        load_checkpoint(tmp_path / "s.pt")


@pytest.mark.parametrize("kw, match", [
    ({"collision_hidden": -1}, r"collision_hidden must be >= 0, got -1"),
    ({"collision_hidden": 8}, r"collision_hidden = 8 needs loss.collision_coef > 0"),
    ({"loss": LossConfig(collision_coef=0.5)}, r"loss.collision_coef = 0.5 needs a collision head"),
    ({"collision_hidden": 8, "loss": LossConfig(collision_coef=1.0), "algo": "pursuit"},
     r"collision_hidden = 8 is not for algo 'pursuit'"),
    ({"collision_beta": -2.0}, r"collision_beta must be in \[0, 1e\+06\], got -2.0"),
])
def test_bad_values_name_the_value(kw, match):
    with pytest.raises(ConfigError, match=match):
        TrainConfig(**kw)
    with pytest.raises(ConfigError, match=r"collision_coef must be >= 0, got -1.0"):
        LossConfig(collision_coef=-1.0)


@pytest.mark.parametrize("algo", ["fomaml", "joint", "vanilla", "maml", "reptile"])
def test_learners_train_the_head_and_keep_beta(algo, tmp_path):
    tasks = TaskSampler(CFG).sample(4, seed=0)
    tc = TrainConfig(algo=algo, meta_batch=2, inner_updates=2, episodes=3, hidden=(8, 6),
                     collision_hidden=4, collision_beta=2.5,
                     loss=LossConfig(collision_coef=1.0), joint_lr=0.01)
    learner = make_learner(CFG.replace(intruders=6), tasks, tc)
    assert learner.spec.collision_hidden == 4 and learner.spec.collision_beta == 2.5
    before = {n: v.detach().clone() for n, v in learner.phi.items()}
    for _ in range(3):
        learner.step()
    assert not torch.equal(before["c1"], learner.phi["c1"].detach())
    assert torch.equal(learner.phi["cbeta"].detach(), torch.full((1, 1, 1), 2.5))
    save_checkpoint(tmp_path / "c.pt", spec=learner.spec, cfg=learner.cfg, params=learner.phi)
    assert load_checkpoint(tmp_path / "c.pt").spec == learner.spec


def test_a_short_training_learns_to_avoid_the_colliding_action():
    """A synthetic world: one slot per episode, the observation's first input says whether a
    UAV is ahead; then action 3 (the policy's favourite by its biases) always collides and
    every other action is safe.  Adam on the supervised term alone (rewards 0) learns a high
    collision logit for action 3 with a UAV ahead only, and the greedy policy then avoids it
    there and keeps it elsewhere."""
    g = torch.Generator().manual_seed(0)
    spec = PolicySpec(2, 5, (4, 4), "", 16, 5.0)
    p = {n: v.requires_grad_(True) for n, v in init_params(spec, 1, seed=0).items()}
    with torch.no_grad():
        p["w3"].zero_()
        p["b3"].copy_(torch.tensor([[[0.0, 0.0, 0.0, 2.0, 0.0]]]))
    opt = torch.optim.Adam(list(p.values()), lr=0.05)
    M = 256
    for _ in range(200):
        ahead = (torch.rand(1, M, 1, generator=g) < 0.5).float()
        obs = torch.cat([ahead, torch.rand(1, M, 1, generator=g)], -1).unsqueeze(2)
        act = torch.randint(5, (1, M, 1), generator=g)
        hit = (ahead[..., 0] > 0) & (act[..., 0] == 3)
        mask = torch.ones(1, M, 1, dtype=torch.bool)
        z = np.zeros((1, M))
        batch = Rollout(obs=obs, actions=act, rewards=torch.zeros(1, M, 1), mask=mask,
                        data_collected=z, success=z,
                        cause=np.where(hit.numpy(), COLLISION, GOAL),
                        episode_return=z, length=np.ones((1, M)))
        loss, _ = reinforce_loss(p, batch, LossConfig(collision_coef=1.0))
        opt.zero_grad()
        loss.sum().backward()
        opt.step()
    test = torch.tensor([[[1.0, 0.3], [0.0, 0.3], [1.0, 0.8], [0.0, 0.8]]])
    with torch.no_grad():
        prob = torch.sigmoid(collision_logits(p, test))[0]
        greedy = Actor({n: v.detach() for n, v in p.items()}, None, greedy=True)(test)[0]
    assert (prob[[0, 2], 3] > 0.9).all() and (prob[[1, 3], 3] < 0.1).all()
    assert (prob[:, [0, 1, 2, 4]] < 0.1).all()
    assert greedy.tolist()[1] == 3 and greedy.tolist()[3] == 3
    assert greedy.tolist()[0] != 3 and greedy.tolist()[2] != 3
    assert torch.equal(p["cbeta"].detach(), torch.full((1, 1, 1), 5.0))
