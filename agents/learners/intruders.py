"""Intruders that meta-learn an initialisation which adapts to a new collector policy.

For an intruder group a *task* is a collector policy to hit (an *opponent*), flown over a GN
layout: the training pool holds fixed collector policies (the scripted ones of
``agents.baselines``, learned φ checkpoints), the meta-test one the pool never held.  One
``step()`` of :class:`IntruderMeta`:

    draw K GN layouts from the training tasks and, for each task k, one opponent j_k of the
    pool (uniformly, with replacement);
    every intruder group runs its learner's iteration (fomaml, maml or reptile: θ_k = φ,
    inner updates on task k's episodes, the meta-step) as a plan (``base.Plan``) through
    ``GroupLearners``'s lockstep (``base.drive``): every round, ONE batched rollout of K×E
    episodes (``agents.rollout``) in which task k's collectors play opponent j_k
    (:class:`Opponents`) and the group's intruders play θ_k (``intruder_params``), and each
    group is sent its own intruders' rows only.

Decentralised: a group's loss reads only its intruders' observations, actions and rewards
(``[world] intruder_reward = "pursue"``: +50 for hitting a collector); the opponents are fixed
and enter only through the world (no gradient reaches them: tested).  Intruders in no group
walk randomly.  The metrics are the collectors' (``cause_collision``: the intruders' hit rate)
and each opponent's collision rate over the tasks it played (``collision_vs_<name>``).

The meta-test (:func:`adapt_intruders`): from φ, ``updates`` Adam(α) updates of each unseen
task's θ_k on E episodes against one held-out opponent, from the intruders' own experience
only.  ``scenarios.reproduce_intruder_meta`` (``uavswarm reproduce pursuing_intruders_meta``)
trains, adapts and writes the study table; the intruder checkpoint it saves plays in
``uavswarm study --intruder-checkpoint`` and ``uavswarm evaluate --intruder-checkpoint`` like
any learned intruder policy.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
import torch

from uavswarm.config import ConfigError, WorldConfig
from uavswarm.core import Core
from uavswarm.tasks import Task

from ..config import META_ALGOS
from ..loss import LossConfig
from ..policy import Params, leaf, repeat_params
from ..protocol import Policy
from ..rollout import IntruderPolicies, Rollout, rollout
from .base import TrainConfig, descend
from .groups import Group, GroupLearners, agent_rows

MakeCollector = Callable[[WorldConfig, Core], Policy]
"""Builds an opponent (a collector ``Policy``) for a world and the core it is played on (the
privileged oracle reads that core's state)."""


class Opponents:
    """A collector ``Policy`` that plays ``policies[chosen[k]]`` on task k's rows.

    ``act(obs [B·C, D], rng)`` with rows ``b·C + c``, ``b = k·E + e``: every opponent in
    ``chosen`` acts on the whole batch (a bound oracle needs it whole) and keeps its tasks'
    rows, in the order of ``policies`` (so the draws from ``rng`` are fixed by ``chosen``)."""

    def __init__(self, policies: Sequence[Policy], chosen: Sequence[int], episodes: int,
                 collectors: int) -> None:
        self.policies, self.chosen = list(policies), np.asarray(chosen, np.int64)
        self.rows = int(episodes) * int(collectors)

    def act(self, obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        if len(obs) != len(self.chosen) * self.rows:
            raise ConfigError(f"Opponents plays {len(self.chosen)} tasks x {self.rows} rows, "
                              f"got {len(obs)} observations")
        task = np.repeat(self.chosen, self.rows)
        out = np.empty(len(obs), np.int64)
        for j in np.unique(self.chosen):
            mine = task == j
            out[mine] = np.asarray(self.policies[j].act(obs, rng))[mine]
        return out


class IntruderMeta(GroupLearners):
    """Intruder groups meta-learning against a pool of fixed collector policies (module
    docstring); the ``GroupLearners`` of intruder groups only.

    Args:
        cfg, train_tasks, tc, intruder_policies: as ``GroupLearners``' (``tc.algo`` is 'agents').
        groups: intruder groups only, each learning with one of ``META_ALGOS``.
        opponents: the training pool, ``{name: MakeCollector}`` (at least one).

    Attributes: those of ``GroupLearners`` (``spec``/``phi``: the first intruder group's),
    ``opponents`` (the pool's names) and ``chosen`` (the last step's opponent of every task).
    """

    collectors_learn = False

    def __init__(self, cfg: WorldConfig, train_tasks: Sequence[Task], tc: TrainConfig,
                 intruder_policies: IntruderPolicies = None, *,
                 groups: Sequence[Group | Mapping[str, Any]] = (),
                 opponents: Mapping[str, MakeCollector]) -> None:
        for g in map(Group.of, groups):
            if g.role == "intruder" and g.algo not in META_ALGOS:
                raise ConfigError(f"group {g.name!r}: intruders meta-learning against "
                                  f"opponents need one of {', '.join(META_ALGOS)}, got "
                                  f"{g.algo!r}")
        if not opponents:
            raise ConfigError("intruders meta-learning need at least one opponent (a "
                              "collector policy of the training pool)")
        super().__init__(cfg, train_tasks, tc, intruder_policies, groups=groups)
        self._make = dict(opponents)
        self.opponents = list(self._make)
        self.chosen = np.zeros(0, np.int64)
        self._built: dict[int, list[Policy]] = {}

    def draw(self, rng: np.random.Generator) -> list[Task]:
        """The K tasks, then each task's opponent (both from the iteration's ``rng``)."""
        tasks = super().draw(rng)
        self.chosen = rng.integers(len(self.opponents), size=len(tasks))
        return tasks

    def collectors_play(self, chosen: Mapping[int, Params], core: Core) -> Opponents:
        """Task k's collectors play opponent ``self.chosen[k]`` (built once per core)."""
        if core.B not in self._built:
            self._built[core.B] = [self._make[n](self.cfg, core) for n in self.opponents]
        return Opponents(self._built[core.B], self.chosen, self.tc.episodes,
                         self.cfg.collectors)

    def _step(self, rng: np.random.Generator) -> dict[str, float]:
        out = super()._step(rng)
        hit = self._last.per_task()["cause_collision"]
        for j, name in enumerate(self.opponents):
            mine = self.chosen == j
            out[f"collision_vs_{name}"] = float(hit[mine].mean()) if mine.any() else np.nan
        return out

    def state_dict(self) -> dict:
        return {**super().state_dict(), "opponents": list(self.opponents)}

    def load_state_dict(self, d: Mapping[str, Any]) -> None:
        """Restore every group's state; refused (nothing changed) for another opponents
        pool or group layout."""
        if isinstance(d, Mapping) and list(d.get("opponents", ())) != self.opponents:
            raise ConfigError(f"state was trained against the opponents "
                              f"{list(d.get('opponents', ()))}, this run has {self.opponents}")
        super().load_state_dict(d)


def adapt_intruders(cfg: WorldConfig, tasks: Sequence[Task], phi: Mapping[int, Params],
                    opponent: MakeCollector, *, updates: int, episodes: int, lr: float,
                    seed: int | np.random.Generator, loss_cfg: LossConfig,
                    recorder: Callable[[], Any] | None = None,
                    shape: Callable[[Rollout, Any], None] | None = None
                    ) -> tuple[dict[int, Params], np.ndarray]:
    """The meta-test's inner loop, decentralised: ``phi`` is ``{intruder index: its group's
    φ}`` (intruders given the same object are one group; the others walk randomly); every
    group starts θ_k = φ on every task and takes ``updates`` Adam(``lr``) steps of its own,
    each on ``episodes`` fresh episodes of every task against ``opponent`` (one batched
    rollout of K×E for all groups), from its own intruders' rows alone.  ``recorder``: a new
    ``rollout(..., recorder=)`` per update; ``shape(batch, recorder)``: changes each update's
    batch in place before the steps (the adversaries' training signal,
    ``agents.learners.adversary.adapt_adversaries``).

    Returns ``{intruder index: its group's adapted K copies}`` (detached) and ``[updates, K]``
    the collectors' collision fraction during each update's episodes."""
    K, n = len(tasks), cfg.intruders
    groups: dict[int, tuple[Params, list[int]]] = {}
    for i, p in sorted(phi.items()):
        groups.setdefault(id(p), (leaf(repeat_params(p, K)), []))[1].append(int(i))
    opts = [torch.optim.Adam(list(theta.values()), lr=lr) for theta, _ in groups.values()]
    play = {i: theta for theta, idx in groups.values() for i in idx}
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    core = Core(cfg, K * episodes)
    collector = opponent(cfg, core)
    curve = []
    for _ in range(updates):
        rec = recorder() if recorder is not None else None
        batch: Rollout = rollout(cfg, tasks, collector, episodes, rng, intruder_params=play,
                                 record_intruders=True, core=core, recorder=rec)
        if shape is not None:
            shape(batch, rec)
        for (theta, idx), opt in zip(groups.values(), opts):
            descend(opt, theta, agent_rows(batch.intruder_rows, n, idx), loss_cfg)
        curve.append(batch.per_task()["cause_collision"])
    adapted = {id(theta): {k: v.detach().clone() for k, v in theta.items()}
               for theta, _ in groups.values()}
    return ({i: adapted[id(theta)] for i, theta in play.items()},
            np.asarray(curve, np.float64).reshape(updates, K))


__all__ = ["IntruderMeta", "MakeCollector", "Opponents", "adapt_intruders"]
