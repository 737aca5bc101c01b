"""The tables of a scenario file that are neither the world nor the learner: ``[tasks]``, the
run's keys of ``[train]``, ``[eval]`` and ``[study]``, as frozen dataclasses validated field by
field (``uavswarm.config.setting``) on construction; and :func:`check_options`, which holds the
command-line options that stand for one of their keys to that key's rules;
:func:`parse_agents`, the ``[agents]`` table (which learner drives which agent); and
:func:`parse_matrix`, the ``[matrix]`` table of ``uavswarm matrix``."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from agents.config import GROUP_ALGOS, META_ALGOS
from uavswarm.config import (
    COLLISION_CHECKS,
    FLOAT32_MAX,
    LENGTH_BOUNDS,
    MAX_BATCH_TASKS,
    MAX_EPISODES,
    MAX_INTRUDERS,
    MAX_TASK_SET,
    SEED_BOUNDS,
    WHY_FLOAT32,
    WHY_MEMORY,
    ConfigError,
    Settings,
    WorldConfig,
    check_keys,
    check_value,
    setting,
)
from uavswarm.swarm_env import AGENT_GROUPS, COLLECTOR_GROUP, INTRUDER_GROUP, renamed

TASK_SETS = ("train", "validation", "eval", "figure")
"""Task sets of a scenario, each drawn from its own child stream of ``[tasks] seed``; ``figure``
holds Task I and Task II of Figs. 3–4."""
COLLECTORS = ("straight", "random", "avoider", "oracle")
INTRUDER_POLICIES = ("random_walk", "pursuer", "learned")
ADAPT_LOSSES = ("train", "paper")


@dataclass(frozen=True)
class TasksConfig(Settings):
    """``[tasks]``: how many tasks each set holds, and the seed every set derives from."""

    TABLE = "[tasks]"
    n_train: int = setting(100, ge=1, le=MAX_TASK_SET, why=WHY_MEMORY)
    """Training tasks: meta-DRL and joint learning draw each iteration's K tasks from them
    (vanilla DRL trains on Task I alone); at most ``MAX_TASK_SET`` (10^6). §V.A"""
    n_validation: int = setting(50, ge=1, le=MAX_BATCH_TASKS, why=WHY_MEMORY)
    """Unseen tasks of the validation curve (Fig. 2), adapted all at once: at most
    ``MAX_BATCH_TASKS`` (10 000). §V.B"""
    n_eval: int = setting(200, ge=1, le=MAX_BATCH_TASKS, why=WHY_MEMORY)
    """Newly generated tasks of Table II, adapted all at once: at most 10 000. §V.B"""
    seed: int = setting(0, **SEED_BOUNDS)
    """Seed of every task set (train, validation, eval, Task I/II), independent streams; at
    most 2^63 − 1."""


@dataclass(frozen=True)
class RunConfig(Settings):
    """The ``[train]`` keys that belong to the run, not to the learner."""

    TABLE = "[train]"
    iterations: int = setting(1000, ge=1)
    """Meta-iterations (steps of the learner) of every method but vanilla DRL; ``uavswarm train
    --iterations`` overrides it. **Assumed** (Fig. 2 does not state its length)."""
    vanilla_iterations: int = setting(500, ge=1)
    """Updates of vanilla DRL on Task I ("until convergence"). **Assumed**."""
    checkpoint_every: int = setting(50, ge=1)
    """Iterations between checkpoints (one is also written at the end and on Ctrl-C)."""
    validate_every: int = setting(100, ge=1)
    """Iterations between validations (Fig. 2: every 100). Validation also runs at 0 and last."""
    validation_updates: int = setting(20, ge=0)
    """Adaptation updates of φ on each validation task (Fig. 2: 20)."""
    validation_episodes: int = setting(20, ge=1, le=MAX_EPISODES, why=WHY_MEMORY)
    """Episodes per validation update, at most ``MAX_EPISODES`` (1000)."""
    validation_lr: float = setting(0.02, ge=0, le=FLOAT32_MAX, why=WHY_FLOAT32)
    """Adaptation learning rate of the validation (α), at most the largest float32."""

    def iterations_for(self, algo: str) -> int:
        return self.vanilla_iterations if algo == "vanilla" else self.iterations


@dataclass(frozen=True)
class EvalConfig(Settings):
    """``[eval]``: the Table II protocol (docs/model.md §5).

    Per unseen task, adapt ``updates`` updates of ``episodes`` episodes from the
    initialisation, then measure ``eval_episodes`` fresh ones."""

    TABLE = "[eval]"
    updates: int = setting(20, ge=0)
    """Adaptation updates of φ per unseen task (Table II: 20); the "no update" rows of Table II
    use 0, whatever this says. docs/model.md §5"""
    episodes: int = setting(20, ge=1, le=MAX_EPISODES, why=WHY_MEMORY)
    """Episodes per adaptation update, at most ``MAX_EPISODES`` (1000; also bounds
    ``--episodes``). §V.A"""
    lr: float = setting(0.02, ge=0, le=FLOAT32_MAX, why=WHY_FLOAT32)
    """α, the adaptation learning rate (Adam), at most the largest float32."""
    eval_episodes: int = setting(20, ge=1, le=MAX_EPISODES, why=WHY_MEMORY)
    """Fresh episodes measured per task after adaptation, at most 1000. **Assumed**."""
    greedy: bool = setting(True)
    """Measure with the most probable action (§III.E); false samples from the policy."""
    seed: int = setting(0, **SEED_BOUNDS)
    """Seed of the adaptation and measurement episodes, at most 2^63 − 1 (also bounds
    ``--seed``)."""
    collision_mask: float = setting(0.0, ge=0, le=1)
    """The collision head's hard mask in every measured episode (Table II, ``uavswarm
    evaluate``, the study's checkpoint row): an action whose predicted probability of ending
    the episode exceeds it is not taken, unless every action does (the least risky ones then
    stay; ``agents.policy.risky_actions``).  0: no mask (the paper's greedy action).  Only
    for policies with a collision head (``[train] collision_hidden`` > 0); a policy without
    one is played unmasked."""
    adapt_collision_coef: float = setting(0.0, ge=0, le=FLOAT32_MAX, why=WHY_FLOAT32)
    """The collision head's supervised term in every adaptation (``[train.loss]
    collision_coef`` of the adaptation loss, with the training's ``collision_label``): the head
    adapts per task beside the policy.  0: the head stays as training left it."""
    adapt_intruder_paths: str = setting("world", choices=("world", "per_episode", "per_task"))
    """The intruders' paths in every adaptation's episodes: 'world' (the world's
    ``intruder_paths``), or 'per_task' (each task's own walk in every adaptation episode, the
    paper's other reading of §V.A) / 'per_episode'; the measured episodes always play the
    world's."""
    adapt_loss: str = setting("train", choices=ADAPT_LOSSES)
    """The loss of every adaptation (Table II, Figs. 3–4, the Fig. 2 validation): 'train' (the
    ``[train.loss]`` options: γ, reward-to-go, baseline, entropy bonus) or 'paper' (eq. 6 as
    written, γ = 0.9 of Table I, no baseline, no entropy bonus), so that a model trained with a
    regularised loss is still adapted the paper's way."""


@dataclass(frozen=True)
class StudyConfig(Settings):
    """``[study]``: the collision study sweeps one factor at a time around ``[world]``."""

    TABLE = "[study]"
    intruders: tuple[int, ...] = setting((0, 1, 3, 5, 8), ge=0, le=MAX_INTRUDERS,
                                         why=WHY_MEMORY)
    """Intruder counts, each at most ``uavswarm.config.MAX_INTRUDERS`` (256)."""
    intruder_step: tuple[float, ...] = setting((2.5, 5.0, 10.0), gt=0,
                                               **LENGTH_BOUNDS)
    """Intruder steps, metres (each at most the world's area_size)."""
    sensing_range: tuple[float, ...] = setting((5.0, 10.0, 20.0), ge=0,
                                               **LENGTH_BOUNDS)
    """Sensing ranges, metres, each at most ``uavswarm.config.MAX_LENGTH`` (1e9)."""
    collision_check: tuple[str, ...] = setting(COLLISION_CHECKS, choices=COLLISION_CHECKS)
    intruder_policy: tuple[str, ...] = setting(("random_walk", "pursuer"),
                                               choices=INTRUDER_POLICIES)
    seeds: tuple[int, ...] = setting((0, 1, 2), **SEED_BOUNDS)
    """The seeds of every cell (at least one), each at most 2^63 − 1."""
    tasks: int = setting(20, ge=1, le=MAX_BATCH_TASKS, why=WHY_MEMORY)
    """Tasks per seed (drawn from the seed, so each seed sees other tasks), played at once:
    at most 10 000."""
    episodes: int = setting(20, ge=1, le=MAX_EPISODES, why=WHY_MEMORY)
    """Episodes per task, at most 1000."""
    collector: str = setting("straight", choices=COLLECTORS)
    """Built-in collector used without ``--checkpoint``: 'straight' (turns towards the final
    area, never avoids anything), 'random' (uniform turns), 'avoider' (straight, but turns
    away from the UAVs it senses) or 'oracle' (privileged: flies to the nearest GN with
    data, then home; avoids nothing)."""
    baselines: tuple[str, ...] = setting((), kind="list", item="str", choices=COLLECTORS)
    """Built-in collectors played in every cell beside the collector, one table row each
    (the collector's own name is not repeated); [] for none."""
    intruder_checkpoint: str = setting("")
    """A learned intruder policy (an ``agents.checkpoint`` file); '' for none."""

    def check(self) -> None:
        if not self.seeds:
            raise ConfigError("seeds must hold at least one seed")


CLI_OPTIONS: dict[str, tuple[type[Settings], str]] = {
    "seed": (EvalConfig, "seed"), "task_seed": (TasksConfig, "seed"),
    "tasks": (TasksConfig, "n_eval"), "episodes": (EvalConfig, "episodes"),
    "eval_episodes": (EvalConfig, "eval_episodes"), "lr": (EvalConfig, "lr")}
"""The ``uavswarm`` options (by argparse name) that stand for a scenario key: ``--episodes``
is ``[eval] episodes`` for one command, so it has that key's bounds.  Every seed setting has the
same bounds, so ``--seed`` (the [train], [eval] or [study] seed, by command) is checked as one."""


def check_options(options: Any) -> None:
    """Check the command-line options of :data:`CLI_OPTIONS` that ``options`` (an argparse
    namespace) holds against their keys' rules, before the command reads or writes anything;
    the error names the option."""
    for attr, (section, key) in CLI_OPTIONS.items():
        value = getattr(options, attr, None)
        if value is not None:
            check_value("--" + attr.replace("_", "-"), value, section.rules(key))


# ------------------------------------------------------------------------------ [agents]
AGENT_ROLES = ("collector", "intruder")
"""The roles of ``agents.learners.groups`` (the kinds of agent), in the order of
``uavswarm.swarm_env.AGENT_GROUPS``, the agent groups that name them in the table."""
ROLE_OF_GROUP = dict(zip(AGENT_GROUPS, AGENT_ROLES))
ALL_KEYS = {f"{g}s": g for g in AGENT_GROUPS}
"""``datacollectors`` / ``intruders``: the learner of every agent of that group."""
OPPONENT_KEYS = ("opponents", "test_opponents")


def parse_agents(table: Mapping[str, Any], collectors: int, intruders: int
                 ) -> tuple[dict[str, Any], ...]:
    """``[agents]``: which learner drives which agent, and which agents share parameters
    (``uavswarm train --algo agents``; ``agents.learners.groups``).

    Keys (every value a learner of ``agents.config.GROUP_ALGOS``):

    - ``datacollector_<c>`` / ``intruder_<i>``: the learner of one agent (the env's agent
      names; c < ``[world] collectors``, i < ``[world] intruders``);
    - ``datacollectors`` / ``intruders``: the learner of every agent of the group
      ``datacollector`` / ``intruder`` not named on its own;
    - ``share``: a list of lists of agent names, e.g.
      ``[["datacollector_0", "datacollector_1"]]``:
      each list is one group sharing one φ (agents of one role and one learner, two at
      least, each in one list at most).

    - ``opponents``: a list of collector policies (a built-in collector of ``[study]
      collector``'s list, or a collector checkpoint's path: absolute, else from the working
      folder, else from the repository root) that the intruders meta-learn against
      (``agents.learners.intruders``): each training task is flown by one of them; then the
      collectors have no learner, and every intruder group learns with one of
      ``agents.config.META_ALGOS``; ``uavswarm reproduce`` runs such a scenario
      (``scenarios.reproduce_intruder_meta``);
    - ``test_opponents``: the held-out collector policies of that meta-test (at least one,
      none of them in ``opponents``).

    Every other agent is a group of its own (independent per-agent learning).  Every
    collector needs a learner (unless ``opponents`` plays them); an intruder with none walks
    randomly.  Returns the groups, collectors first, each ``{"name", "algo", "role",
    "indices"}`` (a shared group is named by its agents joined with '+'); an empty table
    gives ``()``.  Errors name the key and the value."""
    if not table:
        return ()
    fixed = bool(parse_opponents(table)[0])
    algo = _agent_algos(table, dict(zip(AGENT_GROUPS, (collectors, intruders))), fixed)
    shared = _shared_groups(table.get("share", []), algo)
    groups, placed = [], set()
    for name in algo:
        if name in placed:
            continue
        members = next((s for s in shared if name in s), [name])
        placed.update(members)
        groups.append({"name": "+".join(members), "algo": algo[name],
                       "role": ROLE_OF_GROUP[name.rsplit("_", 1)[0]],
                       "indices": [int(m.rsplit("_", 1)[1]) for m in members]})
    return tuple(groups)


def parse_opponents(table: Mapping[str, Any]) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """``[agents]`` ``opponents`` and ``test_opponents`` (see :func:`parse_agents`), checked:
    lists of distinct built-in collector names or ``.pt`` paths, the held-out ones disjoint
    from the training pool, given together or not at all; ``((), ())`` without them."""
    out = []
    for key in OPPONENT_KEYS:
        v = table.get(key, [])
        if not isinstance(v, list) or not all(isinstance(e, str) for e in v):
            raise ConfigError(f"{key} must be a list of collector policies (names or .pt "
                              f"paths), got {v!r}")
        bad = [e for e in v if e not in COLLECTORS and not e.endswith(".pt")]
        if bad or len(set(v)) != len(v):
            raise ConfigError(f"{key} = {v!r}: each entry once, a built-in collector "
                              f"({', '.join(COLLECTORS)}) or a checkpoint path ending in .pt"
                              + (f"; not {bad}" if bad else ""))
        out.append(tuple(v))
    train, test = out
    if bool(train) != bool(test):
        raise ConfigError(f"opponents = {list(train)!r} and test_opponents = {list(test)!r}: "
                          "intruders meta-learning need both (a training pool and a held-out "
                          "collector)")
    seen = sorted(set(train) & set(test))
    if seen:
        raise ConfigError(f"test_opponents {seen} are in opponents too: the meta-test's "
                          "collectors must be unseen in training")
    return train, test


def _agent_algos(table: Mapping[str, Any], counts: Mapping[str, int], fixed: bool = False
                 ) -> dict[str, str]:
    """``{agent name: learner}`` for every agent the table gives one, collectors first;
    ``fixed``: opponents play the collectors (none may have a learner, intruders
    meta-learn)."""
    names = [f"{g}_{i}" for g in AGENT_GROUPS for i in range(counts[g])]
    for key, value in table.items():
        if key in ("share", *OPPONENT_KEYS):
            continue
        if key not in names and key not in ALL_KEYS:
            new = renamed(key) or ("datacollectors" if key == "collectors" else None)
            hint = f" (did you mean {new!r}?)" if new else ""
            raise ConfigError(f"unknown agent {key!r}{hint}; this world's agents: "
                              f"{', '.join(names)} (and the keys {', '.join(ALL_KEYS)}, share)")
        if not isinstance(value, str) or value not in GROUP_ALGOS:
            raise ConfigError(f"{key} = {value!r}: the learner must be one of "
                              f"{', '.join(GROUP_ALGOS)}")
    if "intruders" in table and not counts[INTRUDER_GROUP]:
        raise ConfigError(f"intruders = {table['intruders']!r}, but [world] intruders = 0")
    out = {n: table.get(n, table.get(n.rsplit("_", 1)[0] + "s")) for n in names}
    if fixed:
        return _meta_intruders(out)
    missing = [n for n in names if n.startswith(COLLECTOR_GROUP) and out[n] is None]
    if missing:
        raise ConfigError(f"{', '.join(missing)} has no learner: every collector needs one "
                          f"(e.g. {missing[0]} = \"fomaml\", or datacollectors = \"fomaml\")")
    return {n: a for n, a in out.items() if a is not None}


def _meta_intruders(algo: Mapping[str, str | None]) -> dict[str, str]:
    """The learners of a table with ``opponents``: none for a collector, one of
    ``META_ALGOS`` for every intruder that has one, at least one such intruder."""
    given = {n: a for n, a in algo.items() if a is not None}
    taken = [n for n in given if n.startswith(COLLECTOR_GROUP)]
    if taken:
        raise ConfigError(f"{', '.join(taken)} = {given[taken[0]]!r}: with opponents the "
                          "collectors are the opponents' policies and have no learner")
    bad = {n: a for n, a in given.items() if a not in META_ALGOS}
    if bad or not given:
        raise ConfigError(f"intruders meta-learning against opponents need a learner of "
                          f"{', '.join(META_ALGOS)} (e.g. intruders = \"fomaml\"), got "
                          f"{bad or 'none'}")
    return given


def _shared_groups(share: Any, algo: Mapping[str, str]) -> list[list[str]]:
    """The ``share`` lists, checked: known agents with a learner, one role and one learner
    per list, two agents at least, no agent twice."""
    if not isinstance(share, list) or not all(isinstance(s, list) for s in share):
        raise ConfigError(f"share must be a list of lists of agent names, e.g. "
                          f"[[\"datacollector_0\", \"datacollector_1\"]], got {share!r}")
    seen: set[str] = set()
    for s in share:
        bad = [n for k, n in enumerate(s)
               if not isinstance(n, str) or n not in algo or n in seen or n in s[:k]]
        if bad or len(s) < 2:
            new = [renamed(n) for n in bad if renamed(n)]
            hint = f"; did you mean {new[0]!r}?" if new else ""
            raise ConfigError(f"share {s!r}: {bad or 'two agents at least'} (an agent of this "
                              f"world with a learner, in one share list at most){hint}")
        seen.update(s)
        kinds = {(n.rsplit("_", 1)[0], algo[n]) for n in s}
        if len(kinds) > 1:
            raise ConfigError(f"share {s!r}: agents sharing parameters need one role and one "
                              f"learner, got {sorted(kinds)}")
    return share


# ------------------------------------------------------------------------------ [matrix]
MATRIX_FACTORS = ("sensing_range", "intruders", "intruder_step")
MATRIX_KEYS = ("factor", "values", "tasks", "episodes", "seeds", "baseline", "collectors",
               "intruder_policies")
MATRIX_RENAMED = {"intruders": "intruder_policies"}
"""``[matrix]`` keys with a new name (``{old: new}``): refused in a scenario file, read under
the new name from a stored scenario (``scenarios.scenario.upgrade_stored``)."""
MATRIX_METRICS = {"collision_rate": "cause_collision", "data_collected": "data_collected",
           "success_rate": "success_rate"}


@dataclass(frozen=True)
class Matrix:
    """The ``[matrix]`` table of ``uavswarm matrix``, checked (``scenarios.matrix`` describes
    every key)."""

    factor: str
    values: tuple
    tasks: int
    episodes: int
    seeds: tuple[int, ...]
    baseline: str
    collectors: dict[str, tuple[str, ...]]
    intruder_policies: dict[str, tuple[str, ...]]


def _matrix_members(table: Any, key: str) -> dict[str, tuple[str, ...]]:
    if not isinstance(table, Mapping) or not table:
        raise ConfigError(f"[matrix.{key}] must be a table of label = [entries], e.g. "
                          f'"avoider" = ["avoider"]')
    out = {}
    for label, v in table.items():
        if isinstance(v, str):
            v = [v]
        if not isinstance(v, list) or not v or not all(isinstance(e, str) for e in v):
            raise ConfigError(f"[matrix.{key}] {label!r} = {v!r}: a list of entries")
        out[str(label)] = tuple(v)
    return out


def _matrix_int(raw: Mapping, key: str, default: int) -> int:
    v = raw.get(key, default)
    if isinstance(v, bool) or not isinstance(v, int) or v < 1:
        raise ConfigError(f"[matrix] {key} must be a positive integer, got {v!r}")
    return v


def parse_matrix(raw: Mapping[str, Any]) -> Matrix:
    """``[matrix]`` checked; every error names the key and the value."""
    if not raw:
        raise ConfigError("the scenario has no [matrix] table (see scenarios.matrix, e.g. the "
                          "adversary_matrix scenario)")
    check_keys(raw, MATRIX_KEYS, "[matrix]", MATRIX_RENAMED)
    factor = raw.get("factor")
    if factor not in MATRIX_FACTORS:
        raise ConfigError(f"[matrix] factor must be one of {', '.join(MATRIX_FACTORS)}, got "
                          f"{factor!r}")
    values = raw.get("values")
    if not isinstance(values, list) or not values:
        raise ConfigError(f"[matrix] values must be a list of {factor} values, got {values!r}")
    seeds = raw.get("seeds", [0])
    if not isinstance(seeds, list) or not seeds or not all(
            isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in seeds):
        raise ConfigError(f"[matrix] seeds must be a list of seeds >= 0, got {seeds!r}")
    m = Matrix(factor, tuple(values), _matrix_int(raw, "tasks", 50),
               _matrix_int(raw, "episodes", 10), tuple(seeds),
               str(raw.get("baseline", "random walk")),
               _matrix_members(raw.get("collectors"), "collectors"),
               _matrix_members(raw.get("intruder_policies"), "intruder_policies"))
    for v in m.values:  # each a valid value of the factor (the world's own checks)
        try:
            WorldConfig().replace(**{factor: v})
        except ConfigError as e:
            raise ConfigError(f"[matrix] values: {factor} = {v!r}: {e}") from None
    if m.baseline not in m.intruder_policies:
        raise ConfigError(f"[matrix] baseline = {m.baseline!r} is not a column of "
                          f"[matrix.intruder_policies] ({', '.join(m.intruder_policies)})")
    return m
