"""Scenario files: one TOML file holds a world, its task sets and the whole protocol run on it.

A scenario is looked up by name (a file packaged in ``scenarios/``: ``paper``, ``dense_traffic``,
``large_area``, ``varying_channel``, ``pursuing_intruders``) or by path.  Its tables:

=====================  =========================================================================
table                  keys
=====================  =========================================================================
top level              ``name`` (letters, digits, ``_.-``: it names the run folders
                       ``runs/<name>/...``), ``description``, ``extends`` (a scenario name or
                       a path, relative to this file, whose tables this file overrides key by
                       key)
``[world]``            every ``uavswarm.WorldConfig`` field (Table I; validated there)
``[tasks]``            ``n_train``, ``n_validation``, ``n_eval``, ``seed`` (:class:`TasksConfig`)
``[train]``            every ``agents.config.TrainConfig`` field except ``algo`` (chosen on the
                       command line) and ``loss``, plus the run's own keys (:class:`RunConfig`)
``[train.loss]``       the eq. (6) options of training (``agents.config.LossConfig``)
``[eval]``             the Table II protocol (:class:`EvalConfig`)
``[study]``            the collision study's sweep lists (:class:`StudyConfig`)
``[agents]``           per-agent learners for ``--algo agents``: ``datacollector_<c>``,
                       ``intruder_<i>``, ``datacollectors``, ``intruders`` (a learner each) and
                       ``share`` (lists of agents sharing one φ); see
                       :func:`scenarios.sections.parse_agents`
``[adversary]``        adversarial intruder training beside ``[agents] opponents``: the shaped
                       pursuit reward, the centralised critic, the speed curriculum and the
                       league (``agents.adversary_config.AdversaryConfig``;
                       ``scenarios.reproduce_adversary``)
``[matrix]``           the collision study matrix of ``uavswarm matrix``: collectors ×
                       intruder policies × one factor (``scenarios.matrix``)
``[reproduce.NAME]``   a preset: tables of overrides that ``--preset NAME`` applies
=====================  =========================================================================

An unknown table or key is an error that lists the known ones; a bad value is an error that
names the field and the value.  ``--set table.key=value`` overrides one key after the file (and
after a preset; ``--set train.loss.entropy_coef=5`` for a subtable); the value is read as a TOML
literal (``5``, ``2.5``, ``true``, ``[1, 2]``, ``"swept"``), and a bare word that is no TOML
literal is taken as a string (``swept``).

The section dataclasses live in :mod:`scenarios.sections`; this module resolves, merges and
validates the files, and reading one imports no torch.
"""

from __future__ import annotations

import copy
import dataclasses
import re
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w

from agents.adversary_config import AdversaryConfig
from agents.config import ALGOS, LossConfig, TrainConfig, check_training_world
from uavswarm.config import ConfigError, WorldConfig, check_keys, plain, read_toml
from uavswarm.tasks import Task, TaskSampler

from .sections import (
    MATRIX_RENAMED,
    TASK_SETS,
    EvalConfig,
    RunConfig,
    StudyConfig,
    TasksConfig,
    parse_agents,
    parse_matrix,
)

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = ["PACKAGE_DIR", "TABLES", "TASK_SETS", "TRAIN_ALGOS", "EvalConfig", "RunConfig",
           "Scenario", "ScenarioError", "StudyConfig", "TasksConfig", "apply_override",
           "dump_toml", "load_scenario", "merge", "packaged_scenarios", "parse_override",
           "read_raw", "resolve", "upgrade_stored"]

PACKAGE_DIR = Path(__file__).resolve().parent
"""Where the packaged scenario files are (package data beside this module; not read through
``importlib.resources``, which fails for a namespace-mapped editable install)."""
TABLES = ("world", "tasks", "train", "eval", "study", "agents", "adversary", "matrix",
          "reproduce")
TOP_KEYS = ("name", "description", "extends")
NAME_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,99}")
"""What a scenario ``name`` may be: it becomes a folder of ``runs/`` (the default ``--out``), so
one path component, no separator, no leading dot, no ``..``, at most 100 characters."""
TRAIN_ALGOS = ALGOS
"""What ``uavswarm train --algo`` accepts (``agents.config.ALGOS``, under the CLI's name)."""
PRESET_OF = {"paper_avoid_ego": "paper_avoid --preset ego",
             "paper_avoid_cpa": "paper_avoid --preset cpa",
             "paper_avoid_safe": "paper_avoid"}
"""Scenario names whose design is a preset of another scenario: the error names the preset."""


class ScenarioError(ConfigError):
    """A scenario cannot be found or read, or holds an unknown key or a bad value."""


# ------------------------------------------------------------------------------ scenario
@dataclass(frozen=True)
class Scenario:
    """A resolved scenario: every table validated.

    Attributes:
        name, description: from the file.
        source: where it was read from.
        world: the world (``[world]``).
        tasks: the task sets (``[tasks]``).
        train: the ``TrainConfig`` keys of ``[train]`` as written (``algo`` is chosen per run;
            ``loss`` is the ``[train.loss]`` table).
        run: the run's keys of ``[train]``.
        eval: the Table II protocol.
        study: the collision study.
        presets: ``[reproduce.NAME]`` override tables, by name.
        preset: the preset applied, or ``None``.
        agents: the ``[agents]`` table as written (checked; ``agent_groups()`` reads it).
        adversary: the ``[adversary]`` table as written (checked; ``adversary_config()``
            reads it; empty: the scenario has none).
        matrix: the ``[matrix]`` table as written (checked, ``scenarios.sections.parse_matrix``).
    """

    name: str
    description: str
    source: str
    world: WorldConfig
    tasks: TasksConfig
    train: Mapping[str, Any]
    run: RunConfig
    eval: EvalConfig
    study: StudyConfig
    presets: Mapping[str, Any]
    preset: str | None = None
    agents: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    adversary: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    matrix: Mapping[str, Any] = dataclasses.field(default_factory=dict)

    @classmethod
    def from_dict(cls, raw: Mapping[str, Any], source: str = "<dict>",
                  preset: str | None = None) -> Scenario:
        """Validate a scenario's tables; errors are prefixed with the table that holds them."""
        _check_top_level(raw)
        world = _in_table("world", lambda: WorldConfig.from_dict(raw.get("world", {})))
        tasks = _in_table("tasks", lambda: TasksConfig.from_dict(raw.get("tasks", {})))
        train, run = _in_table("train", lambda: _split_train(raw.get("train", {})))
        ev = _in_table("eval", lambda: EvalConfig.from_dict(raw.get("eval", {})))
        _in_table("train", lambda: _check_training(world, train, ev, "adversary" in raw))
        study = _in_table("study", lambda: StudyConfig.from_dict(raw.get("study", {})))
        agents = dict(raw.get("agents", {}))
        _in_table("agents", lambda: parse_agents(agents, world.collectors, world.intruders))
        adversary = dict(raw.get("adversary", {}))
        _in_table("adversary", lambda: _adversary_table(adversary, agents))
        matrix = dict(raw.get("matrix", {}))
        if matrix:
            _in_table("matrix", lambda: parse_matrix(matrix))
        presets = dict(raw.get("reproduce", {}))
        for pname, ptable in presets.items():
            _check_preset(pname, ptable)
        return cls(name=raw.get("name", _name_of(source)),
                   description=str(raw.get("description", "")), source=source, world=world,
                   tasks=tasks, train=train, run=run, eval=ev, study=study,
                   presets=presets, preset=preset, agents=agents, adversary=adversary,
                   matrix=matrix)

    def train_config(self, algo: str, seed: int | None = None, **changes: Any) -> TrainConfig:
        """The ``agents.config.TrainConfig`` of one run of ``algo``."""
        d = dict(self.train)
        d.update(changes)
        if seed is not None:
            d["seed"] = seed
        return _train_config(d, algo)

    def loss_config(self) -> LossConfig:
        """The loss of every adaptation on this scenario (``[eval] adapt_loss``): the
        ``[train.loss]`` options (γ, reward-to-go, baseline, entropy) for 'train', eq. (6) as
        the paper writes it for 'paper'; with ``[eval] adapt_collision_coef`` > 0 the
        collision head's term too."""
        train = self.train_config("fomaml").loss
        loss = LossConfig() if self.eval.adapt_loss == "paper" else train
        if self.eval.adapt_collision_coef:
            loss = loss.replace(collision_coef=self.eval.adapt_collision_coef,
                                collision_label=train.collision_label)
        return loss

    def adapt_paths(self) -> str | None:
        """``[eval] adapt_intruder_paths`` for ``agents.adapt.evaluate`` (``None``: the
        world's)."""
        paths = self.eval.adapt_intruder_paths
        return None if paths == "world" else paths

    def agent_groups(self) -> tuple[dict[str, Any], ...]:
        """The groups of per-agent learners that ``[agents]`` gives (``()`` without one)."""
        return parse_agents(self.agents, self.world.collectors, self.world.intruders)

    def adversary_config(self) -> AdversaryConfig:
        """The ``[adversary]`` settings (``AdversaryConfig()`` without the table)."""
        return AdversaryConfig.from_dict(self.adversary)

    def replace(self, **changes: Any) -> Scenario:
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """The resolved tables (no presets: the applied one is already in), loadable again."""
        world = {k: v for k, v in self.world.to_dict().items() if v is not None}
        train = {**plain(self.train), **self.run.to_dict()}
        doc = {"name": self.name, "description": self.description, "world": world,
               "tasks": self.tasks.to_dict(), "train": train, "eval": self.eval.to_dict(),
               "study": self.study.to_dict()}
        if self.agents:
            doc["agents"] = plain(self.agents)
        if self.adversary:
            doc["adversary"] = plain(self.adversary)
        if self.matrix:
            doc["matrix"] = plain(self.matrix)
        return doc

    def task_sets(self, world: WorldConfig | None = None) -> dict[str, list[Task]]:
        """The scenario's task sets (see :data:`TASK_SETS`), reproducible from ``[tasks] seed``.

        ``figure`` holds Task I and Task II of Figs. 3–4: two tasks of the task distribution
        that differ visibly (another number of GNs, cluster centres at least L/3 apart)."""
        return {name: self.task_set(name, world=world) for name in TASK_SETS}

    def task_set(self, name: str, n: int | None = None, world: WorldConfig | None = None
                 ) -> list[Task]:
        """One task set; ``n`` overrides its size (a set is drawn from its own stream in
        order, so the first tasks of a larger set are the smaller set)."""
        if name not in TASK_SETS:
            raise ConfigError(f"unknown task set {name!r}; known: {', '.join(TASK_SETS)}")
        sampler = TaskSampler(world or self.world)
        key = TASK_SETS.index(name)
        rng = np.random.default_rng(np.random.SeedSequence(self.tasks.seed, spawn_key=(key,)))
        if name != "figure":
            size = getattr(self.tasks, f"n_{name}") if n is None else n
            return sampler.sample(size, rng)
        cands = sampler.sample(32, rng)
        first, L = cands[0], sampler.cfg.area_size
        second = next((t for t in cands[1:] if t.n_gns != first.n_gns and np.linalg.norm(
            t.cluster_center - first.cluster_center) >= L / 3), cands[1])
        return [first, second]


def _adversary_table(table: Mapping[str, Any], agents: Mapping[str, Any]) -> AdversaryConfig:
    """``[adversary]`` checked: its keys and values, and the ``[agents] opponents`` it trains
    against."""
    adv = AdversaryConfig.from_dict(table)
    if table and not agents.get("opponents"):
        raise ConfigError("[adversary] trains intruders against a pool of collectors: give "
                          "[agents] opponents and test_opponents (e.g. the "
                          "pursuing_adversary scenario)")
    return adv


def _check_top_level(raw: Mapping[str, Any]) -> None:
    check_keys(raw, TOP_KEYS + TABLES, "the scenario's top level")
    for t in TABLES:
        if t in raw and not isinstance(raw[t], Mapping):
            raise ConfigError(f"[{t}] must be a table, got {raw[t]!r}")
    for key in ("name", "description"):
        if key in raw and not isinstance(raw[key], str):
            raise ConfigError(f"{key} must be a string, got {raw[key]!r}")
    name = raw.get("name")
    if name is not None and not _is_safe_name(name):
        raise ConfigError(f"name must be letters, digits and '_.-' (not first), without '..', "
                          f"at most 100 characters (it names the folder runs/<name>), "
                          f"got {name!r}")


def _is_safe_name(name: str) -> bool:
    return NAME_PATTERN.fullmatch(name) is not None and ".." not in name


def _name_of(source: str) -> str:
    """The name of a scenario whose file gives none: its file name, with every character
    that a ``name`` may not hold replaced by '_' and none of '_.-' first (so that it is a safe
    folder name too), or 'scenario' when nothing is left."""
    stem = re.sub(r"[^A-Za-z0-9_.-]", "_", Path(source).stem).replace("..", "__")
    return stem.lstrip("_.-")[:100] or "scenario"


def _check_preset(name: str, table: Any) -> None:
    """A ``[reproduce.NAME]`` preset holds tables named like the scenario's own."""
    check_keys(table, [t for t in TABLES if t != "reproduce"], f"[reproduce.{name}]")


def _split_train(table: Mapping[str, Any]) -> tuple[dict[str, Any], RunConfig]:
    """``[train]`` as the learner's keys (validated as a ``TrainConfig``) and the run's."""
    if "algo" in table:
        raise ConfigError("[train] algo is chosen on the command line (--algo), not in the "
                          "scenario file")
    moved = sorted(set(table) & set(LossConfig.known_keys()))
    if moved:
        raise ConfigError(f"[train] {', '.join(moved)}: the loss options are in [train.loss] "
                          f"(e.g. --set train.loss.{moved[0]}=...), got {moved[0]} = "
                          f"{table[moved[0]]!r} in [train]")
    learner_keys = set(TrainConfig.known_keys()) - {"algo"}
    run_keys = set(RunConfig.known_keys())
    check_keys(table, sorted(learner_keys | run_keys), "[train]", TrainConfig.RENAMED)
    run = RunConfig.from_dict({k: v for k, v in table.items() if k in run_keys})
    train = {k: v for k, v in table.items() if k in learner_keys}
    _train_config(train, "fomaml")
    return train, run


def _check_training(world: WorldConfig, train: Mapping[str, Any], ev: EvalConfig,
                    adversary: bool = False) -> None:
    """The rules between ``[train]`` and the other tables: the training world is a valid world
    (``agents.config.check_training_world``: e.g. no team reward with one collector), and the
    collectors' centralised critic stays out of adaptation (``[eval] adapt_loss = "train"``
    would adapt with it, and a collector adapts from its own rows).  With an ``[adversary]``
    table ``[train]`` trains the intruders, whose meta-test adaptation to a collector is the
    adversary's own learning and keeps its critic (``agents.learners.adversary``)."""
    tc = _train_config(train, "fomaml")
    check_training_world(world, tc)
    if tc.loss.value_baseline == "critic" and ev.adapt_loss == "train" and not adversary:
        raise ConfigError("loss.value_baseline = 'critic' is a centralised critic for training "
                          "only, and [eval] adapt_loss = 'train' would adapt with it: set "
                          "adapt_loss = \"paper\" (each agent adapts from its own rows)")


def _train_config(d: Mapping[str, Any], algo: str) -> TrainConfig:
    return TrainConfig.from_dict({**d, "algo": algo})


def _in_table(table: str, build: Callable[[], Any]) -> Any:
    try:
        return build()
    except ConfigError as e:
        msg = str(e)
        if not msg.startswith("["):
            msg = f"[{table}] {msg}"
        raise ScenarioError(msg) from None


# ------------------------------------------------------------------------------ loading
def packaged_scenarios() -> list[str]:
    """Names of the scenario files shipped in the ``scenarios`` package."""
    return sorted(p.stem for p in PACKAGE_DIR.glob("*.toml"))


def resolve(ref: str | Path, relative_to: Path | None = None) -> Path:
    """A scenario reference as a file path: a name (``paper``) is a packaged file, anything that
    looks like a path (``.toml`` suffix or a slash) is a file, relative to ``relative_to`` first
    (the file that ``extends`` it) and then to the working directory."""
    ref_s = str(ref)
    if not (ref_s.endswith(".toml") or "/" in ref_s or "\\" in ref_s):
        packaged = PACKAGE_DIR / f"{ref_s}.toml"
        if ref_s and packaged.is_file():
            return packaged
        if Path(ref_s).is_file():
            return Path(ref_s)
        if ref_s in PRESET_OF:
            raise ScenarioError(f"unknown scenario {ref_s!r}: its design is now "
                                f"`{PRESET_OF[ref_s]}`")
        raise ScenarioError(f"unknown scenario {ref_s!r}; packaged scenarios: "
                            f"{', '.join(packaged_scenarios())} (or give a path to a .toml file)")
    candidates = ([relative_to / ref_s] if relative_to is not None else []) + [Path(ref_s)]
    for c in candidates:
        if c.is_file():
            return c
    if any(c.exists() for c in candidates):
        raise ScenarioError(f"scenario {ref_s!r} is not a file")
    raise ScenarioError(f"scenario file {ref_s!r} not found")


def read_raw(ref: str | Path, _seen: tuple[Path, ...] = (), _rel: Path | None = None) -> dict:
    """The tables of a scenario file, with ``extends`` resolved (a parent's tables merged under
    the child's, key by key).  The parent's ``name`` is not inherited: a child that gives none
    is named after its own file (its runs must not go to, or resume, the parent's folders)."""
    path = resolve(ref, _rel)
    real = path.resolve()
    if real in _seen:
        raise ScenarioError(f"scenario {path} extends itself (cycle: "
                            f"{' -> '.join(str(p) for p in (*_seen, real))})")
    try:
        raw = read_toml(path, "scenario ", ScenarioError)
    except OSError as e:
        raise ScenarioError(f"cannot read scenario {path}: {e.strerror}") from None
    parent = raw.pop("extends", None)
    if parent is None:
        return raw
    if not isinstance(parent, str):
        raise ScenarioError(f"{path}: extends must be a scenario name or path, got {parent!r}")
    base = read_raw(parent, (*_seen, real), path.parent)
    base.pop("name", None)
    return merge(base, raw)


def merge(base: Mapping[str, Any], over: Mapping[str, Any]) -> dict:
    """``over`` on top of ``base``, tables merged recursively, other values replaced."""
    out = copy.deepcopy(dict(base))
    for k, v in over.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), Mapping):
            out[k] = merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def parse_override(text: str) -> tuple[list[str], Any]:
    """``"world.intruders=5"`` → ``(["world", "intruders"], 5)``; the value is a TOML literal,
    or the bare text when it is none (``collision_check=endpoint``)."""
    if "=" not in text:
        raise ScenarioError(f"--set {text!r}: expected TABLE.KEY=VALUE, e.g. world.intruders=5")
    key, value = text.split("=", 1)
    parts = [p.strip() for p in key.strip().split(".")]
    if len(parts) < 2 or not all(parts):
        raise ScenarioError(f"--set {text!r}: expected TABLE.KEY=VALUE with TABLE one of "
                            f"{', '.join(TABLES)}")
    if parts[0] not in TABLES:
        raise ScenarioError(f"--set {text!r}: unknown table [{parts[0]}]; known tables: "
                            f"{', '.join(TABLES)}")
    value = value.strip()
    try:
        parsed = tomllib.loads(f"v = {value}")["v"]
    except tomllib.TOMLDecodeError:
        parsed = value
    return parts, parsed


def apply_override(raw: dict, parts: Sequence[str], value: Any) -> None:
    node = raw
    for i, p in enumerate(parts[:-1]):
        nxt = node.setdefault(p, {})
        if not isinstance(nxt, dict):
            raise ScenarioError(f"--set {'.'.join(parts)}: {'.'.join(parts[:i + 1])} is not a "
                                "table")
        node = nxt
    node[parts[-1]] = value


def load_scenario(ref: str | Path, overrides: Sequence[str] = (),
                  preset: str | None = None) -> Scenario:
    """Load a scenario by packaged name or path, apply ``preset`` (``[reproduce.NAME]``) and
    then the ``--set`` overrides (``TABLE.KEY=VALUE``)."""
    raw = read_raw(ref)
    path = resolve(ref)
    packaged = path.resolve().parent == PACKAGE_DIR
    source, label = str(path), (f"'{path.stem}'" if packaged else str(path))
    sets = [parse_override(o) for o in overrides]
    for parts, value in sets:  # preset edits first, so that the preset sees them
        if parts[0] == "reproduce":
            apply_override(raw, parts, value)
    if preset is not None:
        raw = merge(raw, _preset_table(raw, preset, label))
    for parts, value in sets:
        if parts[0] != "reproduce":
            apply_override(raw, parts, value)
    try:
        return Scenario.from_dict(raw, source=source, preset=preset)
    except ConfigError as e:
        raise ScenarioError(f"scenario {label}: {e}") from None


def _preset_table(raw: Mapping[str, Any], preset: str, label: str) -> Mapping[str, Any]:
    """The override tables of ``[reproduce.PRESET]``, checked."""
    presets = raw.get("reproduce", {})
    if not isinstance(presets, Mapping) or preset not in presets:
        known = sorted(presets) if isinstance(presets, Mapping) else []
        raise ScenarioError(f"scenario {label} has no preset {preset!r}; known presets: "
                            f"{', '.join(known) or 'none'}")
    if not isinstance(presets[preset], Mapping):
        raise ScenarioError(f"[reproduce.{preset}] must be a table of tables")
    _in_table(f"reproduce.{preset}", lambda: _check_preset(preset, presets[preset]))
    return presets[preset]


def upgrade_stored(raw: Mapping[str, Any]) -> dict[str, Any]:
    """A scenario's tables as a run stored them (``Scenario.to_dict()`` in a checkpoint), with
    the keys that have a new name (``RENAMED`` of ``[world]``, ``[train]``, ``[study]``'s
    settings, ``MATRIX_RENAMED`` of ``[matrix]``) under it; loading a file or ``--set`` refuses
    the old names instead."""
    out = copy.deepcopy(dict(raw))
    for table, kind in (("world", WorldConfig), ("train", TrainConfig), ("study", StudyConfig)):
        if isinstance(out.get(table), Mapping):
            out[table] = kind.upgraded(out[table])
    if isinstance(out.get("matrix"), Mapping):
        out["matrix"] = {MATRIX_RENAMED.get(k, k): v for k, v in out["matrix"].items()}
    return out


# ------------------------------------------------------------------------------ writing
def dump_toml(doc: Mapping[str, Any]) -> str:
    """A scenario dict (``Scenario.to_dict()``) as TOML text that loads back to it."""
    return tomli_w.dumps(doc)
