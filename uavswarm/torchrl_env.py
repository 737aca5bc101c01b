"""TorchRL's face of the batched core: :class:`SwarmTorchEnv`, a batch-locked ``EnvBase``.

TorchRL's ``PettingZooWrapper`` steps one Python env at a time.  This env is TorchRL's
``EnvBase`` over one :class:`~uavswarm.core.Core` of B rows, as VMAS's ``VmasEnv`` is over its
batched simulator: ``batch_size = [B]``, batch-locked, one ``Core.step`` for all B episodes,
the agents in TorchRL's groups::

    from uavswarm.torchrl_env import SwarmTorchEnv
    env = SwarmTorchEnv(num_envs=256, intruders=3)          # WorldConfig fields
    td = env.rollout(50)                                       # [256, 50]
    td["next", "datacollector", "reward"].shape               # [256, 50, C, 1]

Keys (C collectors, N intruders, D_c / D_i their observation sizes):

| key | shape (after the batch) | |
|---|---|---|
| ``("datacollector", "observation")`` | [C, D_c] float32 | bounded as the env's spaces |
| ``("datacollector", "action")`` | [C] int64 (``Categorical(n_actions)``) | |
| ``("datacollector", "reward")`` | [C, 1] float32 | eq. (5); 0 for a collector that ended |
| ``("intruder", ...)`` | [N, D_i], [N], [N, 1] | only with ``intruder_policy=None`` |
| ``"state"`` | [D_s] float32 | ``uavswarm.global_state`` (``state=True``) |
| ``"done"``, ``"terminated"``, ``"truncated"`` | [1] bool | the episode (the world) |

An episode is the world's, as in ``parallel_env``: it ends when every collector has ended;
``truncated`` when a collector was cut off by the horizon in its last slot (a time limit),
``terminated`` otherwise.  A collector that ends before the others gets reward 0 and its
actions are ignored until the episode ends.

Intruders: ``intruder_policy="random_walk"`` (default) lets the core play the paper's random
walk (no intruder observation is built: the fastest path); a policy object or a factory of
one (``uavswarm.resolve_intruder_policy``: e.g. ``agents.baselines.Pursuer``, or
``agents.baselines.intruder_policy("x.pt", cfg)`` for a checkpoint) is played on the
intruders' observations inside the env; ``None`` makes the intruders a group of agents
(``"intruder"``) whose actions the caller gives.

Resets: ``reset()`` starts B new episodes on new tasks (episode seeds s, s + 1, … after
``set_seed(s)``, the tasks as ``UAVSwarmEnv.task_for_seed``); a partial reset (a ``"_reset"``
mask, as TorchRL's collectors and ``rollout`` send for the rows that are done) restarts those
rows on their own task with fresh intruders (``Core.reset(rows=...)``).

Bad input (actions of another shape, dtype or device, values outside the action space, a
tensordict of another batch size) is a one-line ``ValueError`` naming the value, raised
before the core moves; a batch-locked env of another batch size is refused the same way.

Importing this module imports ``torch``, ``tensordict`` and ``torchrl`` (``pip install -e
".[torchrl]"``).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from .config import ConfigError, known_keys
from .core import DEADLINE, Core
from .seeding import SCRIPT_STREAM, SEED_STREAM, check_seed, stream
from .swarm_env import (
    COLLECTOR_GROUP,
    ENV_KEYS,
    INTRUDER_GROUP,
    UAVSwarmEnv,
    check_arguments,
    global_state,
)
from .wrappers import RandomWalk, resolve_intruder_policy


class SwarmTorchEnv(EnvBase):
    """B episodes of the world as one batch-locked TorchRL env (see the module docstring).

    Args:
        num_envs: B, the batch size (``batch_size = [B]``).
        intruder_policy: who plays the intruders: ``"random_walk"`` (the core's, default),
            a policy object or a factory of one (``uavswarm.resolve_intruder_policy``), or
            ``None`` for a group of agents the caller acts for.
        device: where the tensordicts live (the world itself runs on the CPU, in numpy).
        state: add the global state (``"state"``, [B, D_s]) to every tensordict (off by
            default: it is built row by row, a cost a centralised critic over the agents'
            observations does not need).
        **config: ``UAVSwarmEnv`` arguments (WorldConfig fields, ``max_cycles``, ``cfg``,
            ``tasks``, ``task_sampler``).
    """

    batch_locked = True

    def __init__(self, num_envs: int = 1, *, intruder_policy: Any = "random_walk",
                 device: str | torch.device = "cpu", state: bool = False,
                 **config: Any) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) \
                or num_envs < 1:
            raise ConfigError(f"num_envs must be a positive integer, got {num_envs!r}")
        check_arguments(config, known_keys() + ENV_KEYS, type(self).__name__)
        self.world = UAVSwarmEnv(**config)
        """A B = 1 env of the same world: tasks per seed, spaces, argument checks."""
        self.cfg = cfg = self.world.cfg
        B = int(num_envs)
        super().__init__(device=device, batch_size=torch.Size([B]))
        self.core = Core(cfg, batch_size=B)
        """The batched world: row b is episode b of the batch."""
        self.agent_groups = bool(cfg.intruders) and intruder_policy is None
        self._policy = None
        if cfg.intruders and intruder_policy is not None:
            policy = resolve_intruder_policy(intruder_policy, cfg)
            self._policy = None if isinstance(policy, RandomWalk) else policy
        self._state = bool(state)
        self.group_map = {COLLECTOR_GROUP: list(self.world.collectors)}
        if self.agent_groups:
            self.group_map[INTRUDER_GROUP] = list(self.world.intruders)
        self._make_specs()
        self._seed: int | None = None
        self._rng = np.random.default_rng()
        self._started = False

    # ------------------------------------------------------------------ specs
    def _make_specs(self) -> None:
        cfg, B, dev = self.cfg, self.batch_size[0], self.device
        groups = {COLLECTOR_GROUP: (cfg.collectors, self.world.collectors[0], cfg.n_actions)}
        if self.agent_groups:
            groups[INTRUDER_GROUP] = (cfg.intruders, self.world.intruders[0],
                                      cfg.intruder_headings)
        obs, act, rew = Composite(shape=(B,)), Composite(shape=(B,)), Composite(shape=(B,))
        for group, (n, agent, n_act) in groups.items():
            box = self.world.observation_space(agent)
            low = torch.as_tensor(np.broadcast_to(box.low, (B, n, box.shape[0])).copy())
            high = torch.as_tensor(np.broadcast_to(box.high, (B, n, box.shape[0])).copy())
            obs[group] = Composite(observation=Bounded(low, high, (B, n, box.shape[0]),
                                                       dtype=torch.float32, device=dev),
                                   shape=(B, n))
            act[group] = Composite(action=Categorical(n_act, shape=(B, n), dtype=torch.int64,
                                                      device=dev), shape=(B, n))
            rew[group] = Composite(reward=Unbounded(shape=(B, n, 1), dtype=torch.float32,
                                                    device=dev), shape=(B, n))
        if self._state:
            s = self.world.state_space
            obs["state"] = Bounded(torch.as_tensor(np.broadcast_to(s.low, (B, *s.shape)).copy()),
                                   torch.as_tensor(np.broadcast_to(s.high,
                                                                   (B, *s.shape)).copy()),
                                   (B, *s.shape), dtype=torch.float32, device=dev)
        self.observation_spec = obs
        self.action_spec = act
        self.reward_spec = rew
        flag = Categorical(2, shape=(B, 1), dtype=torch.bool, device=dev)
        self.done_spec = Composite(done=flag, terminated=flag.clone(), truncated=flag.clone(),
                                   shape=(B,))

    # ------------------------------------------------------------------ reset / step
    def _set_seed(self, seed: int | None) -> None:
        """The next full reset plays the episode seeds ``seed + b`` (its tasks
        ``UAVSwarmEnv.task_for_seed(seed + b)``, its intruder starts the core's row draws), and
        seeds the intruder policy's generator."""
        self._seed = check_seed(seed)
        if self._seed is not None:
            self._rng = stream(self._seed, SCRIPT_STREAM)

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any) -> TensorDictBase:
        B = self.batch_size[0]
        mask = None
        if tensordict is not None:
            self._check_batch(tensordict)
            if "_reset" in tensordict.keys():
                mask = tensordict.get("_reset").reshape(B).cpu().numpy().astype(bool)
        if mask is not None and self._started and not mask.all():
            if mask.any():
                self.core.reset(rows=mask)
        else:
            seeds = self._episode_seeds()
            self.core.reset([self.world.task_for_seed(s) for s in seeds], seeds=seeds)
            self._started = True
        co, io = self.core.observe(intruders=self.agent_groups or self._policy is not None)
        self._io = io
        flags = torch.zeros((B, 1), dtype=torch.bool, device=self.device)
        out = {"done": flags, "terminated": flags.clone(), "truncated": flags.clone()}
        out |= self._group_obs(co, io)
        return TensorDict(out, batch_size=self.batch_size, device=self.device)

    def _episode_seeds(self) -> list[int]:
        B = self.batch_size[0]
        if self._seed is None:
            return [int(s) for s in self._rng.integers(2 ** 62, size=B)]
        first, self._seed = self._seed, None
        self._rng = stream(first, SEED_STREAM)  # later unseeded resets continue from it
        return [first + b for b in range(B)]

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        self._check_batch(tensordict)
        ca = self._actions(tensordict, COLLECTOR_GROUP, self.cfg.collectors, self.cfg.n_actions)
        ia = None
        if self.agent_groups:
            ia = self._actions(tensordict, INTRUDER_GROUP, self.cfg.intruders,
                               self.cfg.intruder_headings)
        elif self._policy is not None:
            ia = self._play_intruders()
        res = self.core.step(ca, ia, intruder_obs=self.agent_groups or self._policy is not None)
        self._io = res.intruder_obs
        done = res.done
        cut = done & (res.terminated & (self.core.cause == DEADLINE)).any(1)
        out = self._group_obs(res.collector_obs, res.intruder_obs)
        out[COLLECTOR_GROUP].set("reward", self._tensor(res.collector_reward[..., None]))
        if self.agent_groups:
            out[INTRUDER_GROUP].set("reward", self._tensor(res.intruder_reward[..., None]))
        out["done"] = self._tensor(done[:, None])
        out["terminated"] = self._tensor((done & ~cut)[:, None])
        out["truncated"] = self._tensor(cut[:, None])
        return TensorDict(out, batch_size=self.batch_size, device=self.device)

    def _play_intruders(self) -> np.ndarray:
        B, N = self.batch_size[0], self.cfg.intruders
        obs = np.ascontiguousarray(self._io).reshape(B * N, -1)
        acts = np.asarray(self._policy.act(obs, self._rng))
        if acts.shape != (B * N,):
            raise ValueError(f"{self._policy!r}.act returned shape {list(acts.shape)} for "
                             f"{B * N} observations; expected [{B * N}]")
        return acts.reshape(B, N)

    # ------------------------------------------------------------------ conversions
    def _group_obs(self, co: np.ndarray, io: np.ndarray | None) -> dict[str, Any]:
        """Each group's observations as a tensordict of batch size [B, n] (the agents' axis
        is a batch dimension, as in TorchRL's multi-agent envs), and the global state."""
        B = self.batch_size[0]
        out: dict[str, Any] = {COLLECTOR_GROUP: TensorDict(
            {"observation": self._tensor(co)}, batch_size=(B, co.shape[1]), device=self.device)}
        if self.agent_groups:
            out[INTRUDER_GROUP] = TensorDict({"observation": self._tensor(io)},
                                             batch_size=(B, io.shape[1]), device=self.device)
        if self._state:
            out["state"] = self._tensor(global_state(self.core))
        return out

    def _tensor(self, a: np.ndarray) -> torch.Tensor:
        t = torch.from_numpy(np.ascontiguousarray(a))
        if t.dtype == torch.float64:
            t = t.float()
        return t.to(self.device) if self.device != t.device else t

    def _check_batch(self, tensordict: TensorDictBase) -> None:
        if tuple(tensordict.batch_size) != tuple(self.batch_size):
            raise ValueError(f"this env is batch-locked to batch size {list(self.batch_size)}, "
                             f"got a tensordict of batch size {list(tensordict.batch_size)}")

    def _actions(self, tensordict: TensorDictBase, group: str, n: int, n_act: int
                 ) -> np.ndarray:
        """The group's actions as [B, n] int64, checked: shape, dtype, device and range."""
        key = (group, "action")
        a = tensordict.get(key, None)
        B = self.batch_size[0]
        if a is None:
            raise ValueError(f"no {key} in the tensordict (its keys: "
                             f"{sorted(map(str, tensordict.keys(True, True)))})")
        if a.device != self.device:
            raise ValueError(f"{key} is on {a.device}, this env on {self.device}")
        if a.shape == (B, n, n_act):  # one-hot, as TorchRL's OneHot specs give
            a = a.argmax(-1)
        if tuple(a.shape) != (B, n):
            raise ValueError(f"{key} must have shape [{B}, {n}] (or one-hot [{B}, {n}, "
                             f"{n_act}]), got {list(a.shape)}")
        if a.dtype.is_floating_point or a.dtype == torch.bool:
            raise ValueError(f"{key} must be integers, got {a.dtype}")
        a = a.cpu().numpy().astype(np.int64)
        bad = (a < 0) | (a >= n_act)
        if bad.any():
            raise ValueError(f"{key} holds {int(a[bad][0])}, outside Categorical({n_act})")
        return a

    def __repr__(self) -> str:
        return (f"SwarmTorchEnv(num_envs={self.batch_size[0]}, groups={list(self.group_map)}, "
                f"device={self.device})")


__all__ = ["SwarmTorchEnv"]
