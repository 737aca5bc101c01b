"""Rollout: K tasks × E episodes at once on the batched core, one policy per agent.

Row ``b = k·E + e`` of the core plays episode e of task k.  Every collector acts from its own
observation with the policy copy of its task (``params`` stacked on the task axis, see
``agents.policy``); collectors of one row share that copy (parameter sharing, decentralised
execution).  Intruders play their own policies on their own observations: the paper's random
walk by default, any ``Policy`` object (e.g. one loaded from a checkpoint), or learned stacked
parameters (``intruder_params``, sampled like the collector's, for multi-agent learning).

The result is padded tensors ``[K, M, T, ...]`` with ``M = E·C`` (episode-major, collector-minor)
and a ``mask`` of the slots in which the collector was flying, plus per-episode metrics.  With
``record_intruders=True`` the intruders' experience comes back too, as a second ``Rollout``
``[K, E·N, T, ...]`` (episode-major, intruder-minor): an intruder is active in a slot while its
row is not done, its reward is the core's intruder reward (``cfg.intruder_reward``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import torch

from uavswarm.config import ConfigError, WorldConfig
from uavswarm.core import CAUSES, Core, intruder_obs_dim
from uavswarm.tasks import Task

from .policy import Params, logits, n_copies
from .protocol import Policy


@dataclass
class Rollout:
    """Experience of K tasks × M agent-episodes, padded to the longest episode (T steps).

    Attributes:
        obs: [K, M, T, D] float32 observations s_t.
        actions: [K, M, T] int64 actions a_t.
        rewards: [K, M, T] float32 rewards r_t (0 on padding).
        mask: [K, M, T] bool, True where the agent was flying in slot t.
        data_collected, success, cause, episode_return, length: [K, M] numpy per-episode
            metrics (``cause`` indexes ``uavswarm.CAUSES``; for intruders data, success and
            cause are 0: an intruder's episode ends when its row does).
        intruders: the intruders' experience ``[K, E·N, T, ...]`` when recorded, else None.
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
    intruders: Rollout | None = None

    def cause_counts(self) -> dict[str, int]:
        """How many episodes ended in each way (all tasks together)."""
        return {name: int((self.cause == i).sum()) for i, name in enumerate(CAUSES) if i}

    def summary(self) -> dict[str, float]:
        """Means over every episode: reward, data collected, success rate, length, and the
        fraction of episodes ending in each way (``cause_goal``, ``cause_collision``, ...)."""
        n = self.cause.size
        if n == 0:  # e.g. the intruders of a world without intruders
            return {k: float("nan") for k in ("reward", "data_collected", "success_rate",
                                               "length", *(f"cause_{c}" for c in CAUSES[1:]))}
        out = {"reward": float(self.episode_return.mean()),
               "data_collected": float(self.data_collected.mean()),
               "success_rate": float(self.success.mean()),
               "length": float(self.length.mean())}
        out.update({f"cause_{c}": v / n for c, v in self.cause_counts().items()})
        return out

    def subset(self, tasks=None, rows=None) -> Rollout:
        """The experience of some tasks (index/slice on K) and/or rows (on M), e.g.
        ``batch.intruders.subset(rows=slice(i, None, N))`` is intruder i's."""
        t = slice(None) if tasks is None else tasks
        r = slice(None) if rows is None else rows
        if isinstance(t, (int, np.integer)):
            t = slice(int(t), int(t) + 1)
        if isinstance(r, (int, np.integer)):
            r = slice(int(r), int(r) + 1)
        ten = {n: getattr(self, n)[t][:, r] for n in ("obs", "actions", "rewards", "mask")}
        arr = {n: getattr(self, n)[t][:, r] for n in ("data_collected", "success", "cause",
                                                     "episode_return", "length")}
        return Rollout(**ten, **arr, intruders=None)


IntruderPolicies = Policy | Mapping[int, Policy] | None
IntruderParams = Params | Mapping[int, Params] | None


def rollout(cfg: WorldConfig, tasks: Sequence[Task], params: Params, episodes: int,
            seed: int | np.random.Generator, *, greedy: bool = False,
            intruders: IntruderPolicies = None, intruder_params: IntruderParams = None,
            record_intruders: bool = False, core: Core | None = None) -> Rollout:
    """Play ``episodes`` episodes of each task with policy copy k on task k.

    Args:
        cfg: the world.
        tasks: K tasks; ``params`` must hold K copies (or one, shared by all tasks).
        params: stacked collector policy parameters (``agents.policy``); not modified.
        episodes: E, episodes per task.
        seed: seeds everything random here (intruder starts and walks, action sampling); a
            ``Generator`` is drawn from (so successive rollouts on one generator differ).
        greedy: every learned policy here takes its most probable action (evaluation, §III.E)
            instead of sampling.
        intruders: ``None`` for the paper's random walk, one ``Policy`` for every intruder,
            or ``{intruder index: Policy}`` (missing indices walk randomly).
        intruder_params: learned intruder policies as stacked parameters (1 or K copies, copy
            k plays on task k): one set shared by every intruder, or ``{index: params}``.
            Indices named here must not be named in ``intruders`` too.
        record_intruders: also return the intruders' experience as ``result.intruders``.
        core: a ``Core`` of this world with B = K·E rows to play on (reused across rollouts:
            saves building it and, for the same tasks, setting them); results are the same.
    """
    tasks = list(tasks)
    K = len(tasks)
    if K == 0:
        raise ConfigError("rollout needs at least one task")
    if isinstance(episodes, bool) or not isinstance(episodes, (int, np.integer)) \
            or episodes < 1:
        raise ConfigError(f"episodes must be a positive integer, got {episodes!r}")
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    gen = torch.Generator().manual_seed(int(rng.integers(2 ** 62)))
    E, C, N = int(episodes), cfg.collectors, cfg.intruders
    B, M = K * E, E * C
    p = _stacked(params, K, "params")
    groups = intruder_groups(intruders, N)
    learned = _learned_groups(intruder_params, N, K)
    taken = [i for _, idx in groups for i in idx]
    clash = sorted({i for _, idx in learned for i in idx} & set(taken))
    if clash:
        raise ConfigError(f"intruders {clash} are given both a Policy and learned params")
    own_actions = bool(groups or learned or record_intruders) and N > 0
    row_tasks = [t for t in tasks for _ in range(E)]
    if core is None or core.B != B or (core.cfg is not cfg and core.cfg != cfg):
        core = Core(cfg, B)
    same = len(core.tasks) == B and all(a is b for a, b in zip(core.tasks, row_tasks))
    res = core.reset(None if same else row_tasks, seed=int(rng.integers(2 ** 62)))

    def sample(lg: torch.Tensor) -> torch.Tensor:
        if greedy:
            return lg.argmax(-1)
        # Gumbel-max: one independent draw per row from softmax(logits)
        u = torch.rand(lg.shape, generator=gen).clamp_(1e-12, 1.0)
        return (lg - torch.log(-torch.log(u))).argmax(-1)

    steps: list[tuple] = []
    isteps: list[tuple] = []
    row_done = np.zeros(B, bool)
    with torch.no_grad():
        for _ in range(cfg.horizon):
            o = torch.from_numpy(np.ascontiguousarray(res.collector_obs)).view(K, M, -1)
            a = sample(logits(p, o))
            ia = intruder_actions(groups, res.intruder_obs, rng, cfg, B, N, learned=learned,
                                   sample=sample, always=own_actions)
            if record_intruders and N:
                io_all = torch.from_numpy(np.ascontiguousarray(res.intruder_obs)).view(
                    K, E * N, -1)
            res = core.step(a.view(B, C).numpy(), ia)
            steps.append((o, a, torch.from_numpy(res.collector_reward.astype(np.float32)),
                          torch.from_numpy(res.active)))
            if record_intruders and N:
                act = np.broadcast_to(~row_done[:, None], (B, N))
                isteps.append((io_all, torch.from_numpy(ia).view(K, E * N),
                               torch.from_numpy(res.intruder_reward.astype(np.float32)),
                               torch.from_numpy(np.ascontiguousarray(act))))
            row_done = res.done
            if row_done.all():
                break
    obs, act, rew, mask = (torch.stack(x, 2) for x in zip(*steps))
    mask = mask.view(K, M, -1)
    out = Rollout(obs=obs, actions=act, rewards=rew.view(K, M, -1), mask=mask,
                  data_collected=core.data_collected.reshape(K, M),
                  success=core.success.reshape(K, M), cause=core.cause.reshape(K, M),
                  episode_return=core.episode_return.reshape(K, M),
                  length=mask.sum(-1).numpy())
    if record_intruders:
        out.intruders = _intruder_rollout(isteps, K, E, N, cfg, out.obs.shape[2])
    return out


def _intruder_rollout(isteps, K, E, N, cfg, T) -> Rollout:
    if not isteps:  # no intruders in this world
        D = intruder_obs_dim(cfg)
        z = np.zeros((K, 0))
        return Rollout(torch.zeros(K, 0, T, D), torch.zeros(K, 0, T, dtype=torch.int64),
                       torch.zeros(K, 0, T), torch.zeros(K, 0, T, dtype=torch.bool),
                       z, z.astype(bool), z.astype(np.int8), z, z.astype(np.int64))
    obs, act, rew, mask = (torch.stack(x, 2) for x in zip(*isteps))
    rew, mask = rew.view(K, E * N, -1), mask.view(K, E * N, -1)
    ret = (rew.double() * mask).sum(-1).numpy()
    z = np.zeros((K, E * N))
    return Rollout(obs=obs, actions=act, rewards=rew * mask, mask=mask, data_collected=z,
                   success=z.astype(bool), cause=z.astype(np.int8), episode_return=ret,
                   length=mask.sum(-1).numpy())


def _stacked(params: Params, K: int, what: str) -> Params:
    kp = n_copies(params)
    if kp not in (1, K):
        raise ConfigError(f"{what} hold {kp} copies for {K} tasks")
    p = {n: v.detach() for n, v in params.items()}
    if kp == 1 and K > 1:
        p = {n: v.expand(K, *v.shape[1:]) for n, v in p.items()}
    return p


def _check_indices(idx, n: int) -> None:
    bad = [i for i in idx if not (isinstance(i, (int, np.integer)) and 0 <= i < n)]
    if bad:
        raise ConfigError(f"intruder indices {bad} out of range [0, {n})")


def intruder_groups(intruders: IntruderPolicies, n: int) -> list[tuple[Policy, list[int]]]:
    """Group intruder indices by policy object, so one policy plays all of its intruders in
    one batched call."""
    if intruders is None or n == 0:
        return []
    if isinstance(intruders, Mapping):
        _check_indices(list(intruders), n)
        groups: dict[int, tuple[Policy, list[int]]] = {}
        for i, pol in intruders.items():
            groups.setdefault(id(pol), (pol, []))[1].append(int(i))
        return list(groups.values())
    return [(intruders, list(range(n)))]


def intruder_actions(groups, obs: np.ndarray, rng: np.random.Generator, cfg: WorldConfig,
                      B: int, N: int, *, learned=(), sample=None, always: bool = False):
    """[B, N] intruder actions: the random walk (from ``rng``) where no policy is assigned,
    ``Policy`` groups, then learned groups (``sample(logits)``); ``None`` (the core plays the
    random walk itself) when nothing is assigned and ``always`` is False."""
    if not (groups or learned or always) or N == 0:
        return None
    ia = rng.integers(0, cfg.intruder_headings, size=(B, N))
    for pol, idx in groups:
        o = np.ascontiguousarray(obs[:, idx]).reshape(B * len(idx), -1)
        ia[:, idx] = np.asarray(pol.act(o, rng)).reshape(B, len(idx))
    for params, idx in learned:
        K = params["w1"].shape[0]
        o = torch.from_numpy(np.ascontiguousarray(obs[:, idx])).view(K, B // K * len(idx), -1)
        ia[:, idx] = sample(logits(params, o)).view(B, len(idx)).numpy()
    return ia


def _learned_groups(params: IntruderParams, n: int, K: int) -> list[tuple[Params, list[int]]]:
    """Learned intruder parameters grouped like ``intruder_groups`` (stacked to K copies)."""
    if params is None or n == 0:
        return []
    if "w1" in params:  # one parameter set for every intruder
        return [(_stacked(params, K, "intruder_params"), list(range(n)))]
    _check_indices(list(params), n)
    groups: dict[int, tuple[Params, list[int]]] = {}
    for i, p in params.items():
        groups.setdefault(id(p), (_stacked(p, K, f"intruder_params[{i}]"), []))[1].append(int(i))
    return list(groups.values())
