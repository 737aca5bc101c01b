"""Per-agent learners: any learner of ``agents.learners`` drives any group of agents.

A group is one agent or several agents sharing parameters (collectors, or intruders: one role
per group, their observation layouts differ).  Each group has its own learner (``GROUP_ALGOS``:
fomaml, maml, reptile, joint, joint-center, vanilla), hence its own φ, its own inner loop on
its own agents' observations, actions and rewards, and its own optimiser state; no gradient
passes between groups and no critic is shared.  One ``step()``:

    draw the iteration's K tasks once (every group plays the same tasks);
    run every group's iteration as a plan (``base.Plan``) in lockstep (``base.drive``): every
    round, ONE batched rollout of K×E episodes in which each group plays the θ it asks for
    (collectors through ``rollout(params={collector: θ})``, intruders through
    ``intruder_params={intruder: θ}``), then each group is sent its own agents' rows only;
    a group whose iteration needs fewer rollouts than another's (joint learning: one; FOMAML:
    I) plays its updated φ, without learning, in the remaining rounds

so N groups cost N policy passes per slot, not N rollouts.  Intruders in no group walk
randomly (or play the ``intruder_policies`` given).  With one group holding every collector
the step is the single learner's own iteration: the same φ after any number of iterations for
the same seed (tested).

The groups come from a scenario's ``[agents]`` table (``scenarios.sections.parse_agents``):
``{"name", "algo", "role", "indices"}`` per group.  Refused here: 'joint' with
``joint_mode = "sequential"`` beside other groups (it plays one task per rollout), and
'joint-center' for some collector groups but not all (it gives every collector's observation
the cluster centre).  A vanilla group beside task-drawing groups does REINFORCE on the drawn
tasks; when every group is vanilla they all play the first training task.

Group j's φ_0 is drawn from seed ``tc.seed`` for j = 0 (so the one-group case is today's
learner) and from a child of ``SeedSequence([tc.seed, j])`` otherwise.

Reading a run back: ``uavswarm evaluate``/``adapt``/``render`` load every collector group's
``agent_<group>.pt`` beside the checkpoint (``scenarios.checkpoints.load_for``) and report a row
per collector; ``uavswarm reproduce`` with several collectors compares per-agent, shared and
joint learning with one collector (``scenarios.reproduce_collectors``);
``benchmarks/bench_groups.py`` times N groups against one.  Intruder groups without collector
groups, meta-learning against a pool of fixed collector policies, are
``agents.learners.intruders.IntruderMeta`` (the hooks ``draw``, ``collectors_play``,
``collectors_learn``).  A run's learned intruder groups walk randomly when it is evaluated
(``uavswarm evaluate --intruder-checkpoint`` plays one given intruder policy).
"""

from __future__ import annotations

import copy
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from uavswarm.config import ConfigError, WorldConfig
from uavswarm.core import Core
from uavswarm.tasks import Task

from ..config import GROUP_ALGOS
from ..policy import Params, PolicySpec
from ..rollout import IntruderPolicies, Rollout, rollout
from .base import (
    STATE_FORMAT,
    Learner,
    LearnerBase,
    Request,
    TrainConfig,
    drive,
    free_intruder_policies,
)
from .fomaml import FOMAML
from .joint import Joint, JointCenter
from .maml import MAML
from .reptile import Reptile
from .vanilla import Vanilla

MEMBERS: dict[str, type[Learner]] = {
    "fomaml": FOMAML, "maml": MAML, "reptile": Reptile, "joint": Joint,
    "joint-center": JointCenter, "vanilla": Vanilla}
"""The learner class of every algo of ``GROUP_ALGOS``."""
ROLES = ("collector", "intruder")
INTRUDER_METRICS = ("reward", "entropy", "meta_grad_norm")
"""The metrics an intruder group reports (those defined for an intruder)."""


@dataclass(frozen=True)
class Group:
    """The agents one learner drives: ``role`` agents ``indices`` (collector or intruder
    indices of the world), learning with ``algo``; ``name`` prefixes its metrics and names
    its policy file."""

    name: str
    algo: str
    role: str
    indices: tuple[int, ...]

    @classmethod
    def of(cls, g: Group | Mapping[str, Any]) -> Group:
        if isinstance(g, Group):
            return g
        return cls(str(g["name"]), str(g["algo"]), str(g["role"]),
                   tuple(int(i) for i in g["indices"]))

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "algo": self.algo, "role": self.role,
                "indices": list(self.indices)}


def check_groups(groups: Sequence[Group], cfg: WorldConfig, tc: TrainConfig,
                 collectors_learn: bool = True) -> None:
    """Raise a ``ConfigError`` naming the value unless the groups are a valid layout: known
    algos and roles, unique names, indices in range and in one group at most, every collector
    in a group (``collectors_learn``; else none: fixed opponents play them,
    ``agents.learners.intruders``), and the combinations the module docstring refuses."""
    if not groups:
        raise ConfigError("per-agent learning needs at least one group")
    names = [g.name for g in groups]
    if len(set(names)) != len(names):
        raise ConfigError(f"group names must be unique, got {names}")
    seen: dict[str, set[int]] = {r: set() for r in ROLES}
    for g in groups:
        _check_group(g, cfg, seen)
    missing = sorted(set(range(cfg.collectors)) - seen["collector"])
    if not collectors_learn:
        if seen["collector"]:
            raise ConfigError(f"collectors {sorted(seen['collector'])} have a learner, but "
                              "the opponents pool plays every collector: give them none")
    elif missing:
        raise ConfigError(f"collectors {missing} are in no group: every collector needs a "
                          "learner (a scenario whose [agents] table names opponents is run by "
                          "`uavswarm reproduce`, agents.learners.intruders)")
    if collectors_learn and tc.loss.value_baseline == "critic" and \
            any(g.role == "intruder" for g in groups):
        raise ConfigError("value_baseline = 'critic': the centralised critic learns from the "
                          "collectors' rows (their global state); intruder groups have none")
    algos = {g.algo for g in groups if g.role == "collector"}
    if "joint-center" in algos and algos != {"joint-center"}:
        raise ConfigError(f"'joint-center' gives every collector the cluster centre: use it "
                          f"for every collector group or none, got {sorted(algos)}")
    if len(groups) > 1 and tc.joint_mode == "sequential" and \
            any(g.algo.startswith("joint") for g in groups):
        raise ConfigError("joint_mode = 'sequential' plays one task per rollout and cannot "
                          "share a rollout with other groups: use 'batched'")


def _check_group(g: Group, cfg: WorldConfig, seen: dict[str, set[int]]) -> None:
    if g.algo not in GROUP_ALGOS:
        raise ConfigError(f"group {g.name!r}: algo must be one of {', '.join(GROUP_ALGOS)}, "
                          f"got {g.algo!r}")
    if g.role not in ROLES:
        raise ConfigError(f"group {g.name!r}: role must be one of {ROLES}, got {g.role!r}")
    if g.role == "intruder" and g.algo == "joint-center":
        raise ConfigError(f"group {g.name!r}: 'joint-center' is for collectors (an intruder's "
                          "observation has no cluster centre)")
    if g.role == "intruder" and cfg.intruder_reward == "none":
        raise ConfigError(f"group {g.name!r}: intruders learn from their reward, and [world] "
                          "intruder_reward = 'none' gives them 0 in every slot: set it to "
                          "'avoid' or 'pursue'")
    n = cfg.collectors if g.role == "collector" else cfg.intruders
    bad = [i for k, i in enumerate(g.indices)
           if not 0 <= i < n or i in seen[g.role] or i in g.indices[:k]]
    if bad or not g.indices:
        raise ConfigError(f"group {g.name!r}: {g.role} indices {bad or list(g.indices)} out of "
                          f"range [0, {n}), already in a group, or none")
    seen[g.role].update(g.indices)


def agent_rows(src: Rollout, n: int, indices: Sequence[int]) -> Rollout:
    """The rows of agents ``indices`` in ``src`` (one role's experience ``[K, E·n, T, ...]``,
    episode-major, agent-minor): ``[K, E·len(indices), T, ...]``."""
    if list(indices) == list(range(n)):
        return src
    E = src.obs.shape[1] // n
    return src.subset(rows=[e * n + i for e in range(E) for i in indices])


def group_seed(seed: int, j: int) -> int:
    """Group j's φ_0 seed: ``seed`` itself for the first group, else a child stream's."""
    if j == 0:
        return int(seed)
    return int(np.random.SeedSequence([int(seed), j]).generate_state(1, np.uint64)[0] >> 1)


class GroupLearners(LearnerBase):
    """One learner per ``Group``, trained side by side in shared rollouts (module docstring).

    Args:
        cfg, train_tasks, tc, intruder_policies: as every learner's (``tc.algo`` is 'agents'; every
            group reads its hyperparameters from ``tc``).
        groups: the layout (``Group`` or its dict), checked by ``check_groups``.

    Attributes: ``groups``, ``members`` (``{group name: its Learner}``), ``spec``/``phi``
    (the first collector group's, what a checkpoint's ``params`` hold; without collector
    groups the first group's), ``iteration``.
    """

    collectors_learn = True
    """Every collector is in a group (False: a subclass plays them, ``collectors_play``)."""

    def __init__(self, cfg: WorldConfig, train_tasks: Sequence[Task], tc: TrainConfig,
                 intruder_policies: IntruderPolicies = None, *,
                 groups: Sequence[Group | Mapping[str, Any]] = ()) -> None:
        self.groups = [Group.of(g) for g in groups]
        check_groups(self.groups, cfg, tc, self.collectors_learn)
        if any(g.algo == "joint-center" for g in self.groups):
            cfg = cfg.replace(knows_center=True)
        world = cfg  # the members apply tc's training-world changes themselves, once
        super().__init__(cfg, train_tasks, tc, intruder_policies)
        self._draws = any(g.algo != "vanilla" for g in self.groups)
        if not self._draws:
            self.tasks = self.tasks[:1]
        self.members: dict[str, Learner] = {}
        for j, g in enumerate(self.groups):
            spec = (PolicySpec.for_collector(self.cfg, tc.hidden, tc.collision_hidden,
                                             tc.collision_beta) if g.role == "collector"
                    else PolicySpec.for_intruder(self.cfg, tc.hidden))
            own = tc if g.role == "collector" else tc.replace(init_checkpoint="")
            # the centralised critic (agents.critic) learns from collectors' rows: an intruder
            # group's values, if any, are its learner's (agents.learners.adversary)
            self.members[g.name] = MEMBERS[g.algo](world, self.tasks, own, intruder_policies,
                                                   spec=spec, init_seed=group_seed(tc.seed, j),
                                                   critic=g.role == "collector")
        self.lead = next((g.name for g in self.groups if g.role == "collector"),
                         self.groups[0].name)
        self._cores: dict[int, Core] = {}
        self._critics = tc.loss.value_baseline == "critic"
        self.env_steps = 0
        """Row-slots played in training so far: each rollout's episodes' lengths (a row's is
        its longest collector's), the budget a comparison with ``--algo mappo`` matches."""

    @property
    def spec(self) -> PolicySpec:
        return self.members[self.lead].spec

    @property
    def phi(self) -> Params:
        return self.members[self.lead].phi

    def collector_params(self) -> dict[int, Params]:
        """``{collector index: its group's φ}`` (collectors of one group share the object):
        what ``rollout`` and ``agents.adapt`` take for per-agent play and adaptation."""
        return {c: self.members[g.name].phi for g in self.groups if g.role == "collector"
                for c in g.indices}

    def intruder_params(self) -> dict[int, Params]:
        """``{intruder index: its group's φ}`` for the intruders in a group."""
        return {i: self.members[g.name].phi for g in self.groups if g.role == "intruder"
                for i in g.indices}

    # ---------------------------------------------------------------- one iteration
    def draw(self, rng: np.random.Generator) -> list[Task]:
        """The iteration's tasks, drawn before its first rollout (every group plays them)."""
        return self.sample_tasks(rng) if self._draws else self.tasks

    def _step(self, rng: np.random.Generator) -> dict[str, float]:
        tasks = self.draw(rng)
        plans = [self.members[g.name]._plan(tasks) for g in self.groups]
        results = drive(plans, lambda reqs: self._play(tasks, reqs, rng))
        out = self._last.summary()  # every collector of the last rollout
        out["env_steps"] = float(self.env_steps)
        role = next(g.role for g in self.groups if g.name == self.lead)
        out["entropy"] = float(np.mean([m["entropy"] for g, m in zip(self.groups, results)
                                        if g.role == role]))
        for g, m in zip(self.groups, results):
            self.members[g.name].iteration = self.iteration + 1
            if g.role == "intruder":  # an intruder's data, success and causes are not defined
                m = {k: v for k, v in m.items() if k.endswith(INTRUDER_METRICS)}
            out.update({f"{g.name}_{k}": v for k, v in m.items()})
        return out

    def _play(self, tasks: list[Task], reqs: list[Request | None],
              rng: np.random.Generator) -> list[Rollout]:
        """One batched rollout of every group's request (a finished group plays its φ);
        each group's own experience."""
        chosen = self.chosen_params(tasks, reqs)
        col, intr = chosen["collector"], chosen["intruder"]
        B = len(tasks) * self.tc.episodes
        if B not in self._cores:
            self._cores[B] = Core(self.cfg, B)
        free = free_intruder_policies(self.intruder_policies, intr, self.cfg.intruders)
        self._last = rollout(self.cfg, tasks, self.collectors_play(col, self._cores[B]),
                             self.tc.episodes, rng, intruder_policies=free,
                             intruder_params=intr or None, record_intruders=bool(intr),
                             core=self._cores[B], record_state=self._critics)
        C = self.cfg.collectors
        self.env_steps += int(self._last.length.reshape(len(tasks), -1, C).max(-1).sum())
        out = [self.experience(self._last, g) for g in self.groups]
        if self._critics:  # each group's critic scores, then fits on, its own agents' rows
            out = [b if req is None else self.members[g.name].with_values(b, g.indices)
                   for g, req, b in zip(self.groups, reqs, out)]
        return out

    def chosen_params(self, tasks: list[Task], reqs: list[Request | None]
                      ) -> dict[str, dict[int, Params]]:
        """``{role: {agent index: θ}}`` of one round: each group's request (its tasks must be
        the round's ``tasks``), or its φ for a group that has finished (``None``)."""
        chosen: dict[str, dict[int, Params]] = {r: {} for r in ROLES}
        for g, req in zip(self.groups, reqs):
            if req is not None and req[0] is not tasks:
                raise ConfigError(f"group {g.name!r} asked to play other tasks than the "
                                  "iteration's")
            p = self.members[g.name].phi if req is None else req[1]
            chosen[g.role].update({i: p for i in g.indices})
        return chosen

    def collectors_play(self, chosen: Mapping[int, Params], core: Core) -> Any:
        """What the collectors play in a rollout on ``core``, from ``{collector index: the θ
        its group asks for}``: one parameter set when all share it, else the mapping."""
        one = len({id(p) for p in chosen.values()}) == 1
        return chosen[0] if one else chosen

    def experience(self, batch: Rollout, g: Group) -> Rollout:
        """Group ``g``'s agents' rows of ``batch`` (``[K, E·|g|, T, ...]``, episode-major)."""
        n = self.cfg.collectors if g.role == "collector" else self.cfg.intruders
        return agent_rows(batch if g.role == "collector" else batch.intruder_rows, n, g.indices)

    # ---------------------------------------------------------------- saving
    def extra_policies(self) -> dict[str, tuple[PolicySpec, Params, dict]]:
        """Every group's φ but the first collector group's (which is the checkpoint's own):
        ``agent_<group>.pt``, with the group's role, algo and indices."""
        return {f"agent_{g.name}.pt": (self.members[g.name].spec, self.members[g.name].phi,
                                       {**g.to_dict(), "group": g.name})
                for g in self.groups if g.name != self.lead}

    def state_dict(self) -> dict:
        return {"format": STATE_FORMAT, "algo": "agents", "iteration": self.iteration,
                "groups": [g.to_dict() for g in self.groups], "env_steps": self.env_steps,
                "members": {n: m.state_dict() for n, m in self.members.items()}}

    def load_state_dict(self, d: Mapping[str, Any]) -> None:
        """Restore every group's state, or (a mismatched layout, a refused group state) none."""
        if not isinstance(d, Mapping) or d.get("format") != STATE_FORMAT \
                or d.get("algo") != "agents":
            raise ConfigError("not a per-agent learners' state (algo 'agents')")
        layout = [g.to_dict() for g in self.groups]
        if list(d["groups"]) != layout:
            raise ConfigError(f"state has the agent groups {list(d['groups'])}, this run has "
                              f"{layout}")
        before = {n: m.state_dict() for n, m in self.members.items()}
        try:
            for n, m in self.members.items():
                m.load_state_dict(d["members"][n])
        except (ConfigError, ValueError, KeyError):
            for n, m in self.members.items():
                m.load_state_dict(copy.deepcopy(before[n]))
            raise
        self.iteration = int(d["iteration"])
        self.env_steps = int(d.get("env_steps", 0))  # a state saved before the count: 0
