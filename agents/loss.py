"""The REINFORCE loss of eq. (6), per task, for stacked policy copies.

    L(θ) = −(1/H) Σ_{t=1..H} (Σ_{i=t..H} γ^i r_i) · log π_θ(a_t | s_t)            (6)

averaged over the E episodes of each task (H is each episode's own length).
Decisions (docs/model.md §5): the discount runs γ^i *from the episode start* (i = 1 for the
first slot, as the paper writes it) by default; ``reward_to_go=True`` gives the usual
Σ_{i≥t} γ^(i−t) r_i.  An optional
baseline (off by default) subtracts, per task and slot, the mean return of the task's episodes
still flying in that slot.  An optional standardisation (``normalize``, off by default) then
divides each task's weights by their standard deviation over its flying slots (after
subtracting their mean when there is no baseline), the usual "advantage normalisation": the
gradient's scale no longer follows the returns' (O(100) here), so an entropy weight or an SGD
step means the same thing early and late in training.  An optional entropy bonus
(``entropy_coef``, off by default) subtracts ``entropy_coef ×`` the mean policy entropy over
the flying slots: a counter to REINFORCE's early collapse into a deterministic policy (see
``agents.learners``).  A state-dependent baseline (``value_baseline="linear"``, off by
default, with ``reward_to_go``) subtracts V(s_t) fitted per task on the batch by ridge
regression on (s, s², t/T, (t/T)², (t/T)³, 1) (:func:`linear_value`), and ``gae_lambda`` < 1
weights each slot by the generalised advantage on that V (:func:`gae`, Schulman et al. 2016):
the credit of a collision then falls on the slots just before it rather than on the whole
episode.  ``value_baseline="critic"`` subtracts instead the V that a centralised critic fed by
the global state gave every slot (``Rollout.values``: the collectors' ``agents.critic``, the
intruders' in ``agents.learners.adversary``; training only; :func:`critic_values`).
With a collision head in ``params`` (``agents.policy``) the head's supervised term
:func:`collision_loss` is added to each task's loss (``collision_coef``).
The options are ``agents.config.LossConfig`` (re-exported here).

Returns one loss per task, ``[K]``: summing them and calling ``backward`` gives each stacked
copy θ_k exactly its own task's gradient.
"""

from __future__ import annotations

import numpy as np
import torch

from uavswarm.config import ConfigError
from uavswarm.core import COLLISION, LOST

from . import _kernels
from .config import LossConfig
from .policy import Params, collision_logits, logits
from .rollout import Rollout

PAPER_LOSS = LossConfig()
"""Eq. (6) as the paper writes it: γ = 0.9 from the episode start, no baseline, no entropy."""


def returns(rewards: torch.Tensor, mask: torch.Tensor, gamma: float,
            reward_to_go: bool = False) -> torch.Tensor:
    """``[..., T]`` rewards → the weight of each log-probability in eq. (6), ``[..., T]``."""
    r = rewards * mask
    T = r.shape[-1]
    if reward_to_go:  # Σ_{i≥t} γ^(i−t) r_i backwards over the slots, compiled: one pass
        # instead of a torch or numpy step per slot, the same operations in the same dtype
        rn = r.detach().numpy()
        g = np.empty_like(rn)
        if rn.size:
            rows = rn.reshape(-1, T)
            _kernels.reward_to_go(rows, rn.dtype.type(gamma),  # γ rounded as torch rounds it
                                  np.zeros(len(rows), rn.dtype), g.reshape(-1, T))
        return torch.from_numpy(g) * mask
    disc = gamma ** torch.arange(1, T + 1, dtype=r.dtype)  # γ^i, i = 1..H
    return torch.flip(torch.cumsum(torch.flip(r * disc, [-1]), -1), [-1]) * mask


def linear_value(obs: torch.Tensor, g: torch.Tensor, mask: torch.Tensor,
                 reg: float = 1e-5) -> torch.Tensor:
    """V(s_t) ``[K, M, T]``: per task, the ridge regression of the returns ``g`` ``[K, M, T]``
    on the features (s, s², τ, τ², τ³, 1) of every flying slot (τ = t/T, s = ``obs``
    ``[K, M, T, D]``), fitted on the batch itself (the linear feature baseline of Duan et al.
    2016, as MAML's and ProMP's code use it); 0 on padding.  Solved in float64 with ``reg``
    times the features' mean square added to the diagonal (numerically safe when a feature
    is constant, e.g. an empty sensing slot)."""
    K, M, T, _ = obs.shape
    x = obs.detach().double()
    tau = (torch.arange(T, dtype=x.dtype) / T).view(1, 1, T, 1).expand(K, M, T, 1)
    feats = torch.cat([x, x ** 2, tau, tau ** 2, tau ** 3, torch.ones_like(tau)], -1)
    w = mask.double().unsqueeze(-1)
    X = (feats * w).reshape(K, M * T, -1)
    y = (g.detach().double() * mask).reshape(K, M * T, 1)
    A = X.transpose(1, 2) @ X
    scale = A.diagonal(dim1=1, dim2=2).mean(-1).clamp(min=1e-12)
    A = A + reg * scale.view(K, 1, 1) * torch.eye(A.shape[-1], dtype=A.dtype)
    beta = torch.linalg.solve(A, X.transpose(1, 2) @ y)
    return ((feats @ beta.unsqueeze(1)).squeeze(-1) * mask).to(g.dtype)


def gae(rewards: torch.Tensor, values: torch.Tensor, mask: torch.Tensor, gamma: float,
        lam: float) -> torch.Tensor:
    """Generalised advantages ``[..., T]``: A_t = Σ_l (γλ)^l δ_{t+l} over the episode's flying
    slots, δ_t = r_t + γ·V_{t+1} − V_t with V = 0 after the last flying slot (every ending of
    this world is a termination)."""
    r, v = rewards * mask, values * mask
    nxt = torch.cat([v[..., 1:], torch.zeros_like(v[..., :1])], -1) * torch.cat(
        [mask[..., 1:], torch.zeros_like(mask[..., :1])], -1)
    delta = (r + gamma * nxt - v) * mask
    adv = torch.zeros_like(delta)
    acc = torch.zeros_like(delta[..., 0])
    for t in range(delta.shape[-1] - 1, -1, -1):
        acc = delta[..., t] + gamma * lam * acc * mask[..., t]
        adv[..., t] = acc
    return adv * mask


def critic_values(batch: Rollout) -> torch.Tensor:
    """The centralised critic's V ``[K, M, T]`` that a training learner put on ``batch``
    (``value_baseline = "critic"``: ``Rollout.values``), detached and 0 on padding; a
    ``ConfigError`` when there are none (only training has a critic, adaptation and evaluation
    are decentralised) or when their shape is not the batch's slots'."""
    if batch.values is None:
        raise ConfigError("value_baseline = 'critic' needs a centralised critic's values "
                          "(Rollout.values), and "
                          "only a training learner has a critic: adaptation and evaluation "
                          "read their own rows only (adapt with value_baseline 'none' or "
                          "'linear')")
    if tuple(batch.values.shape) != tuple(batch.mask.shape):
        raise ConfigError(f"Rollout.values has shape {tuple(batch.values.shape)}, the batch's "
                          f"slots {tuple(batch.mask.shape)}")
    return batch.values.detach().to(batch.rewards.dtype) * batch.mask


def weights(batch: Rollout, cfg: LossConfig) -> torch.Tensor:
    """The detached weight of each log-probability, ``[K, M, T]``: eq. (6)'s returns, less the
    chosen baseline (per-slot mean or linear V, or GAE on V), standardised if asked."""
    mask = batch.mask.to(batch.rewards.dtype)
    g = returns(batch.rewards, mask, cfg.gamma, cfg.reward_to_go).detach()
    if cfg.value_baseline != "none":
        v = linear_value(batch.obs, g, mask) if cfg.value_baseline == "linear" \
            else critic_values(batch)
        g = (g - v) * mask if cfg.gae_lambda == 1 else gae(batch.rewards, v, mask, cfg.gamma,
                                                            cfg.gae_lambda)
    if cfg.baseline:
        n = mask.sum(1, keepdim=True).clamp(min=1)
        g = (g - (g * mask).sum(1, keepdim=True) / n) * mask
    if cfg.normalize:
        n = mask.sum((1, 2), keepdim=True).clamp(min=1)
        if not (cfg.baseline or cfg.value_baseline != "none"):
            g = (g - (g * mask).sum((1, 2), keepdim=True) / n) * mask
        sd = ((g ** 2 * mask).sum((1, 2), keepdim=True) / n).sqrt()
        g = g / (sd + 1e-8)
    return g


def flown_rows(mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Where each task's flown slots are: ``mask [K, M, T]`` → ``(idx [K, N], valid [K, N])``,
    the flat indices m·T + t of task k's flown slots in order, padded with 0 to N, the largest
    count of any task (``valid`` False on the padding).

    A batch is padded to its longest episode (a trained collector's: about 47 slots against a
    mean of 15), so the loss gathers these rows instead of running the network over the
    padding (about two thirds of the rows, see benchmarks/README.md)."""
    K = mask.shape[0]
    flat = mask.reshape(K, -1)
    n = flat.sum(-1)
    N = max(int(n.max()), 1) if n.numel() else 1
    idx = torch.empty(K, N, dtype=torch.int64)  # a stable sort's order, one compiled pass
    _kernels.flown_index(np.ascontiguousarray(flat.numpy()), idx.numpy())
    return idx, torch.arange(N) < n.unsqueeze(-1)


def flown_batch(batch: Rollout) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """``(idx, valid [K, N], obs [K, N, D], actions [K, N])``: :func:`flown_rows` and the
    observations and actions of those rows, gathered once for every term of the loss."""
    K, M, T, D = batch.obs.shape
    idx, valid = flown_rows(batch.mask)
    src = batch.obs.detach().reshape(K, M * T, D)
    obs = torch.empty(K, idx.shape[1], D, dtype=src.dtype)
    _kernels.gather_rows(src.numpy(), idx.numpy(), obs.numpy())  # torch's gather: copies
    return idx, valid, obs, batch.actions.reshape(K, M * T).gather(1, idx)


def reinforce_loss(params: Params, batch: Rollout, cfg: LossConfig = PAPER_LOSS
                   ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """Eq. (6) for every task: ``(loss [K], {"entropy": [K]})``.

    ``params`` holds K copies (copy k is scored on task k's experience) or one copy shared by
    every task.  The network runs on the flown slots only (:func:`flown_rows`); each slot's
    term is its weight ÷ its episode's H, summed over the task's slots and divided by M (the
    mean over episodes of eq. (6)'s per-episode means).
    """
    K, M, T, D = batch.obs.shape
    if not (K and M and T):
        raise ValueError(f"reinforce_loss needs tasks, episodes and slots, got a batch of "
                         f"observations {tuple(batch.obs.shape)} [K, M, T, D]")
    mask = batch.mask.to(batch.rewards.dtype)
    rows = flown_batch(batch)
    idx, valid, obs, act = rows
    h = mask.sum(-1, keepdim=True).clamp(min=1)  # H of each episode
    w = (weights(batch, cfg) / h).reshape(K, M * T).gather(1, idx) * valid
    p = params
    if p["w1"].shape[0] == 1 and K > 1:
        p = {k: v.expand(K, *v.shape[1:]) for k, v in p.items()}
    logp_all = torch.log_softmax(logits(p, obs), -1)
    logp = logp_all.gather(-1, act.unsqueeze(-1))
    loss = -(w * logp.squeeze(-1)).sum(-1) / M
    ent = -(logp_all.exp() * logp_all).sum(-1)
    entropy = (ent * valid).sum(-1) / valid.sum(-1).clamp(min=1)
    if cfg.entropy_coef:
        loss = loss - cfg.entropy_coef * entropy
    if "c1" in p:  # the collision head's supervised term (its only gradient)
        loss = loss + collision_loss(p, batch, cfg.collision_coef, cfg.collision_slots,
                                     rows, cfg.collision_label)
    return loss, {"entropy": entropy.detach()}


def collision_labels(batch: Rollout, label: str = "collision") -> torch.Tensor:
    """``[K, M, T]`` float targets of the collision head: 1 in the last flown slot of each
    episode that ended with cause 'collision' (its action's move met a UAV), or, with
    ``label = "collision_or_lost"``, with cause 'collision' or 'lost' (its move left the
    area), 0 elsewhere."""
    mask = batch.mask
    last = (mask.sum(-1) - 1).clamp(min=0)  # the last flown slot of each episode
    ends = batch.cause == COLLISION
    if label == "collision_or_lost":
        ends = ends | (batch.cause == LOST)
    elif label != "collision":
        raise ValueError(f"collision label must be 'collision' or 'collision_or_lost', "
                         f"got {label!r}")
    hit = torch.as_tensor(ends) & mask.any(-1)
    y = torch.zeros(mask.shape, dtype=torch.float32)
    y.scatter_(-1, last.unsqueeze(-1), hit.unsqueeze(-1).to(y.dtype))
    return y


def collision_loss(params: Params, batch: Rollout, coef: float, slots: str = "flown",
                   rows: tuple[torch.Tensor, ...] | None = None,
                   label: str = "collision") -> torch.Tensor:
    """The collision head's term ``[K]``: ``coef ×`` the mean over task k's flown slots of
    BCE(c_{a_t}(o_t), y_t), the taken action's collision logit against
    :func:`collision_labels` (``label``: what ends the episode there).  ``slots``: 'flown',
    every flown slot (the head also learns that an empty sky is safe), or 'encounter', only
    the flown slots whose observation showed another UAV (``batch.sensed``).  The term
    reaches only the head's parameters (the action logits read the head detached, the head
    reads the observations), and β (``cbeta``) is in it with weight 0: an exactly zero
    gradient, so that a gradient over every parameter exists and no optimiser moves β.
    With ``coef`` 0 the term is 0 and so are the head's gradients: adaptation with eq. (6) as
    written leaves the head fixed.
    ``rows``: :func:`flown_batch` of ``batch`` when the caller has it (the head runs on the
    flown slots only, as the policy)."""
    K, M, T, _ = batch.obs.shape
    idx, valid, obs, act = flown_batch(batch) if rows is None else rows
    ca = collision_logits(params, obs).gather(-1, act.unsqueeze(-1)).squeeze(-1)
    y = collision_labels(batch, label).reshape(K, M * T).gather(1, idx)
    bce = torch.nn.functional.binary_cross_entropy_with_logits(ca, y, reduction="none")
    if slots == "encounter":
        if batch.sensed is None:
            raise ValueError("collision_slots = 'encounter' needs a batch with its encounter "
                             "slots (Rollout.sensed)")
        valid = valid & batch.sensed.reshape(K, M * T).gather(1, idx)
    per_task = (bce * valid).sum(-1) / valid.sum(-1).clamp(min=1)
    return coef * per_task + 0.0 * params["cbeta"].sum((1, 2))
