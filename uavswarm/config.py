"""The world's parameters as one frozen, validated dataclass, and the one field validator that
every configuration dataclass of the project uses.

Every number of the paper's Table I is a field default here; every value the paper leaves
open is marked **assumed** in its field's docstring (see ``docs/model.md`` §1, §3).  A config is
data: it never changes after construction, it is validated on construction (an error names the
field and the value), and it loads from a TOML table where an unknown key is an error that lists
the known keys.

A field's rules are declared beside it: ``setting(default, ge=..., choices=...)`` stores them in
the field's metadata, and :class:`Settings` (the base of ``WorldConfig``, of
``agents.config.TrainConfig`` and ``LossConfig`` and of the scenario sections) checks every field
with :func:`check_fields` in ``__post_init__``, then calls the class's ``check()`` for the rules
that tie several fields together.

The bounds that no paper value comes near (``MAX_LENGTH``, ``MAX_SNR_FACTOR``, ``MAX_ID_BITS``,
...) are what the world's float32 arithmetic and a 24 GiB machine can hold; each is defined
once below with its reason, stated in its fields' docstrings, and named in the error.
"""

from __future__ import annotations

import dataclasses
import math
import sys
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

COLLISION_CHECKS = ("swept", "endpoint")
INTRUDER_REWARDS = ("none", "avoid", "pursue")
INTRUDER_PATHS = ("per_episode", "per_task")
SENSED_FRAMES = ("absolute", "relative", "ego", "ego_cpa")


class ConfigError(ValueError):
    """A configuration value or key is invalid; the message names it."""


# ------------------------------------------------------------------------------ limits
# The core steps the world in float32 (largest finite value 3.4e38) and marks a UAV or a GN as
# "infinitely far" by adding 1e30 to its squared distance; the bounds on values keep every
# number of a step finite and every real squared distance far below that mark.  The bounds on
# sizes keep what one command allocates within a 24 GiB machine when the other settings are
# the paper's (several sizes near their bounds at once can still exceed it: the CLI then says
# so in one line).
FLOAT32_MAX = 3.4028234663852886e38
"""The largest finite float32: a learning rate or loss weight above it is inf in torch."""
MAX_LENGTH = 1e9
"""Largest length of the world, metres (area side, steps, radii, sensing range, GN spread,
altitude): a squared distance is then at most 2·(L + step)² ≈ 8e18 m², far below the core's
1e30 "infinitely far" mark, and so is the channel's d² + H_v²."""
MIN_ALTITUDE = 1.0
"""Lowest altitude H_v, metres: with d² + H_v² ≥ 1 the core's float32 power
(d² + H_v²)^(−(1+Γ)/2) of eq. (3) is at most 1 for every Γ > 0 (lower, it overflows to inf
for a large Γ, and the rate to inf or NaN)."""
MAX_SNR_FACTOR = 1e30
"""Largest k = P/σ²·H_v, the factor of eq. (3) that the core holds in float32: with
``MIN_ALTITUDE`` the SNR is at most k, so a slot's rate log2(1 + SNR) is below 100."""
MAX_DATA = 1e6
"""Most data a GN holds (rate × slot units)."""
MAX_REWARD = 1e6
"""Largest magnitude of each constant of eq. (5) (ε, P_col, P_lost, P_time, the step cost):
with every bound at its largest an episode's return is at most
T·(2·ε·G·D + 4·MAX_REWARD) ≈ 1.3e21, which the learners' float32 sums over slots and
episodes hold with room to spare."""
MAX_HORIZON = 10_000
"""Most slots of an episode: a rollout keeps every slot of every episode ([K, E, T, D]
float32; [eval]'s 200 tasks × 20 episodes × 10 000 slots hold 3 GB of observations)."""
MAX_ID_BITS = 16
"""Most GN-ID bits M: the core tabulates the 2^M IDs (16 bits: 4 MB; 30 bits: 128 GB), and a
task holds at most 2^16 = 65 536 GNs."""
MAX_COLLECTORS = 64
"""Most collectors: every collector of every row is a row of the rollout's observations."""
MAX_INTRUDERS = 256
"""Most intruders: sensing holds the U² pair distances of every row (≈ 16·U² bytes a row:
1 MB at U = 257, so the 4 000 rows of [eval] take 4 GB; 1 000 intruders would take 64 GB)."""
MAX_SENSED = 256
"""Most sensed UAVs in an observation (5 numbers each; more than U − 1 are always empty)."""
MAX_ACTIONS = 4096
"""Most actions of a Discrete action space (the policy's output layer has one per action)."""
MAX_SEED = 2 ** 63 - 1
"""Largest seed: seeds reach ``torch.Generator.manual_seed`` and numpy int64 arrays, which hold
a signed 64-bit integer."""
MAX_TASK_SET = 1_000_000
"""Most tasks of a task set that is drawn from, not played at once (``[tasks] n_train``)."""
MAX_BATCH_TASKS = 10_000
"""Most tasks played at once (K, validation and eval sets, a study cell): a rollout plays
tasks × episodes rows together."""
MAX_EPISODES = 1_000
"""Most episodes per task and update (200 eval tasks × 1 000 episodes are 200 000 rows)."""
# the reasons that errors give for these bounds
WHY_LENGTH = "the core squares lengths in float32"
WHY_MEMORY = "more would exhaust memory"
WHY_FLOAT32 = "torch computes in float32"
SEED_BOUNDS: dict[str, Any] = {"ge": 0, "le": MAX_SEED, "why": "a seed is a signed 64-bit "
                                                               "integer"}
"""The bounds of every seed setting: ``setting(0, **SEED_BOUNDS)``."""
LENGTH_BOUNDS: dict[str, Any] = {"le": MAX_LENGTH, "why": WHY_LENGTH}
"""The upper bound of every length setting: ``setting(80.0, gt=0, **LENGTH_BOUNDS)``."""
_REWARD = "rewards and returns are float32"
REWARD_BOUNDS: dict[str, Any] = {"ge": -MAX_REWARD, "le": MAX_REWARD,
                                 "why": {"ge": _REWARD, "le": _REWARD}}
"""The bounds of every constant of eq. (5)."""
ALTITUDE_BOUNDS: dict[str, Any] = {
    "ge": MIN_ALTITUDE, "le": MAX_LENGTH,
    "why": {"ge": "lower, eq. (3)'s float32 power (d² + H_v²)^(−(1+Γ)/2) can overflow",
            "le": WHY_LENGTH}}
"""The bounds of the altitude and of both ends of its range."""
_HORIZON = "a rollout keeps every slot: more would exhaust memory"


def check_channel(tx_power: float, noise_power: float, altitude: float,
                  names: tuple[str, str, str] = ("tx_power", "noise_power", "altitude")) -> None:
    """Refuse a channel whose factor k = P/σ²·H_v of eq. (3) exceeds ``MAX_SNR_FACTOR``
    (the core holds k in float32); ``names`` are the settings the three values come from."""
    k = tx_power / noise_power * altitude
    if not k <= MAX_SNR_FACTOR:
        given = ", ".join(f"{n}={v!r}" for n, v in zip(names, (tx_power, noise_power, altitude)))
        raise ConfigError(f"{names[0]}/{names[1]}·{names[2]} = {k:g} must be <= "
                          f"{MAX_SNR_FACTOR:g} (eq. (3)'s factor P/σ²·H_v is float32), "
                          f"got {given}")


# ------------------------------------------------------------------------------ the validator
def setting(default: Any = None, *, kind: str | None = None, ge: float | None = None,
            gt: float | None = None, le: float | None = None, choices: tuple | None = None,
            item: str | None = None, why: str | Mapping[str, str] | None = None) -> Any:
    """A dataclass field whose value :func:`check_fields` validates.

    ``kind`` is what the value must be, by default the kind of ``default``: 'bool', 'int',
    'float' (a finite number, stored as a float), 'str', 'list' (a list or tuple of ``item``
    values, stored as a tuple; ``item`` defaults to the kind of the default's first value),
    'pair' (a ``(low, high)`` pair of finite numbers with low <= high, stored as floats) or
    'table' (a nested :class:`Settings`, also accepted as a mapping of its keys).  ``None`` is
    allowed exactly when it is the default.  ``ge``, ``gt`` and ``le`` bound the value (each
    value of a list, both ends of a pair); ``choices`` lists the allowed values (of each value
    of a list); ``why`` is the reason for the bound ``le`` (or ``{"ge": ..., "le": ...}``, a
    reason per bound), added to the error of a value past it."""
    kind = kind or _kind_of(default)
    rules: dict[str, Any] = {"kind": kind, "optional": default is None}
    if kind == "list":
        rules["item"] = item or _kind_of(default[0])
    if isinstance(why, str):
        why = {"le": why}
    bounds = {"ge": ge, "gt": gt, "le": le, "choices": choices, "why": why}
    rules.update({k: v for k, v in bounds.items() if v is not None})
    return field(default=default, metadata={"rules": rules})


def _kind_of(value: Any) -> str:
    for kind, types in (("bool", bool), ("int", int), ("float", float), ("str", str),
                        ("list", tuple), ("table", Settings)):
        if isinstance(value, types):
            return kind
    raise TypeError(f"setting() needs kind= for a default of {value!r}")


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _as_bool(name: str, v: Any, rules: Mapping[str, Any]) -> bool:
    if not isinstance(v, bool):
        raise ConfigError(f"{name} must be true or false, got {v!r}")
    return v


def _as_int(name: str, v: Any, rules: Mapping[str, Any]) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise ConfigError(f"{name} must be an integer, got {v!r}")
    return v


def _as_float(name: str, v: Any, rules: Mapping[str, Any]) -> float:
    if not _is_number(v) or not math.isfinite(v):
        raise ConfigError(f"{name} must be a finite number, got {v!r}")
    return float(v)


def _as_str(name: str, v: Any, rules: Mapping[str, Any]) -> str:
    if not isinstance(v, str):
        raise ConfigError(f"{name} must be a string, got {v!r}")
    return v


def _as_list(name: str, v: Any, rules: Mapping[str, Any]) -> tuple:
    if not isinstance(v, (list, tuple)):
        raise ConfigError(f"{name} must be a list, got {v!r}")
    item = {**rules, "kind": rules["item"], "optional": False}
    try:
        return tuple(check_value(f"{name}[{i}]", x, item) for i, x in enumerate(v))
    except ConfigError as e:
        raise ConfigError(f"{e} (in {name} = {list(v)!r})") from None


def _as_pair(name: str, v: Any, rules: Mapping[str, Any]) -> tuple[float, float]:
    if (not isinstance(v, (list, tuple)) or len(v) != 2
            or not all(_is_number(x) and math.isfinite(x) for x in v) or v[0] > v[1]):
        raise ConfigError(f"{name} must be a (low, high) pair with low <= high, got {v!r}")
    pair = (float(v[0]), float(v[1]))
    _check_bounds(name, pair[0], rules, shown=v)
    _check_bounds(name, pair[1], rules, shown=v)
    return pair


def _as_table(name: str, v: Any, rules: Mapping[str, Any]) -> Settings:
    cls = rules["cls"]
    if isinstance(v, cls):
        return v
    where = f"{rules['parent']}.{name}" if rules["parent"] else name
    try:
        return cls.from_dict(v, where)
    except ConfigError as e:  # name the nested table, e.g. [train.loss], not its parent's
        msg = str(e)
        named = msg.startswith("[") or f" in {where};" in msg  # check_keys names it already
        raise ConfigError(msg if named else f"[{where}] {msg}") from None


_KINDS: dict[str, Callable[[str, Any, Mapping[str, Any]], Any]] = {
    "bool": _as_bool, "int": _as_int, "float": _as_float, "str": _as_str, "list": _as_list,
    "pair": _as_pair, "table": _as_table}


def _bound(b: float) -> str:
    """A bound as an error shows it: ``1e+09`` rather than ``1000000000.0``, π in full."""
    return f"{b:g}" if isinstance(b, float) and float(f"{b:g}") == b else str(b)


def _check_bounds(name: str, v: Any, rules: Mapping[str, Any], shown: Any = None) -> None:
    shown = v if shown is None else shown
    if "choices" in rules and v not in rules["choices"]:
        raise ConfigError(f"{name} must be one of {rules['choices']}, got {shown!r}")
    why = rules.get("why", {})
    lo, hi = rules.get("ge"), rules.get("le")
    if lo is not None and hi is not None and not why and not lo <= v <= hi:
        raise ConfigError(f"{name} must be in [{_bound(lo)}, {_bound(hi)}], got {shown!r}")
    for key, text, bad in (("gt", ">", lambda b: v <= b), ("ge", ">=", lambda b: v < b),
                           ("le", "<=", lambda b: v > b)):
        if key in rules and bad(rules[key]):
            reason = f" ({why[key]})" if key in why else ""
            raise ConfigError(f"{name} must be {text} {_bound(rules[key])}, got {shown!r}"
                              f"{reason}")


def check_value(name: str, value: Any, rules: Mapping[str, Any]) -> Any:
    """``value`` checked against the rules of :func:`setting`; returns it in its stored form
    (a tuple for a list, a float for a float, a :class:`Settings` for a table)."""
    if value is None and rules["optional"]:
        return None
    value = _KINDS[rules["kind"]](name, value, rules)
    if rules["kind"] not in ("list", "pair", "table"):
        _check_bounds(name, value, rules)
    return value


def check_fields(obj: Any) -> None:
    """Validate every field of a frozen dataclass declared with :func:`setting`, storing each
    value in its checked form; the first bad value raises a ``ConfigError`` that names the
    field and the value."""
    for f in fields(obj):
        rules = f.metadata.get("rules")
        if rules is None:
            continue
        if rules["kind"] == "table":
            rules = {**rules, "cls": type(f.default), "parent": getattr(obj, "TABLE", "")}
        value = getattr(obj, f.name)
        checked = check_value(f.name, value, rules)
        if checked is not value:
            object.__setattr__(obj, f.name, checked)


def read_toml(path: str | Path, what: str = "", error: type[ConfigError] = ConfigError) -> dict:
    """The tables of a TOML file (what ``tomllib.load`` reads); a file that is not UTF-8 TOML
    raises ``error`` naming it, ``what`` first (``"scenario "``), and the line of a bad byte."""
    with open(path, "rb") as fh:
        data = fh.read()
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        line = data.count(b"\n", 0, e.start) + 1
        raise error(f"{what}{path} is not UTF-8 text: byte 0x{data[e.start]:02x} on line "
                    f"{line}") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise error(f"{what}{path} is not valid TOML: {e}") from None


def check_keys(given: Any, known: tuple[str, ...] | list[str], where: str,
               renamed: Mapping[str, str] | None = None) -> None:
    """``given`` must be a mapping whose keys are all in ``known``; the error lists them.  A
    key of ``renamed`` (``{old name: new name}``) is refused naming its new name (a sub-table
    of a ``[table]`` as ``[table.new]``)."""
    if not isinstance(given, Mapping):
        raise ConfigError(f"{where} must be a table, got {given!r}")
    old = sorted(set(given) & set(renamed or ()))
    if old:
        key, new = old[0], renamed[old[0]]
        if isinstance(given[key], Mapping) and where.startswith("[") and where.endswith("]"):
            table = where[1:-1]
            raise ConfigError(f"[{table}.{key}] is now called [{table}.{new}] (the same table "
                              f"under its own name): write [{table}.{new}] as its header")
        raise ConfigError(f"{key} in {where} is now called {new} (the same "
                          f"setting under its own name): write {new} = {given[key]!r}")
    unknown = sorted(set(given) - set(known))
    if unknown:
        raise ConfigError(f"unknown key(s) {unknown} in {where}; known keys: "
                          f"{', '.join(sorted(known))}")


def plain(v: Any, json: bool = False) -> Any:
    """A value as TOML/JSON data, at any depth: tuples as lists, settings and mappings as dicts,
    numpy scalars as Python numbers; with ``json``, NaN and ±inf as ``None`` (JSON has none)."""
    if isinstance(v, Settings):
        return plain(v.to_dict(), json)
    if isinstance(v, Mapping):
        return {k: plain(x, json) for k, x in v.items()}
    if isinstance(v, (tuple, list)):
        return [plain(x, json) for x in v]
    if isinstance(v, np.generic):
        v = v.item()
    if json and isinstance(v, float) and not math.isfinite(v):
        return None
    return v


class Settings:
    """Base of the frozen configuration dataclasses: validation on construction, ``replace``,
    ``to_dict``/``from_dict`` with unknown keys reported.  ``TABLE`` names the class's table
    in errors of ``from_dict``."""

    TABLE = ""
    RENAMED: ClassVar[Mapping[str, str]] = {}
    """``{old key: new key}`` of the keys that were renamed: refused, naming the new one."""

    def __post_init__(self) -> None:
        check_fields(self)
        self.check()

    def check(self) -> None:
        """Rules that tie several fields together (each field is checked on its own first)."""

    @classmethod
    def known_keys(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))

    @classmethod
    def rules(cls, name: str) -> Mapping[str, Any]:
        """The :func:`setting` rules of field ``name`` (to check a value given elsewhere, e.g.
        a command-line option that stands for the field, with :func:`check_value`)."""
        return next(f for f in fields(cls) if f.name == name).metadata["rules"]

    def replace(self, **changes: Any) -> Any:
        """A copy with ``changes`` applied (validated); unknown keys are an error."""
        check_keys(changes, self.known_keys(), type(self).__name__, self.RENAMED)
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        return {f.name: plain(getattr(self, f.name)) for f in fields(self)}

    @classmethod
    def upgraded(cls, table: Mapping[str, Any]) -> dict[str, Any]:
        """A *stored* table (a checkpoint's, a run folder's) with every key of ``RENAMED``
        under its name now, so that what a run wrote reads again; a table a user writes goes
        to :meth:`from_dict`, which refuses an old name."""
        return {cls.RENAMED.get(k, k): v for k, v in table.items()}

    @classmethod
    def from_dict(cls, table: Mapping[str, Any], where: str | None = None) -> Any:
        """Build from a mapping (a TOML table); an unknown key lists the known ones."""
        check_keys(table, cls.known_keys(), where or cls.TABLE or cls.__name__, cls.RENAMED)
        return cls(**dict(table))


# ------------------------------------------------------------------------------ the world
@dataclass(frozen=True)
class WorldConfig(Settings):
    """Parameters of the data-collection world (paper §II–III, Table I; docs/model.md §1–4).

    Lengths are metres, times are slots.  ``WorldConfig()`` is the paper's world.
    """

    TABLE = "world"
    # --- geometry -------------------------------------------------------------------------
    area_size: float = setting(80.0, gt=0, **LENGTH_BOUNDS)
    """Side L of the square serving area (0,0)–(L,L), metres, at most ``MAX_LENGTH`` (1e9).
    Table I."""
    final_area_size: float = setting(10.0, gt=0)
    """Side of the square final area in the top-right corner, metres (at most L).
    **Assumed** (10 m)."""
    horizon: int = setting(50, ge=1, le=MAX_HORIZON, why=_HORIZON)
    """T, the most slots a collector may fly: one that has used T slots outside the final area
    ends its episode with P_time (``time_penalty``); at most ``MAX_HORIZON`` (10 000).
    Table I."""
    # --- collectors -----------------------------------------------------------------------
    collectors: int = setting(1, ge=1, le=MAX_COLLECTORS, why=WHY_MEMORY)
    """Number of data-collecting UAVs, at most ``MAX_COLLECTORS`` (64). The paper has one; more
    share the GNs (see core)."""
    collector_step: float = setting(10.0, gt=0, **LENGTH_BOUNDS)
    """Distance a collector flies per slot, metres (at most 1e9). Table I."""
    n_actions: int = setting(5, ge=1, le=MAX_ACTIONS, why=WHY_MEMORY)
    """Number of turning angles, uniform in [−max_turn, max_turn], at most ``MAX_ACTIONS``
    (4096). §III.C."""
    max_turn: float = setting(math.pi / 3, ge=0, le=math.pi)
    """Largest turn per slot, radians (60°). §II.B."""
    start_heading: float = setting(math.pi / 4)
    """Initial heading of a collector, radians. **Assumed** (towards the final area)."""
    collector_spacing: float = setting(2.0, ge=0)
    """Collector c starts at (c·collector_spacing, 0), metres: collector 0 at the paper's start
    point (0, 0), the others along the bottom edge so that they do not start in collision.
    **Assumed** (the paper has one collector)."""
    # --- intruders ------------------------------------------------------------------------
    intruders: int = setting(3, ge=0, le=MAX_INTRUDERS, why=WHY_MEMORY)
    """Number of intruder UAVs, at most ``MAX_INTRUDERS`` (256). §V.A."""
    intruder_step: float = setting(5.0, gt=0)
    """Distance an intruder flies per slot, metres (at most L). Table I."""
    intruder_headings: int = setting(8, ge=1, le=MAX_ACTIONS, why=WHY_MEMORY)
    """Size of an intruder's Discrete action: heading k·2π/intruder_headings; at most
    ``MAX_ACTIONS`` (4096). **Assumed**."""
    intruder_reward: str = setting("none", choices=INTRUDER_REWARDS)
    """Intruder reward preset: 'none' (always 0); 'avoid' (collision_penalty when it hits a
    collector); 'pursue' (−collision_penalty, i.e. +50, when it hits a collector)."""
    intruder_paths: str = setting("per_episode", choices=INTRUDER_PATHS)
    """Where the random-walk intruders' starts and walks come from: 'per_episode' (fresh in
    every episode, from the core's generator: the default) or 'per_task' (drawn once from the
    task's seed ``Task.seed``, the same in every episode of that task; intruder actions given
    to a step still override the walk).  Decision, docs/model.md §7."""
    # --- sensing and collisions -----------------------------------------------------------
    uav_radius: float = setting(0.5, gt=0, **LENGTH_BOUNDS)
    """r_u, metres (at most 1e9); two UAVs collide when closer than 2·r_u. Table I."""
    sensing_range: float = setting(10.0, ge=0, **LENGTH_BOUNDS)
    """r_A, metres (at most 1e9): a UAV senses other UAVs within this distance (0: blind, but
    for a UAV at exactly its own point). Table I."""
    max_sensed: int = setting(2, ge=0, le=MAX_SENSED, why=WHY_MEMORY)
    """How many of the nearest sensed UAVs enter an observation, at most ``MAX_SENSED``
    (256). §III.B."""
    sensed_frame: str = setting("absolute", choices=SENSED_FRAMES)
    """Frame of the sensed UAVs' positions in every observation: 'absolute' (x/L, y/L, the
    paper's layout) or 'relative' (Δx/L, Δy/L = the sensed UAV's position minus the observer's,
    in [−1, 1]); velocities stay the world frame's in both; or 'ego' (the observer's heading
    frame: offset (forward, lateral) ÷ r_A, in [−1, 1], and the sensed UAV's velocity rotated
    into that frame); or 'ego_cpa' (the same offset, then, instead of the velocity, the
    time ÷ 2 slots and the signed distance ÷ r_A of the closest approach if both fly straight
    on).  Beyond the paper, docs/model.md §4."""
    collision_check: str = setting("swept", choices=COLLISION_CHECKS)
    """'swept': closest approach along the slot's straight-line moves (decision, docs/model.md §3);
    'endpoint': distance at the end of the slot only."""
    # --- ground nodes and channel (the task distribution p(T)) ----------------------------
    gn_min: int = setting(2, ge=1)
    """Fewest GNs in a task. §V.A."""
    gn_max: int = setting(6)
    """Most GNs in a task (at most 2^id_bits). §V.A."""
    cluster_std: float = setting(5.0, ge=0, **LENGTH_BOUNDS)
    """Std of the 2-D Gaussian GN layout around the cluster centre, metres (at most 1e9).
    **Assumed**."""
    gn_data: float = setting(1.0, gt=0, le=MAX_DATA, why=_REWARD)
    """Data D per GN, in rate × slot units, at most ``MAX_DATA`` (1e6). **Assumed** (same for
    every GN, §III.A)."""
    id_bits: int = setting(3, ge=1, le=MAX_ID_BITS, why="the core tabulates 2^id_bits IDs")
    """M, bits of a GN's ID in the observation (up to 2^M GNs), at most ``MAX_ID_BITS`` (16).
    Table I."""
    tx_power: float = setting(0.1, gt=0)
    """GN transmit power P, watts (P/σ²·H_v at most ``MAX_SNR_FACTOR``, 1e30). Table I."""
    noise_power: float = setting(1e-6, gt=0)
    """Noise power σ², watts (P/σ²·H_v at most 1e30). Table I."""
    path_loss_exponent: float = setting(4.0, gt=0)
    """Γ. Table I."""
    altitude: float = setting(10.0, **ALTITUDE_BOUNDS)
    """UAV altitude H_v, metres, in [``MIN_ALTITUDE``, ``MAX_LENGTH``] = [1, 1e9]. **Assumed**
    (not given)."""
    tx_power_range: tuple[float, float] | None = setting(kind="pair", gt=0)
    """If set, each task draws P uniformly from this range (channel conditions vary); its
    high end counts for the bound P/σ²·H_v ≤ 1e30."""
    noise_power_range: tuple[float, float] | None = setting(kind="pair", gt=0)
    """If set, each task draws σ² log-uniformly from this range (its low end counts for
    P/σ²·H_v ≤ 1e30)."""
    path_loss_exponent_range: tuple[float, float] | None = setting(kind="pair", gt=0)
    """If set, each task draws Γ uniformly from this range."""
    altitude_range: tuple[float, float] | None = setting(kind="pair",
                                                          **ALTITUDE_BOUNDS)
    """If set, each task draws H_v uniformly from this range, within [1, 1e9] metres (its
    high end counts for P/σ²·H_v ≤ 1e30)."""
    # --- reward (eq. 5): each within ±MAX_REWARD (1e6) ------------------------------------
    data_reward: float = setting(50.0, **REWARD_BOUNDS)
    """ε, reward per unit of data collected; also scales R_goal. §III.D."""
    collision_penalty: float = setting(-50.0, **REWARD_BOUNDS)
    """P_col. §III.D."""
    lost_penalty: float = setting(-50.0, **REWARD_BOUNDS)
    """P_lost (leaving the serving area). §III.D."""
    time_penalty: float = setting(-50.0, **REWARD_BOUNDS)
    """P_time (deadline missed). §III.D."""
    step_cost: float = setting(1.0, **REWARD_BOUNDS)
    """Subtracted from every slot's reward (the '−1' of eq. 5)."""
    proximity_penalty: float = setting(0.0, ge=0, le=MAX_REWARD, why=_REWARD)
    """A dense shaping beyond eq. (5), 0 (off: the paper's reward) by default: a collector that
    flies on after a slot loses ``proximity_penalty·(1 − d/proximity_margin)`` when the nearest
    other UAV is d < ``proximity_margin`` metres away at the slot's end.  Meant for training
    only (``[train] train_proximity_penalty`` sets it in the training world); docs/model.md
    §3, §5."""
    proximity_margin: float = setting(5.0, gt=0, **LENGTH_BOUNDS)
    """The distance, metres, below which ``proximity_penalty`` applies (at most 1e9)."""
    team_reward: float = setting(0.0, ge=0, le=1)
    """Weight w of the team's data in each collector's reward, beyond eq. (5), 0 (off: every
    collector is rewarded for its own data) by default: a collector flying in a slot gets
    w·ε·(what the other collectors of its row collected in that slot) on top of its own
    reward, and one reaching the goal w·ε·(what the others have collected so far) on top of
    its R_goal, so that at w = 1 each is rewarded for the team's data and two collectors gain
    nothing by taking the same GN's data from each other.  Needs two collectors or more.
    Meant for training only (``[train] train_team_reward`` sets it in the training world;
    evaluation and adaptation keep each collector's own reward); docs/model.md §3."""
    # --- observation ----------------------------------------------------------------------
    knows_center: bool = setting(False)
    """Append the cluster centre (c_x/L, c_y/L) to the collector's observation (the paper's
    'joint learning knows cluster centre' variant)."""

    def check(self) -> None:
        """The rules between fields: the final area, the collectors' start row and an
        intruder's step fit in the serving area; the GN count range fits the ID bits."""
        L = self.area_size
        if self.final_area_size > L:
            raise ConfigError(f"final_area_size must be <= area_size ({L}), "
                              f"got {self.final_area_size!r}")
        if (self.collectors - 1) * self.collector_spacing > L:
            raise ConfigError(f"collector_spacing must be >= 0 with (collectors-1)·spacing <= "
                              f"area_size ({L}), got {self.collector_spacing!r}")
        if self.team_reward > 0 and self.collectors < 2:
            raise ConfigError(f"team_reward = {self.team_reward!r} rewards a collector for the "
                              f"other collectors' data, and this world has collectors = "
                              f"{self.collectors}: give it two or more, or team_reward = 0")
        if self.intruder_step > L:
            raise ConfigError(f"intruder_step must be <= area_size ({L}), "
                              f"got {self.intruder_step!r}")
        if self.gn_max < self.gn_min:
            raise ConfigError(f"gn_max must be >= gn_min ({self.gn_min}), got {self.gn_max!r}")
        if self.gn_max > 2 ** self.id_bits:
            raise ConfigError(f"gn_max={self.gn_max} exceeds 2^id_bits = {2 ** self.id_bits} "
                              "GN IDs; raise id_bits or lower gn_max")
        # the largest factor P/σ²·H_v a task can draw
        (p, p_name), (s2, s2_name), (h, h_name) = (
            self._extreme("tx_power", 1), self._extreme("noise_power", 0),
            self._extreme("altitude", 1))
        check_channel(p, s2, h, (p_name, s2_name, h_name))

    def _extreme(self, name: str, end: int) -> tuple[float, str]:
        """The value of a channel constant that a task can draw at the ``end`` (0: low, 1:
        high) of its range, or the constant itself; with the setting it comes from."""
        r = getattr(self, name + "_range")
        return (getattr(self, name), name) if r is None else (r[end], f"{name}_range[{end}]")

    # ----------------------------------------------------------------------------------
    @property
    def final_area_center(self) -> tuple[float, float]:
        """Centre of the final area, metres (d_U is measured to it)."""
        c = self.area_size - self.final_area_size / 2
        return (c, c)

    @property
    def n_uavs(self) -> int:
        return self.collectors + self.intruders

    @property
    def turn_angles(self) -> tuple[float, ...]:
        """The collector's turning angle for each action, radians."""
        if self.n_actions == 1:
            return (0.0,)
        return tuple(-self.max_turn + 2 * self.max_turn * k / (self.n_actions - 1)
                     for k in range(self.n_actions))

    @classmethod
    def from_toml(cls, path: str | Path, table: str | None = "world") -> WorldConfig:
        """Load from a TOML file; ``table`` names the table (``None``: the top level)."""
        data = read_toml(path)
        if table is not None:
            data = data.get(table, {})
            if not isinstance(data, dict):
                raise ConfigError(f"[{table}] in {path} must be a table, got {data!r}")
        return cls.from_dict(data)


def known_keys() -> tuple[str, ...]:
    """The ``WorldConfig`` fields (the keys of a ``[world]`` table)."""
    return WorldConfig.known_keys()
