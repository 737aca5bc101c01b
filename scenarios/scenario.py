"""Scenario files: one TOML file holds a world, its task sets and the whole protocol run on it.

A scenario is looked up by name (a file packaged in ``scenarios/``: ``paper``, ``dense_traffic``,
``large_area``, ``varying_channel``, ``pursuing_intruders``) or by path.  Its tables:

=====================  =========================================================================
table                  keys
=====================  =========================================================================
top level              ``name``, ``description``, ``extends`` (a scenario name or a path,
                       relative to this file, whose tables this file overrides key by key)
``[world]``            every ``uavswarm.WorldConfig`` field (Table I; validated there)
``[tasks]``            ``n_train``, ``n_validation``, ``n_eval``, ``seed`` (:class:`TasksConfig`)
``[train]``            every ``agents.learners.TrainConfig`` field except ``algo`` (chosen on the
                       command line), plus the run's own keys (:class:`RunConfig`)
``[eval]``             the Table II protocol (:class:`EvalConfig`)
``[study]``            the collision study's sweep lists (:class:`StudyConfig`)
``[reproduce.NAME]``   a preset: tables of overrides that ``--preset NAME`` applies
=====================  =========================================================================

An unknown table or key is an error that lists the known ones; a bad value is an error that
names the field and the value.  ``--set table.key=value`` overrides one key after the file (and
after a preset); the value is read as a TOML literal (``5``, ``2.5``, ``true``, ``[1, 2]``,
``"swept"``), and a bare word that is no TOML literal is taken as a string (``swept``).
"""

from __future__ import annotations

import copy
import dataclasses
import math
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from uavswarm.config import ConfigError, WorldConfig
from uavswarm.tasks import Task, TaskSampler

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

PACKAGE_DIR = Path(__file__).resolve().parent
"""Where the packaged scenario files are (package data beside this module; not read through
``importlib.resources``, which fails for a namespace-mapped editable install)."""
TABLES = ("world", "tasks", "train", "eval", "study", "reproduce")
TOP_KEYS = ("name", "description", "extends")
ALGOS = ("fomaml", "joint", "joint-center", "vanilla", "maml", "reptile", "pursuit")
TRAIN_ALGOS = ALGOS
"""What ``uavswarm train --algo`` accepts: the learners, 'pursuit' among them (a collector and
the intruders learning side by side, ``agents.multiagent``)."""
TASK_SETS = ("train", "validation", "eval", "figure")
"""Task sets of a scenario, each drawn from its own child stream of ``[tasks] seed``; ``figure``
holds Task I and Task II of Figs. 3–4."""
COLLECTORS = ("straight", "random")
INTRUDER_POLICIES = ("random_walk", "pursuer", "learned")
ADAPT_LOSSES = ("train", "paper")


class ScenarioError(ConfigError):
    """A scenario cannot be found or read, or holds an unknown key or a bad value."""


# ------------------------------------------------------------------------------ sections
@dataclass(frozen=True)
class TasksConfig:
    """``[tasks]``: how many tasks each set holds, and the seed every set derives from."""

    n_train: int = 100
    """Training tasks (meta-DRL and joint learning draw their batches from them). §V.A"""
    n_validation: int = 50
    """Unseen tasks of the validation curve (Fig. 2). §V.B"""
    n_eval: int = 200
    """Newly generated tasks of Table II. §V.B"""
    seed: int = 0
    """Seed of every task set (train, validation, eval, Task I/II), independent streams."""

    def check(self) -> None:
        _at_least(self, ("n_train", "n_validation", "n_eval"), 1)
        _at_least(self, ("seed",), 0)


@dataclass(frozen=True)
class RunConfig:
    """The ``[train]`` keys that belong to the run, not to the learner."""

    iterations: int = 1000
    """Meta-iterations (steps of the learner) of every method but vanilla DRL. **Assumed**."""
    vanilla_iterations: int = 500
    """Updates of vanilla DRL on Task I ("until convergence"). **Assumed**."""
    checkpoint_every: int = 50
    """Iterations between checkpoints (one is also written at the end and on Ctrl-C)."""
    validate_every: int = 100
    """Iterations between validations (Fig. 2: every 100). Validation also runs at 0 and last."""
    validation_updates: int = 20
    """Adaptation updates of φ on each validation task (Fig. 2: 20)."""
    validation_episodes: int = 20
    """Episodes per validation update."""
    validation_lr: float = 0.02
    """Adaptation learning rate of the validation (α)."""

    def check(self) -> None:
        _at_least(self, ("iterations", "vanilla_iterations", "checkpoint_every",
                         "validate_every", "validation_episodes"), 1)
        _at_least(self, ("validation_updates",), 0)
        _at_least(self, ("validation_lr",), 0)

    def iterations_for(self, algo: str) -> int:
        return self.vanilla_iterations if algo == "vanilla" else self.iterations


@dataclass(frozen=True)
class EvalConfig:
    """``[eval]``: the Table II protocol (SPEC §5): per unseen task, adapt ``updates`` updates of
    ``episodes`` episodes from the initialisation, then measure ``eval_episodes`` fresh ones."""

    updates: int = 20
    episodes: int = 20
    lr: float = 0.02
    eval_episodes: int = 20
    greedy: bool = True
    seed: int = 0
    adapt_loss: str = "train"
    """The loss of every adaptation (Table II, Figs. 3–4, the Fig. 2 validation): 'train' (the
    ``[train]`` loss options: γ, reward-to-go, baseline, entropy bonus) or 'paper' (eq. 6 as
    written, γ = 0.9 of Table I, no baseline, no entropy bonus), so that a model trained with a
    regularised loss is still adapted the paper's way."""

    def check(self) -> None:
        _at_least(self, ("episodes", "eval_episodes"), 1)
        _at_least(self, ("updates", "seed"), 0)
        _at_least(self, ("lr",), 0)
        if self.adapt_loss not in ADAPT_LOSSES:
            raise ConfigError(f"adapt_loss must be one of {ADAPT_LOSSES}, "
                              f"got {self.adapt_loss!r}")


@dataclass(frozen=True)
class StudyConfig:
    """``[study]``: the collision study sweeps one factor at a time around ``[world]``."""

    intruders: tuple[int, ...] = (0, 1, 3, 5, 8)
    intruder_step: tuple[float, ...] = (2.5, 5.0, 10.0)
    sensing_range: tuple[float, ...] = (5.0, 10.0, 20.0)
    collision_check: tuple[str, ...] = ("swept", "endpoint")
    intruder_policy: tuple[str, ...] = ("random_walk", "pursuer")
    seeds: tuple[int, ...] = (0, 1, 2)
    tasks: int = 20
    """Tasks per seed (drawn from the seed, so each seed sees other tasks)."""
    episodes: int = 20
    """Episodes per task."""
    collector: str = "straight"
    """Built-in collector used without ``--checkpoint``: 'straight' (turns towards the final
    area, never avoids anything) or 'random' (uniform turns)."""
    intruder_checkpoint: str = ""
    """A learned intruder policy (an ``agents.checkpoint`` file); '' for none."""

    def check(self) -> None:
        _at_least(self, ("tasks", "episodes"), 1)
        for name in ("intruders", "seeds"):
            if any(v < 0 for v in getattr(self, name)):
                raise ConfigError(f"{name} must hold non-negative integers, "
                                  f"got {list(getattr(self, name))}")
        for name in ("intruder_step", "sensing_range"):
            if any(v <= 0 for v in getattr(self, name)):
                raise ConfigError(f"{name} must hold positive numbers, "
                                  f"got {list(getattr(self, name))}")
        if not self.seeds:
            raise ConfigError("seeds must hold at least one seed")
        for name, allowed in (("collision_check", ("swept", "endpoint")),
                              ("intruder_policy", INTRUDER_POLICIES)):
            bad = [v for v in getattr(self, name) if v not in allowed]
            if bad:
                raise ConfigError(f"{name} values must be in {allowed}, got {bad}")
        if self.collector not in COLLECTORS:
            raise ConfigError(f"collector must be one of {COLLECTORS}, got {self.collector!r}")


def _at_least(obj: Any, names: Sequence[str], lo: float) -> None:
    for name in names:
        if getattr(obj, name) < lo:
            raise ConfigError(f"{name} must be >= {lo}, got {getattr(obj, name)!r}")


def _section(cls: type, table: Mapping[str, Any], where: str) -> Any:
    """Build a section dataclass from a table: unknown keys, types and ranges checked."""
    known = [f.name for f in fields(cls)]
    _check_keys(table, known, where)
    kwargs = {}
    for f in fields(cls):
        if f.name not in table:
            continue
        kwargs[f.name] = _typed(f.name, table[f.name], f.default)
    obj = cls(**kwargs)
    obj.check()
    return obj


def _typed(name: str, value: Any, default: Any) -> Any:
    """``value`` checked against the type of ``default`` (TOML: int, float, bool, str, list)."""
    if isinstance(default, tuple):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{name} must be a list, got {value!r}")
        return tuple(_typed(name, v, default[0]) for v in value) if default else tuple(value)
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ConfigError(f"{name} must be true or false, got {value!r}")
        return value
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{name} must be an integer, got {value!r}")
        return value
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)) \
                or not math.isfinite(value):
            raise ConfigError(f"{name} must be a finite number, got {value!r}")
        return float(value)
    if isinstance(default, str):
        if not isinstance(value, str):
            raise ConfigError(f"{name} must be a string, got {value!r}")
        return value
    return value  # pragma: no cover


def _check_keys(table: Any, known: Sequence[str], where: str) -> None:
    if not isinstance(table, Mapping):
        raise ConfigError(f"{where} must be a table, got {table!r}")
    unknown = sorted(set(table) - set(known))
    if unknown:
        raise ConfigError(f"unknown key(s) {unknown} in {where}; known keys: "
                          f"{', '.join(sorted(known))}")


def train_config_fields() -> tuple[str, ...]:
    """The ``agents.learners.TrainConfig`` fields (imported lazily: the learners need torch)."""
    from agents.learners import TrainConfig
    return tuple(f.name for f in fields(TrainConfig))


# ------------------------------------------------------------------------------ scenario
@dataclass(frozen=True)
class Scenario:
    """A resolved scenario: every table validated.

    Attributes:
        name, description: from the file.
        source: where it was read from.
        world: the world (``[world]``).
        tasks: the task sets (``[tasks]``).
        train: the ``TrainConfig`` keys of ``[train]`` (``algo`` is chosen per run).
        run: the run's keys of ``[train]``.
        eval: the Table II protocol.
        study: the collision study.
        presets: ``[reproduce.NAME]`` override tables, by name.
        preset: the preset applied, or ``None``.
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

    @classmethod
    def from_dict(cls, raw: Mapping[str, Any], source: str = "<dict>",
                  preset: str | None = None) -> Scenario:
        """Validate a scenario's tables; errors are prefixed with the table that holds them."""
        _check_keys(raw, TOP_KEYS + TABLES, "the scenario's top level")
        for t in TABLES:
            if t in raw and not isinstance(raw[t], Mapping):
                raise ConfigError(f"[{t}] must be a table, got {raw[t]!r}")
        for key in ("name", "description"):
            if key in raw and not isinstance(raw[key], str):
                raise ConfigError(f"{key} must be a string, got {raw[key]!r}")
        world = _in_table("world", lambda: WorldConfig.from_dict(raw.get("world", {})))
        tasks = _in_table("tasks", lambda: _section(TasksConfig, raw.get("tasks", {}), "[tasks]"))
        train_raw = dict(raw.get("train", {}))
        if "algo" in train_raw:
            raise ConfigError("[train] algo is chosen on the command line (--algo), not in the "
                              "scenario file")
        tc_keys = set(train_config_fields()) - {"algo"}
        run_keys = {f.name for f in fields(RunConfig)}
        _check_keys(train_raw, sorted(tc_keys | run_keys), "[train]")
        run = _in_table("train", lambda: _section(
            RunConfig, {k: v for k, v in train_raw.items() if k in run_keys}, "[train]"))
        train = {k: v for k, v in train_raw.items() if k in tc_keys}
        _in_table("train", lambda: _train_config(train, "fomaml"))
        ev = _in_table("eval", lambda: _section(EvalConfig, raw.get("eval", {}), "[eval]"))
        study = _in_table("study", lambda: _section(StudyConfig, raw.get("study", {}),
                                                    "[study]"))
        presets = dict(raw.get("reproduce", {}))
        for pname, ptable in presets.items():
            _check_keys(ptable, [t for t in TABLES if t != "reproduce"],
                        f"[reproduce.{pname}]")
        return cls(name=str(raw.get("name", Path(source).stem)),
                   description=str(raw.get("description", "")), source=source, world=world,
                   tasks=tasks, train=train, run=run, eval=ev, study=study,
                   presets=presets, preset=preset)

    def train_config(self, algo: str, seed: int | None = None, **changes: Any):
        """The ``agents.learners.TrainConfig`` of one run of ``algo``."""
        d = dict(self.train)
        d.update(changes)
        if seed is not None:
            d["seed"] = seed
        return _train_config(d, algo)

    def loss_config(self):
        """The loss of every adaptation on this scenario (``[eval] adapt_loss``): the eq. (6)
        options of ``[train]`` (γ, reward-to-go, baseline, entropy) for 'train', eq. (6) as the
        paper writes it for 'paper'."""
        if self.eval.adapt_loss == "paper":
            from agents.loss import LossConfig
            return LossConfig()
        return self.train_config("fomaml").loss

    def replace(self, **changes: Any) -> Scenario:
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """The resolved tables (no presets: the applied one is already in), loadable again."""
        def plain(obj):
            return {k: (list(v) if isinstance(v, tuple) else v)
                    for k, v in dataclasses.asdict(obj).items()}

        train = {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.train.items()}
        train.update(plain(self.run))
        return {"name": self.name, "description": self.description,
                "world": {k: v for k, v in self.world.to_dict().items() if v is not None},
                "tasks": plain(self.tasks), "train": train, "eval": plain(self.eval),
                "study": plain(self.study)}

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


def _train_config(d: Mapping[str, Any], algo: str):
    from agents.learners import TrainConfig
    d = dict(d)
    if "hidden" in d and isinstance(d["hidden"], list):
        d["hidden"] = tuple(d["hidden"])
    d["algo"] = algo
    try:
        return TrainConfig.from_dict(d)
    except ConfigError:
        raise
    except (TypeError, ValueError) as e:
        raise ConfigError(str(e)) from None


def _in_table(table: str, build):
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
    the child's, key by key)."""
    path = resolve(ref, _rel)
    real = path.resolve()
    if real in _seen:
        raise ScenarioError(f"scenario {path} extends itself (cycle: "
                            f"{' -> '.join(str(p) for p in (*_seen, real))})")
    try:
        with open(path, "rb") as fh:
            raw = tomllib.load(fh)
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(f"scenario {path} is not valid TOML: {e}") from None
    except OSError as e:
        raise ScenarioError(f"cannot read scenario {path}: {e.strerror}") from None
    parent = raw.pop("extends", None)
    if parent is None:
        return raw
    if not isinstance(parent, str):
        raise ScenarioError(f"{path}: extends must be a scenario name or path, got {parent!r}")
    base = read_raw(parent, (*_seen, real), path.parent)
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
        presets = raw.get("reproduce", {})
        if not isinstance(presets, Mapping) or preset not in presets:
            known = sorted(presets) if isinstance(presets, Mapping) else []
            raise ScenarioError(f"scenario {label} has no preset {preset!r}; known presets: "
                                f"{', '.join(known) or 'none'}")
        if not isinstance(presets[preset], Mapping):
            raise ScenarioError(f"[reproduce.{preset}] must be a table of tables")
        _in_table(f"reproduce.{preset}", lambda: _check_keys(
            presets[preset], [t for t in TABLES if t != "reproduce"], f"[reproduce.{preset}]"))
        raw = merge(raw, presets[preset])
    for parts, value in sets:
        if parts[0] != "reproduce":
            apply_override(raw, parts, value)
    try:
        return Scenario.from_dict(raw, source=source, preset=preset)
    except ScenarioError as e:
        raise ScenarioError(f"scenario {label}: {e}") from None
    except ConfigError as e:
        raise ScenarioError(f"scenario {label}: {e}") from None


# ------------------------------------------------------------------------------ writing
def dump_toml(doc: Mapping[str, Any]) -> str:
    """A small TOML writer for scenario dicts (scalars, lists of scalars, nested tables;
    ``None`` values are left out, which means "the default")."""
    lines: list[str] = []

    def scalar(v: Any) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, (int, np.integer)):
            return str(int(v))
        if isinstance(v, (float, np.floating)):
            v = float(v)
            if math.isnan(v):
                return "nan"
            if math.isinf(v):
                return "inf" if v > 0 else "-inf"
            return repr(v)
        if isinstance(v, str):
            return '"' + v.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'
        if isinstance(v, (list, tuple)):
            return "[" + ", ".join(scalar(x) for x in v) + "]"
        raise TypeError(f"cannot write {v!r} as TOML")

    def table(prefix: str, d: Mapping[str, Any]) -> None:
        plain = {k: v for k, v in d.items() if not isinstance(v, Mapping) and v is not None}
        subs = {k: v for k, v in d.items() if isinstance(v, Mapping)}
        if prefix and (plain or not subs):
            lines.append(f"\n[{prefix}]")
        for k, v in plain.items():
            lines.append(f"{k} = {scalar(v)}")
        for k, v in subs.items():
            table(f"{prefix}.{k}" if prefix else k, v)

    table("", doc)
    return "\n".join(lines).lstrip("\n") + "\n"
