"""The world's parameters as one frozen, validated dataclass.

Every number of the paper's Table I is a field default here; every value the paper leaves
open is marked **assumed** in its field's docstring (see ``shared/SPEC.md`` §1, §3).  A config is
data: it never changes after construction, it is validated on construction (an error names the
field and the value), and it loads from a TOML table where an unknown key is an error that lists
the known keys.
"""

from __future__ import annotations

import dataclasses
import math
import sys
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

COLLISION_CHECKS = ("swept", "endpoint")
INTRUDER_REWARDS = ("none", "avoid", "pursue")


class ConfigError(ValueError):
    """A configuration value or key is invalid; the message names it."""


def _range_field(doc: str) -> Any:
    return field(default=None, metadata={"doc": doc})


@dataclass(frozen=True)
class WorldConfig:
    """Parameters of the data-collection world (paper §II–III, Table I; SPEC §1–4).

    Lengths are metres, times are slots.  ``WorldConfig()`` is the paper's world.
    """

    # --- geometry -------------------------------------------------------------------------
    area_size: float = 80.0
    """Side L of the square serving area (0,0)–(L,L), metres. Table I."""
    final_area_size: float = 10.0
    """Side of the square final area in the top-right corner, metres. **Assumed** (10 m)."""
    horizon: int = 50
    """T, the most slots a collector may fly. Table I."""
    # --- collectors -----------------------------------------------------------------------
    collectors: int = 1
    """Number of data-collecting UAVs. The paper has one; more share the GNs (see core)."""
    collector_step: float = 10.0
    """Distance a collector flies per slot, metres. Table I."""
    n_actions: int = 5
    """Number of turning angles, uniform in [−max_turn, max_turn]. §III.C."""
    max_turn: float = math.pi / 3
    """Largest turn per slot, radians (60°). §II.B."""
    start_heading: float = math.pi / 4
    """Initial heading of a collector, radians. **Assumed** (towards the final area)."""
    collector_spacing: float = 2.0
    """Collector c starts at (c·collector_spacing, 0), metres: collector 0 at the paper's start
    point (0, 0), the others along the bottom edge so that they do not start in collision.
    **Assumed** (the paper has one collector)."""
    # --- intruders ------------------------------------------------------------------------
    intruders: int = 3
    """Number of intruder UAVs. §V.A."""
    intruder_step: float = 5.0
    """Distance an intruder flies per slot, metres. Table I."""
    intruder_headings: int = 8
    """Size of an intruder's Discrete action: heading k·2π/intruder_headings. **Assumed**."""
    intruder_reward: str = "none"
    """Intruder reward preset: 'none' (always 0); 'avoid' (collision_penalty when it hits a
    collector); 'pursue' (−collision_penalty, i.e. +50, when it hits a collector)."""
    # --- sensing and collisions -----------------------------------------------------------
    uav_radius: float = 0.5
    """r_u, metres; two UAVs collide when closer than 2·r_u. Table I."""
    sensing_range: float = 10.0
    """r_A, metres: a UAV senses other UAVs within this distance. Table I."""
    max_sensed: int = 2
    """How many of the nearest sensed UAVs enter an observation. §III.B."""
    collision_check: str = "swept"
    """'swept': closest approach along the slot's straight-line moves (decision, SPEC §3);
    'endpoint': distance at the end of the slot only."""
    # --- ground nodes and channel (the task distribution p(T)) ----------------------------
    gn_min: int = 2
    """Fewest GNs in a task. §V.A."""
    gn_max: int = 6
    """Most GNs in a task (at most 2^id_bits). §V.A."""
    cluster_std: float = 5.0
    """Std of the 2-D Gaussian GN layout around the cluster centre, metres. **Assumed**."""
    gn_data: float = 1.0
    """Data D per GN, in rate × slot units. **Assumed** (same for every GN, §III.A)."""
    id_bits: int = 3
    """M, bits of a GN's ID in the observation (up to 2^M GNs). Table I."""
    tx_power: float = 0.1
    """GN transmit power P, watts. Table I."""
    noise_power: float = 1e-6
    """Noise power σ², watts. Table I."""
    path_loss_exponent: float = 4.0
    """Γ. Table I."""
    altitude: float = 10.0
    """UAV altitude H_v, metres. **Assumed** (not given)."""
    tx_power_range: tuple[float, float] | None = _range_field(
        "If set, each task draws P uniformly from this range (channel conditions vary).")
    noise_power_range: tuple[float, float] | None = _range_field(
        "If set, each task draws σ² log-uniformly from this range.")
    path_loss_exponent_range: tuple[float, float] | None = _range_field(
        "If set, each task draws Γ uniformly from this range.")
    altitude_range: tuple[float, float] | None = _range_field(
        "If set, each task draws H_v uniformly from this range.")
    # --- reward (eq. 5) -------------------------------------------------------------------
    data_reward: float = 50.0
    """ε, reward per unit of data collected; also scales R_goal. §III.D."""
    collision_penalty: float = -50.0
    """P_col. §III.D."""
    lost_penalty: float = -50.0
    """P_lost (leaving the serving area). §III.D."""
    time_penalty: float = -50.0
    """P_time (deadline missed). §III.D."""
    step_cost: float = 1.0
    """Subtracted from every slot's reward (the '−1' of eq. 5)."""
    # --- observation ----------------------------------------------------------------------
    knows_center: bool = False
    """Append the cluster centre (c_x/L, c_y/L) to the collector's observation (the paper's
    'joint learning knows cluster centre' variant)."""

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name.endswith("_range") and f.name != "sensing_range" and v is not None:
                if isinstance(v, list):
                    v = tuple(v)
                    object.__setattr__(self, f.name, v)
                if (not isinstance(v, tuple) or len(v) != 2
                        or not all(_is_number(x) and math.isfinite(x) for x in v)
                        or v[0] > v[1]):
                    raise ConfigError(f"{f.name} must be a (low, high) pair with low <= high, "
                                      f"got {v!r}")
        ints = ("horizon", "collectors", "n_actions", "intruders", "intruder_headings",
                "max_sensed", "gn_min", "gn_max", "id_bits")
        for name in ints:
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int):
                raise ConfigError(f"{name} must be an integer, got {v!r}")
        floats = [f.name for f in fields(self) if f.type in ("float", float)]
        for name in floats:
            v = getattr(self, name)
            if not _is_number(v) or not math.isfinite(v):
                raise ConfigError(f"{name} must be a finite number, got {v!r}")
        if not isinstance(self.knows_center, bool):
            raise ConfigError(f"knows_center must be true or false, got {self.knows_center!r}")
        positive = ("area_size", "final_area_size", "collector_step", "intruder_step",
                    "uav_radius", "sensing_range", "gn_data", "tx_power", "noise_power",
                    "altitude", "path_loss_exponent")
        for name in positive:
            if getattr(self, name) <= 0:
                raise ConfigError(f"{name} must be > 0, got {getattr(self, name)!r}")
        at_least = {"horizon": 1, "collectors": 1, "n_actions": 1, "intruders": 0,
                    "intruder_headings": 1, "max_sensed": 0, "gn_min": 1, "id_bits": 1}
        for name, lo in at_least.items():
            if getattr(self, name) < lo:
                raise ConfigError(f"{name} must be >= {lo}, got {getattr(self, name)!r}")
        if self.final_area_size > self.area_size:
            raise ConfigError(f"final_area_size must be <= area_size ({self.area_size}), "
                              f"got {self.final_area_size!r}")
        if self.collector_spacing < 0 or \
                (self.collectors - 1) * self.collector_spacing > self.area_size:
            raise ConfigError(f"collector_spacing must be >= 0 with (collectors-1)·spacing <= "
                              f"area_size ({self.area_size}), got {self.collector_spacing!r}")
        if self.intruder_step > self.area_size:
            raise ConfigError(f"intruder_step must be <= area_size ({self.area_size}), "
                              f"got {self.intruder_step!r}")
        if self.gn_max < self.gn_min:
            raise ConfigError(f"gn_max must be >= gn_min ({self.gn_min}), got {self.gn_max!r}")
        if self.gn_max > 2 ** self.id_bits:
            raise ConfigError(f"gn_max={self.gn_max} exceeds 2^id_bits = {2 ** self.id_bits} "
                              "GN IDs; raise id_bits or lower gn_max")
        if self.cluster_std < 0:
            raise ConfigError(f"cluster_std must be >= 0, got {self.cluster_std!r}")
        if not 0 <= self.max_turn <= math.pi:
            raise ConfigError(f"max_turn must be in [0, pi], got {self.max_turn!r}")
        if self.collision_check not in COLLISION_CHECKS:
            raise ConfigError(f"collision_check must be one of {COLLISION_CHECKS}, "
                              f"got {self.collision_check!r}")
        if self.intruder_reward not in INTRUDER_REWARDS:
            raise ConfigError(f"intruder_reward must be one of {INTRUDER_REWARDS}, "
                              f"got {self.intruder_reward!r}")
        for name in ("tx_power_range", "noise_power_range", "altitude_range",
                     "path_loss_exponent_range"):
            v = getattr(self, name)
            if v is not None and v[0] <= 0:
                raise ConfigError(f"{name} must be positive, got {v!r}")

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

    def replace(self, **changes: Any) -> WorldConfig:
        """A copy with ``changes`` applied (validated); unknown keys are an error."""
        check_keys(changes, known_keys(), "WorldConfig")
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        return {f.name: (list(v) if isinstance(v := getattr(self, f.name), tuple) else v)
                for f in fields(self)}

    @classmethod
    def from_dict(cls, table: Mapping[str, Any]) -> WorldConfig:
        """Build from a mapping (a TOML table); an unknown key lists the known ones."""
        check_keys(table, known_keys(), "world")
        return cls(**dict(table))

    @classmethod
    def from_toml(cls, path: str | Path, table: str | None = "world") -> WorldConfig:
        """Load from a TOML file; ``table`` names the table (``None``: the top level)."""
        with open(path, "rb") as fh:
            try:
                data = tomllib.load(fh)
            except tomllib.TOMLDecodeError as e:
                raise ConfigError(f"{path} is not valid TOML: {e}") from None
        if table is not None:
            data = data.get(table, {})
            if not isinstance(data, dict):
                raise ConfigError(f"[{table}] in {path} must be a table, got {data!r}")
        return cls.from_dict(data)


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def known_keys() -> tuple[str, ...]:
    return tuple(f.name for f in fields(WorldConfig))


def check_keys(given: Mapping[str, Any], known: tuple[str, ...], where: str) -> None:
    unknown = sorted(set(given) - set(known))
    if unknown:
        raise ConfigError(f"unknown key(s) {unknown} in {where}; known keys: "
                          f"{', '.join(sorted(known))}")
