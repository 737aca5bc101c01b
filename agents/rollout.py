"""Rollout: K tasks × E episodes at once on the batched core, one policy per agent.

Row ``b = k·E + e`` of the core plays episode e of task k.  Every collector acts from its own
observation with the policy copy of its task (``params`` stacked on the task axis, see
``agents.policy``); collectors of one row share that copy (parameter sharing, decentralised
execution).  Intruders play their own policies on their own observations: the paper's random
walk by default (drawn inside the core), or any ``Policy`` (e.g. one loaded from a checkpoint).

The result is padded tensors ``[K, M, T, ...]`` with ``M = E·C`` (episode-major, collector-minor)
and a ``mask`` of the slots in which the collector was flying, plus per-episode metrics.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import torch

from uavswarm.config import ConfigError, WorldConfig
from uavswarm.core import CAUSES, Core
from uavswarm.tasks import Task

from .policy import Params, logits, n_copies
from .protocol import Policy


@dataclass
class Rollout:
    """Experience of K tasks × M collector-episodes, padded to the longest episode (T steps).

    Attributes:
        obs: [K, M, T, D] float32 observations s_t.
        actions: [K, M, T] int64 actions a_t.
        rewards: [K, M, T] float32 rewards r_t (0 on padding).
        mask: [K, M, T] bool, True where the collector was flying in slot t.
        data_collected, success, cause, episode_return, length: [K, M] numpy per-episode
            metrics (``cause`` indexes ``uavswarm.CAUSES``).
    """

    obs: torch.Tensor
    actions: torch.Tensor
    rewards: torch.Tensor
    mask: torch.Tensor
    data_collected: np.ndarray
    success: np.ndarray
    cause: np.ndarray
    episode_return: np.ndarray
    length: np.ndarray

    @property
    def k(self) -> int:
        return int(self.obs.shape[0])

    def cause_counts(self) -> dict[str, int]:
        """How many episodes ended in each way (all tasks together)."""
        return {name: int((self.cause == i).sum()) for i, name in enumerate(CAUSES) if i}

    def summary(self) -> dict[str, float]:
        """Means over every episode: reward, data collected, success rate, length, causes."""
        out = {"reward": float(self.episode_return.mean()),
               "data_collected": float(self.data_collected.mean()),
               "success_rate": float(self.success.mean()),
               "length": float(self.length.mean())}
        n = self.cause.size
        out.update({f"cause_{c}": v / n for c, v in self.cause_counts().items()})
        return out


IntruderPolicies = Policy | Mapping[int, Policy] | None


def rollout(cfg: WorldConfig, tasks: Sequence[Task], params: Params, episodes: int,
            seed: int | np.random.Generator, *, greedy: bool = False,
            intruders: IntruderPolicies = None) -> Rollout:
    """Play ``episodes`` episodes of each task with policy copy k on task k.

    Args:
        cfg: the world.
        tasks: K tasks; ``params`` must hold K copies (or one, shared by all tasks).
        params: stacked policy parameters (``agents.policy``); not modified.
        episodes: E, episodes per task.
        seed: seeds everything random here (intruder starts and walks, action sampling).
        greedy: take the most probable action (evaluation, §III.E) instead of sampling.
        intruders: ``None`` for the paper's random walk, one ``Policy`` for every intruder,
            or ``{intruder index: Policy}`` (missing indices walk randomly).
    """
    tasks = list(tasks)
    K = len(tasks)
    if K == 0:
        raise ConfigError("rollout needs at least one task")
    if isinstance(episodes, bool) or not isinstance(episodes, (int, np.integer)) \
            or episodes < 1:
        raise ConfigError(f"episodes must be a positive integer, got {episodes!r}")
    kp = n_copies(params)
    if kp not in (1, K):
        raise ConfigError(f"params hold {kp} copies for {K} tasks")
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    gen = torch.Generator().manual_seed(int(rng.integers(2 ** 62)))
    E, C, N = int(episodes), cfg.collectors, cfg.intruders
    B, M = K * E, E * C
    core = Core(cfg, B)
    res = core.reset([t for t in tasks for _ in range(E)], seed=int(rng.integers(2 ** 62)))
    p = {n: v.detach() for n, v in params.items()}
    if kp == 1 and K > 1:
        p = {n: v.expand(K, *v.shape[1:]) for n, v in p.items()}
    groups = _intruder_groups(intruders, N)
    obs_l, act_l, rew_l, mask_l = [], [], [], []
    with torch.no_grad():
        for _ in range(cfg.horizon):
            o = torch.from_numpy(np.ascontiguousarray(res.collector_obs)).view(K, M, -1)
            lg = logits(p, o)
            if greedy:
                a = lg.argmax(-1)
            else:  # Gumbel-max: one draw per (task, episode, collector) from softmax(logits)
                u = torch.rand(lg.shape, generator=gen).clamp_(1e-12, 1.0)
                a = (lg - torch.log(-torch.log(u))).argmax(-1)
            ia = _intruder_actions(groups, res.intruder_obs, rng, cfg, B, N)
            res = core.step(a.view(B, C).numpy(), ia)
            obs_l.append(o)
            act_l.append(a)
            rew_l.append(torch.from_numpy(res.collector_reward.astype(np.float32)).view(K, M))
            mask_l.append(torch.from_numpy(res.active).view(K, M))
            if res.done.all():
                break
    mask = torch.stack(mask_l, -1)
    return Rollout(obs=torch.stack(obs_l, 2), actions=torch.stack(act_l, -1),
                   rewards=torch.stack(rew_l, -1), mask=mask,
                   data_collected=core.data_collected.reshape(K, M),
                   success=core.success.reshape(K, M), cause=core.cause.reshape(K, M),
                   episode_return=core.episode_return.reshape(K, M),
                   length=mask.sum(-1).numpy())


def _intruder_groups(intruders: IntruderPolicies, n: int) -> list[tuple[Policy, list[int]]]:
    """Group intruder indices by policy object, so one policy plays all of its intruders in
    one batched call."""
    if intruders is None or n == 0:
        return []
    if isinstance(intruders, Mapping):
        bad = [i for i in intruders if not (isinstance(i, (int, np.integer)) and 0 <= i < n)]
        if bad:
            raise ConfigError(f"intruder indices {bad} out of range [0, {n})")
        groups: dict[int, tuple[Policy, list[int]]] = {}
        for i, pol in intruders.items():
            groups.setdefault(id(pol), (pol, []))[1].append(int(i))
        return list(groups.values())
    return [(intruders, list(range(n)))]


def _intruder_actions(groups, obs: np.ndarray, rng: np.random.Generator, cfg: WorldConfig,
                      B: int, N: int):
    if not groups:
        return None
    ia = rng.integers(0, cfg.intruder_headings, size=(B, N))  # random walk where unassigned
    for pol, idx in groups:
        o = np.ascontiguousarray(obs[:, idx]).reshape(B * len(idx), -1)
        ia[:, idx] = np.asarray(pol.act(o, rng)).reshape(B, len(idx))
    return ia
