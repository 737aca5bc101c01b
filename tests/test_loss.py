"""The eq. (6) loss against hand computations on a tiny batch: the paper's discount γ^i from the
episode start, the reward-to-go variant, the baseline, the entropy bonus, per-task stacking."""

import math

import numpy as np
import pytest
import torch

from agents.loss import LossConfig, reinforce_loss, returns
from agents.policy import PolicySpec, init_params, logits, repeat_params, select
from agents.rollout import Rollout

torch.set_num_threads(1)

SPEC = PolicySpec(obs_dim=2, n_actions=3, hidden=(4, 3))
# two episodes of one task: rewards 1, 2, 3 (H = 3) and 4, 5 (H = 2, then padding)
REWARDS = [[1.0, 2.0, 3.0], [4.0, 5.0, 0.0]]
MASK = [[True, True, True], [True, True, False]]
ACTIONS = [[0, 2, 1], [1, 1, 0]]


def tiny_batch(k: int = 1) -> Rollout:
    g = torch.Generator().manual_seed(3)
    obs = torch.randn(k, 2, 3, 2, generator=g)
    z = np.zeros((k, 2))
    return Rollout(obs=obs, actions=torch.tensor([ACTIONS] * k),
                   rewards=torch.tensor([REWARDS] * k), mask=torch.tensor([MASK] * k),
                   data_collected=z, success=z.astype(bool), cause=z.astype(np.int8),
                   episode_return=z, length=np.array([[3, 2]] * k))


def log_probs_by_hand(params, obs, actions):
    """log π(a|s) with an explicit numpy forward pass of the 2-hidden-layer ReLU net."""
    p = {n: v[0].double().numpy() for n, v in params.items()}
    x = obs.double().numpy()
    h = np.maximum(x @ p["w1"] + p["b1"][0], 0)
    h = np.maximum(h @ p["w2"] + p["b2"][0], 0)
    z = h @ p["w3"] + p["b3"][0]
    logp = z - np.log(np.exp(z).sum(-1, keepdims=True))
    return np.take_along_axis(logp, np.asarray(actions)[..., None], -1)[..., 0]


def loss_by_hand(weights, logp, lengths=(3, 2)):
    """−(1/H)·Σ_t w_t log π_t per episode, averaged over the two episodes."""
    per_ep = [-sum(w * lp for w, lp in zip(weights[e][:h], logp[e][:h])) / h
              for e, h in enumerate(lengths)]
    return sum(per_ep) / len(per_ep)


PAPER = [[0.5 * 1 + 0.25 * 2 + 0.125 * 3, 0.25 * 2 + 0.125 * 3, 0.125 * 3],  # Σ_{i≥t} γ^i r_i
         [0.5 * 4 + 0.25 * 5, 0.25 * 5, 0.0]]
TO_GO = [[1 + 0.5 * 2 + 0.25 * 3, 2 + 0.5 * 3, 3.0], [4 + 0.5 * 5, 5.0, 0.0]]  # Σ γ^(i−t) r_i


@pytest.mark.parametrize("to_go, weights", [(False, PAPER), (True, TO_GO)])
def test_returns_by_hand(to_go, weights):
    g = returns(torch.tensor(REWARDS), torch.tensor(MASK, dtype=torch.float32), 0.5, to_go)
    np.testing.assert_allclose(g.numpy(), weights, rtol=1e-6)


@pytest.mark.parametrize("to_go, weights", [(False, PAPER), (True, TO_GO)])
def test_loss_by_hand(to_go, weights):
    params = init_params(SPEC, 1, seed=1)
    batch = tiny_batch()
    loss, info = reinforce_loss(params, batch, LossConfig(gamma=0.5, reward_to_go=to_go))
    logp = log_probs_by_hand(params, batch.obs[0], ACTIONS)
    assert loss.shape == (1,)
    assert loss.item() == pytest.approx(loss_by_hand(weights, logp), rel=1e-5)
    assert 0 < info["entropy"].item() <= math.log(3) + 1e-6


def test_baseline_by_hand():
    """The baseline subtracts, per slot, the mean weight of the episodes flying in that slot."""
    params = init_params(SPEC, 1, seed=2)
    batch = tiny_batch()
    loss, _ = reinforce_loss(params, batch, LossConfig(gamma=0.5, baseline=True))
    b = [(PAPER[0][0] + PAPER[1][0]) / 2, (PAPER[0][1] + PAPER[1][1]) / 2, PAPER[0][2]]
    adv = [[PAPER[e][t] - b[t] for t in range(3)] for e in range(2)]
    logp = log_probs_by_hand(params, batch.obs[0], ACTIONS)
    assert loss.item() == pytest.approx(loss_by_hand(adv, logp), rel=1e-5)


@pytest.mark.parametrize("baseline", [False, True])
def test_normalize_by_hand(baseline):
    """Standardised weights: (w − mean) / RMS over the task's flying slots (the baseline's
    per-slot mean replaces the global mean); scaling the rewards leaves the loss unchanged."""
    params = init_params(SPEC, 1, seed=3)
    batch = tiny_batch()
    cfg = LossConfig(gamma=0.5, baseline=baseline, normalize=True)
    loss, _ = reinforce_loss(params, batch, cfg)
    flying = [(e, t) for e in range(2) for t in range(3) if batch.mask[0, e, t]]
    if baseline:
        b = [(PAPER[0][0] + PAPER[1][0]) / 2, (PAPER[0][1] + PAPER[1][1]) / 2, PAPER[0][2]]
        adv = [[PAPER[e][t] - b[t] for t in range(3)] for e in range(2)]
    else:
        mean = sum(PAPER[e][t] for e, t in flying) / len(flying)
        adv = [[PAPER[e][t] - mean for t in range(3)] for e in range(2)]
    rms = math.sqrt(sum(adv[e][t] ** 2 for e, t in flying) / len(flying))
    adv = [[a / rms for a in row] for row in adv]
    logp = log_probs_by_hand(params, batch.obs[0], ACTIONS)
    assert loss.item() == pytest.approx(loss_by_hand(adv, logp), rel=1e-5)
    batch.rewards *= 37.0
    scaled, _ = reinforce_loss(params, batch, cfg)
    assert scaled.item() == pytest.approx(loss.item(), rel=1e-5)
    plain, _ = reinforce_loss(params, batch, LossConfig(gamma=0.5, baseline=baseline))
    assert plain.item() != pytest.approx(loss.item(), rel=1e-3)


def test_entropy_bonus_by_hand():
    """A zero network is uniform: entropy log A, and the bonus lowers the loss by coef·log A."""
    params = {n: torch.zeros_like(v) for n, v in init_params(SPEC, 1).items()}
    batch = tiny_batch()
    plain, info = reinforce_loss(params, batch, LossConfig(gamma=0.5))
    bonus, _ = reinforce_loss(params, batch, LossConfig(gamma=0.5, entropy_coef=0.1))
    assert info["entropy"].item() == pytest.approx(math.log(3), rel=1e-6)
    assert bonus.item() == pytest.approx(plain.item() - 0.1 * math.log(3), rel=1e-6)
    # uniform: log π = −log 3 in every slot, so the loss is log 3 · mean_e (1/H) Σ_t w_t
    assert plain.item() == pytest.approx(loss_by_hand(PAPER, [[-math.log(3)] * 3] * 2))


def test_stacked_tasks_are_independent():
    """Loss k depends on copy k alone: the summed loss gives copy k its own task's gradient."""
    params = init_params(SPEC, 2, seed=4)
    batch = tiny_batch(2)
    batch.rewards[1] *= -3  # a different task
    theta = {n: v.clone().requires_grad_(True) for n, v in params.items()}
    loss, _ = reinforce_loss(theta, batch)
    loss.sum().backward()
    for k in range(2):
        one = {n: v.clone().requires_grad_(True) for n, v in select(params, k).items()}
        lk, _ = reinforce_loss(one, Rollout(**{**vars(batch), "obs": batch.obs[k:k + 1],
                                               "actions": batch.actions[k:k + 1],
                                               "rewards": batch.rewards[k:k + 1],
                                               "mask": batch.mask[k:k + 1]}))
        assert lk.item() == pytest.approx(loss[k].item(), rel=1e-6)
        lk.sum().backward()
        for n in one:
            torch.testing.assert_close(theta[n].grad[k:k + 1], one[n].grad)


def test_shared_copy_broadcasts():
    params = init_params(SPEC, 1, seed=5)
    batch = tiny_batch(2)
    a, _ = reinforce_loss(params, batch)
    b, _ = reinforce_loss(repeat_params(params, 2), batch)
    torch.testing.assert_close(a, b)


def test_logits_match_hand_forward():
    params = init_params(SPEC, 1, seed=6)
    obs = tiny_batch().obs[0]
    lp = torch.log_softmax(logits(params, obs.reshape(1, -1, 2)), -1).reshape(2, 3, 3)
    lp = lp.gather(-1, torch.tensor(ACTIONS)[..., None])[..., 0]
    np.testing.assert_allclose(lp.numpy(), log_probs_by_hand(params, obs, ACTIONS), rtol=1e-5)


def test_bad_loss_config():
    with pytest.raises(ValueError, match="gamma"):
        LossConfig(gamma=1.5)
    with pytest.raises(ValueError, match="entropy_coef"):
        LossConfig(entropy_coef=-1)
