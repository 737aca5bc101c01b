"""Decentralised multi-agent learning: several learners side by side, one per group of agents.

Every agent of the world can have a learner of its own, an intruder as much as a collector.  A
learner (an ``AgentGroup``) owns one policy (K = 1 parameters, shared by the agents of its group)
and one Adam; it sees only its agents' own observations and rewards.  One ``step()``:

    draw K tasks; one batched rollout of K×E episodes where every group plays its policy
    (intruders in no group walk randomly, or play the ``intruder_policies`` given);
    for every learning group: one REINFORCE (eq. 6) Adam step on its own agents' experience

E.g. a collector learning to collect and reach the final area while intruders with the
``intruder_reward="pursue"`` preset (+50 for a hit) learn to hit it::

    cfg = WorldConfig(intruder_reward="pursue")
    ma = DecentralisedLearners(cfg, tasks, pursuit_groups(cfg), TrainConfig(meta_batch=4))
    for _ in range(100):
        metrics = ma.step()   # reward, ..., intruders_reward, intruders_entropy

Intruder experience comes from ``rollout(..., record_intruders=True)``: ``[K, E·N, T, D_i]``,
an intruder active while its row is not done.

``Pursuit`` is these learners as the 'pursuit' algorithm of ``agents.learners.make_learner``
(``uavswarm train --algo pursuit``).
"""

from __future__ import annotations

import copy
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import torch

from uavswarm.config import ConfigError, WorldConfig
from uavswarm.swarm_env import COLLECTOR_GROUP
from uavswarm.tasks import Task

from ..policy import Params, PolicySpec, check_params, init_params
from ..rollout import IntruderPolicies, Rollout, rollout
from .base import (
    STATE_FORMAT,
    LearnerBase,
    TrainConfig,
    batch_metrics,
    descend,
    free_intruder_policies,
)

ROLES = ("collector", "intruder")
INTRUDER_CHECKPOINT = "intruders.pt"
"""Where a pursuit run saves its learned intruder policy (for ``uavswarm study
--intruder-checkpoint``), beside ``checkpoint.pt``."""


@dataclass(frozen=True)
class AgentGroup:
    """The agents one learner plays.

    Attributes:
        name: the learner's name (metrics are prefixed ``name_``, except the collector's).
        role: 'collector' (every collector) or 'intruder' (the intruders in ``indices``).
        indices: intruder indices of the group (``()`` with role 'intruder': every intruder).
        lr: its Adam learning rate.
        learn: False to play a fixed policy (e.g. loaded from a checkpoint) without learning.
    """

    name: str
    role: str = "collector"
    indices: tuple[int, ...] = ()
    lr: float = 0.02
    learn: bool = True

    def __post_init__(self) -> None:
        if self.role not in ROLES:
            raise ConfigError(f"role must be one of {ROLES}, got {self.role!r}")
        if self.role == "collector" and self.indices:
            raise ConfigError("a collector group plays every collector; give no indices")
        if not self.lr > 0:
            raise ConfigError(f"lr must be > 0, got {self.lr!r}")


def pursuit_groups(cfg: WorldConfig, each: bool = False, lr: float = 0.02) -> list[AgentGroup]:
    """A learning collector and learning intruders: one shared intruder policy, or one learner
    per intruder (``each=True``, named ``intruder0``, ``intruder1``, ...); the collectors' group
    is named ``datacollector`` (the env's agent group, ``uavswarm.swarm_env.AGENT_GROUPS``)."""
    groups = [AgentGroup(COLLECTOR_GROUP, "collector", lr=lr)]
    if each:
        groups += [AgentGroup(f"intruder{i}", "intruder", (i,), lr) for i in range(cfg.intruders)]
    elif cfg.intruders:
        groups.append(AgentGroup("intruders", "intruder", (), lr))
    return groups


class DecentralisedLearners(LearnerBase):
    """Independent REINFORCE learners, one per ``AgentGroup``, trained side by side.

    Args:
        cfg: the world (its ``intruder_reward`` preset is the intruders' reward).
        train_tasks: the tasks; K = ``tc.meta_batch`` are drawn every step.
        groups: the learners; names unique, no intruder in two groups, exactly one collector
            group (give it ``learn=False`` for a fixed collector policy).
        tc: episodes, loss options, seed and K (``meta_batch``) are read from it.
        intruder_policies: policies for the intruders in no group (default: the random walk).
        initial: ``{group name: K = 1 params}`` to start from instead of a fresh init.

    Attributes: ``cfg``, ``specs``/``params`` (by group name), ``spec``/``phi`` (the collector's),
    ``opts`` (the learning groups' Adam), ``iteration``.
    """

    def __init__(self, cfg: WorldConfig, train_tasks: Sequence[Task],
                 groups: Sequence[AgentGroup], tc: TrainConfig | None = None,
                 intruder_policies: IntruderPolicies = None,
                 initial: Mapping[str, Params] | None = None) -> None:
        tc = tc or TrainConfig()
        super().__init__(cfg, train_tasks, tc, intruder_policies)
        self.groups = list(groups)
        self.collector_name, self._intruder_idx = _check_groups(self.groups, cfg.intruders)
        names = [g.name for g in self.groups]
        initial = dict(initial or {})
        unknown = sorted(set(initial) - set(names))
        if unknown:
            raise ConfigError(f"initial params for unknown group(s) {unknown}; groups: {names}")
        self.specs: dict[str, PolicySpec] = {}
        self.params: dict[str, Params] = {}
        self.opts: dict[str, torch.optim.Optimizer] = {}
        for j, g in enumerate(self.groups):
            spec = (PolicySpec.for_collector(cfg, tc.hidden) if g.role == "collector"
                    else PolicySpec.for_intruder(cfg, tc.hidden))
            p = initial.get(g.name)
            if p is None:
                p = init_params(spec, 1, seed=tc.seed * 1000 + j)
            check_params(p, spec)
            p = {n: v.detach().clone().requires_grad_(g.learn) for n, v in p.items()}
            self.specs[g.name], self.params[g.name] = spec, p
            if g.learn:
                self.opts[g.name] = torch.optim.Adam(list(p.values()), lr=g.lr)

    @property
    def spec(self) -> PolicySpec:
        return self.specs[self.collector_name]

    @property
    def phi(self) -> Params:
        return self.params[self.collector_name]

    def experience(self, batch: Rollout, name: str) -> Rollout:
        """The experience of group ``name``'s agents in ``batch``."""
        if name == self.collector_name:
            return batch
        N, idx = self.cfg.intruders, self._intruder_idx[name]
        E = batch.intruder_rows.obs.shape[1] // N
        rows = [e * N + i for e in range(E) for i in idx]
        return batch.intruder_rows.subset(rows=rows)

    def _step(self, rng: np.random.Generator) -> dict[str, float]:
        tasks = self.sample_tasks(rng)
        learned = {i: self.params[name] for name, idx in self._intruder_idx.items()
                   for i in idx}
        batch = rollout(self.cfg, tasks, self.phi, self.tc.episodes, rng,
                        intruder_policies=free_intruder_policies(
                            self.intruder_policies, learned, self.cfg.intruders),
                        intruder_params=learned or None,
                        record_intruders=bool(self._intruder_idx))
        out: dict[str, float] = {}
        for g in self.groups:
            data = self.experience(batch, g.name)
            if g.learn:
                entropy = descend(self.opts[g.name], self.params[g.name], data, self.loss_cfg)
            else:
                entropy = torch.full((1,), float("nan"))
            prefix = "" if g.name == self.collector_name else g.name + "_"
            m = batch_metrics(data, entropy)
            if prefix:  # an intruder's data/success/cause are not defined
                m = {"reward": m["reward"], "entropy": m["entropy"],
                     "hit_rate": float((data.rewards != 0).any(-1).double().mean())}
            out.update({prefix + key: v for key, v in m.items()})
        return out

    def state_dict(self) -> dict:
        return {"format": STATE_FORMAT, "algo": "decentralised", "iteration": self.iteration,
                "groups": [g.name for g in self.groups],
                "layouts": {n: s.layout for n, s in self.specs.items()},
                "params": {n: {k: v.detach().clone() for k, v in p.items()}
                           for n, p in self.params.items()},
                "optimizers": copy.deepcopy({n: o.state_dict() for n, o in self.opts.items()})}

    def load_state_dict(self, d: Mapping) -> None:
        if not isinstance(d, Mapping) or d.get("algo") != "decentralised":
            raise ConfigError("not a decentralised learners' state")
        if list(d["groups"]) != [g.name for g in self.groups]:
            raise ConfigError(f"state has groups {d['groups']}, these learners "
                              f"{[g.name for g in self.groups]}")
        for name, spec in self.specs.items():  # check every group before changing any
            if d["layouts"][name] != spec.layout:
                raise ConfigError(f"group {name!r} was trained for observation layout "
                                  f"{d['layouts'][name]!r}, this world has {spec.layout!r}")
            check_params(d["params"][name], spec)
        missing = sorted(set(self.opts) - set(d["optimizers"]))
        if missing:
            raise ConfigError(f"state lacks the optimiser state of learning group(s) {missing}")
        iteration = int(d["iteration"])
        for name, opt in self.opts.items():
            opt.load_state_dict(copy.deepcopy(d["optimizers"][name]))
        with torch.no_grad():
            for name in self.specs:
                for k, v in self.params[name].items():
                    v.copy_(d["params"][name][k])
        self.iteration = iteration


def _check_groups(groups: Sequence[AgentGroup], n_intruders: int
                  ) -> tuple[str, dict[str, list[int]]]:
    """The collector group's name and ``{intruder group: its intruder indices}``; raises unless
    the names are unique, there is exactly one collector group and no intruder index is out of
    range or in two groups."""
    names = [g.name for g in groups]
    if len(set(names)) != len(names):
        raise ConfigError(f"group names must be unique, got {names}")
    collectors = [g for g in groups if g.role == "collector"]
    if len(collectors) != 1:
        raise ConfigError("give exactly one collector group (learn=False for a fixed one)")
    indices: dict[str, list[int]] = {}
    seen: set[int] = set()
    for g in groups:
        if g.role == "intruder":
            idx = list(g.indices) or list(range(n_intruders))
            bad = [i for i in idx if not 0 <= i < n_intruders or i in seen]
            if bad:
                raise ConfigError(f"group {g.name!r}: intruder indices {bad} out of range "
                                  f"[0, {n_intruders}) or already in another group")
            seen.update(idx)
            indices[g.name] = idx
    return collectors[0].name, indices


class Pursuit(DecentralisedLearners):
    """'pursuit': the collector and one shared intruder policy learn side by side
    (``pursuit_groups``), each with Adam(``vanilla_lr``) on its own REINFORCE loss; the
    intruders' reward is the world's ``intruder_reward`` preset, so the world needs intruders
    and a preset other than 'none'."""

    def __init__(self, cfg: WorldConfig, train_tasks: Sequence[Task], tc: TrainConfig,
                 intruder_policies: IntruderPolicies = None) -> None:
        if cfg.intruders == 0:
            raise ConfigError("--algo pursuit needs intruders ([world] intruders = 0)")
        if cfg.intruder_reward == "none":
            raise ConfigError("--algo pursuit needs an intruder reward: set [world] "
                              "intruder_reward to 'pursue' or 'avoid' (e.g. the "
                              "pursuing_intruders scenario)")
        super().__init__(cfg, train_tasks, pursuit_groups(cfg, lr=tc.vanilla_lr), tc,
                         intruder_policies)

    def extra_policies(self) -> dict[str, tuple[PolicySpec, Params, dict]]:
        """The learned intruder policy, to ``INTRUDER_CHECKPOINT``."""
        return {INTRUDER_CHECKPOINT: (self.specs["intruders"], self.params["intruders"],
                                      {"role": "intruder"})}
