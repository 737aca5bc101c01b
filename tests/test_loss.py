"""The eq. (6) loss against hand computations on a tiny batch: the paper's discount γ^i from the
episode start, the reward-to-go variant, the baseline, the entropy bonus, per-task stacking."""

import math

import numpy as np
import pytest
import torch

from agents.loss import LossConfig, reinforce_loss, returns
from agents.policy import PolicySpec, init_params, logits, repeat_params, select
from agents.rollout import Rollout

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


def test_linear_value_fits_returns_that_are_linear_in_the_features():
    """Returns that are an exact linear function of (s, s², τ, …) are V itself: the weights of
    ``value_baseline="linear"`` are then 0 (up to the ridge term), and 0 stays on padding."""
    from agents.loss import linear_value
    batch = tiny_batch()
    mask = batch.mask.float()
    s = batch.obs[0]
    g = (2.0 * s[..., 0] - 0.5 * s[..., 1] ** 2 + 3.0).unsqueeze(0) * mask
    v = linear_value(batch.obs, g, mask)
    np.testing.assert_allclose(v.numpy(), g.numpy(), atol=1e-3)
    assert v[0, 1, 2].item() == 0.0


def test_linear_value_baseline_by_hand():
    """Weights = reward-to-go − V, V the least-squares fit on the batch (checked with numpy's
    lstsq on the same features; 5 flying slots, 8 features: the fit is exact, weights 0)."""
    from agents.loss import linear_value, weights
    batch = tiny_batch()
    cfg = LossConfig(gamma=0.5, reward_to_go=True, value_baseline="linear")
    w = weights(batch, cfg)
    mask = batch.mask.float()
    v = linear_value(batch.obs, torch.tensor([TO_GO]), mask)
    np.testing.assert_allclose(w.numpy(), (torch.tensor([TO_GO]) - v).numpy() * mask.numpy(),
                               atol=1e-6)
    np.testing.assert_allclose(w.numpy(), 0.0, atol=1e-3)  # 8 features ≥ 5 points: exact fit
    # with fewer features than points the residual is numpy's least-squares residual
    big = Rollout(**{**vars(batch), "obs": torch.zeros_like(batch.obs)})  # 4 features, 5 points
    tau = np.arange(3) / 3
    X = np.stack([tau, tau ** 2, tau ** 3, np.ones(3)], -1)  # s = s² = 0 drop out
    rows = [(e, t) for e in range(2) for t in range(3) if MASK[e][t]]
    A = np.array([X[t] for _, t in rows])
    y = np.array([TO_GO[e][t] for e, t in rows])
    beta = np.linalg.lstsq(A, y, rcond=None)[0]
    want = [[(TO_GO[e][t] - X[t] @ beta) if MASK[e][t] else 0.0 for t in range(3)]
            for e in range(2)]
    np.testing.assert_allclose(weights(big, cfg).numpy()[0], want, atol=1e-3)


def test_gae_by_hand():
    """λ = 0: the TD errors r_t + γV_{t+1} − V_t (V = 0 after the last flying slot); λ = 1:
    the reward-to-go minus V."""
    from agents.loss import gae
    r = torch.tensor(REWARDS)
    m = torch.tensor(MASK, dtype=torch.float32)
    v = torch.tensor([[1.0, 2.0, 4.0], [3.0, 0.5, 9.0]])  # 9 sits on padding: ignored
    td = [[1 + 0.5 * 2 - 1, 2 + 0.5 * 4 - 2, 3 - 4], [4 + 0.5 * 0.5 - 3, 5 - 0.5, 0.0]]
    np.testing.assert_allclose(gae(r, v, m, 0.5, 0.0).numpy(), td, rtol=1e-6)
    to_go_minus_v = [[TO_GO[e][t] - v[e, t].item() if MASK[e][t] else 0.0 for t in range(3)]
                     for e in range(2)]
    np.testing.assert_allclose(gae(r, v, m, 0.5, 1.0).numpy(), to_go_minus_v, rtol=1e-6)
    half = [[td[0][0] + 0.25 * td[0][1] + 0.0625 * td[0][2], td[0][1] + 0.25 * td[0][2],
             td[0][2]], [td[1][0] + 0.25 * td[1][1], td[1][1], 0.0]]
    np.testing.assert_allclose(gae(r, v, m, 0.5, 0.5).numpy(), half, rtol=1e-6)


def test_gae_weights_use_the_linear_value():
    from agents.loss import gae, linear_value, weights
    batch = tiny_batch()
    big = Rollout(**{**vars(batch), "obs": torch.zeros_like(batch.obs)})
    cfg = LossConfig(gamma=0.5, reward_to_go=True, value_baseline="linear", gae_lambda=0.5)
    m = batch.mask.float()
    v = linear_value(big.obs, torch.tensor([TO_GO]), m)
    np.testing.assert_allclose(weights(big, cfg).numpy(),
                               gae(big.rewards, v, m, 0.5, 0.5).numpy(), rtol=1e-6)


def test_default_weights_are_the_papers():
    """The new options default off: the weights are eq. (6)'s returns exactly."""
    from agents.loss import weights
    np.testing.assert_allclose(weights(tiny_batch(), LossConfig(gamma=0.5)).numpy()[0], PAPER,
                               rtol=1e-6)
    assert LossConfig().value_baseline == "none" and LossConfig().gae_lambda == 1.0


@pytest.mark.parametrize("kw, match", [
    ({"value_baseline": "linear"}, "needs reward_to_go"),
    ({"value_baseline": "linear", "reward_to_go": True, "baseline": True}, "baseline = false"),
    ({"gae_lambda": 0.9}, "gae_lambda = 0.9 needs a value estimate"),
    ({"value_baseline": "quadratic"}, "value_baseline must be one of"),
    ({"gae_lambda": 1.5}, "gae_lambda"),
])
def test_bad_value_options(kw, match):
    with pytest.raises(ValueError, match=match):
        LossConfig(**kw)


def test_flown_rows_by_hand():
    """Each task's flown slots (flat m·T + t) in order, padded to the largest count."""
    from agents.loss import flown_rows
    mask = torch.tensor([[[True, True, False], [True, False, False]],
                         [[True, True, True], [True, True, False]]])
    idx, valid = flown_rows(mask)
    assert idx.shape == (2, 5)
    assert idx[0, :3].tolist() == [0, 1, 3] and valid[0].tolist() == [True] * 3 + [False] * 2
    assert idx[1].tolist() == [0, 1, 2, 3, 4] and valid[1].all()


def test_padding_never_reaches_the_loss():
    """The loss runs the network on the flown slots only: NaN in the padding's
    observations and actions changes neither the loss nor its gradient, and tasks with
    different numbers of flown slots get each its own loss (as scored alone)."""
    g = torch.Generator().manual_seed(5)
    K, M, T = 3, 4, 6
    mask = torch.arange(T) < torch.randint(1, T + 1, (K, M), generator=g).unsqueeze(-1)
    obs = torch.randn(K, M, T, 2, generator=g)
    z = np.zeros((K, M))
    batch = Rollout(obs=obs, actions=torch.randint(0, 3, (K, M, T), generator=g),
                    rewards=torch.randn(K, M, T, generator=g) * mask, mask=mask,
                    data_collected=z, success=z.astype(bool), cause=z.astype(np.int8),
                    episode_return=z, length=mask.sum(-1).numpy())
    dirty = batch.subset()
    dirty.obs = torch.where(mask.unsqueeze(-1), obs, torch.full_like(obs, float("nan")))
    dirty.actions = torch.where(mask, batch.actions, torch.full_like(batch.actions, 2))
    cfg = LossConfig(gamma=0.9, reward_to_go=True, baseline=True, entropy_coef=0.5)
    params = init_params(SPEC, K, seed=4)
    out = []
    for b in (batch, dirty):
        p = {n: v.clone().requires_grad_(True) for n, v in params.items()}
        loss, info = reinforce_loss(p, b, cfg)
        loss.sum().backward()
        out.append((loss.detach(), info["entropy"], [v.grad for v in p.values()]))
    assert torch.equal(out[0][0], out[1][0]) and torch.equal(out[0][1], out[1][1])
    assert all(torch.equal(a, b) for a, b in zip(out[0][2], out[1][2]))
    for k in range(K):
        alone, _ = reinforce_loss(select(params, k), batch.subset(tasks=[k]), cfg)
        assert alone.item() == pytest.approx(out[0][0][k].item(), rel=1e-6)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("gamma", [0.0, 0.5, 0.99, 1.0])
def test_reward_to_go_matches_the_torch_loop(dtype, gamma):
    """The numpy reward-to-go is the torch loop it replaced, bit for bit."""
    g = torch.Generator().manual_seed(7)
    r = torch.randn(4, 5, 9, generator=g, dtype=dtype) * 50
    mask = (torch.rand(4, 5, 9, generator=g) < 0.7).to(dtype)
    x = r * mask
    ref, acc = torch.zeros_like(x), torch.zeros_like(x[..., 0])
    for t in range(x.shape[-1] - 1, -1, -1):
        acc = x[..., t] + gamma * acc
        ref[..., t] = acc
    got = returns(r, mask, gamma, reward_to_go=True)
    assert got.dtype == dtype and torch.equal(got, ref * mask)


def test_an_empty_batch_is_refused_by_shape():
    """No episodes (e.g. the intruders' experience of a world without intruders) or no slots:
    a clear error naming the shape, not NaN losses."""
    batch = tiny_batch(2)
    empty = batch.subset(rows=slice(0, 0))
    with pytest.raises(ValueError, match=r"got a batch of observations \(2, 0, 3, 2\)"):
        reinforce_loss(init_params(SPEC, 2, seed=1), empty)
