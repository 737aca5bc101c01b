"""The ``[matrix]`` table of a scenario (``uavswarm matrix``, ``scenarios.matrix`` describes it),
checked without importing torch: reading a scenario stays light."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from uavswarm.config import ConfigError, check_keys

FACTORS = ("sensing_range", "intruders", "intruder_step")
KEYS = ("factor", "values", "tasks", "episodes", "seeds", "baseline", "collectors",
        "intruders")
METRICS = {"collision_rate": "cause_collision", "data_collected": "data_collected",
           "success_rate": "success_rate"}


@dataclass(frozen=True)
class Matrix:
    """The ``[matrix]`` table, checked (``scenarios.matrix`` describes every key)."""

    factor: str
    values: tuple
    tasks: int
    episodes: int
    seeds: tuple[int, ...]
    baseline: str
    collectors: dict[str, tuple[str, ...]]
    intruders: dict[str, tuple[str, ...]]


def _members(table: Any, key: str) -> dict[str, tuple[str, ...]]:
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


def _positive_int(raw: Mapping, key: str, default: int) -> int:
    v = raw.get(key, default)
    if isinstance(v, bool) or not isinstance(v, int) or v < 1:
        raise ConfigError(f"[matrix] {key} must be a positive integer, got {v!r}")
    return v


def parse_matrix(raw: Mapping[str, Any]) -> Matrix:
    """``[matrix]`` checked; every error names the key and the value."""
    if not raw:
        raise ConfigError("the scenario has no [matrix] table (see scenarios.matrix, e.g. the "
                          "adversary_matrix scenario)")
    check_keys(raw, KEYS, "[matrix]")
    factor = raw.get("factor")
    if factor not in FACTORS:
        raise ConfigError(f"[matrix] factor must be one of {', '.join(FACTORS)}, got "
                          f"{factor!r}")
    values = raw.get("values")
    if not isinstance(values, list) or not values:
        raise ConfigError(f"[matrix] values must be a list of {factor} values, got {values!r}")
    seeds = raw.get("seeds", [0])
    if not isinstance(seeds, list) or not seeds or not all(
            isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in seeds):
        raise ConfigError(f"[matrix] seeds must be a list of seeds >= 0, got {seeds!r}")
    m = Matrix(factor, tuple(values), _positive_int(raw, "tasks", 50),
               _positive_int(raw, "episodes", 10), tuple(seeds),
               str(raw.get("baseline", "random walk")),
               _members(raw.get("collectors"), "collectors"),
               _members(raw.get("intruders"), "intruders"))
    from uavswarm.config import WorldConfig
    for v in m.values:  # each a valid value of the factor (the world's own checks)
        try:
            WorldConfig().replace(**{factor: v})
        except ConfigError as e:
            raise ConfigError(f"[matrix] values: {factor} = {v!r}: {e}") from None
    if m.baseline not in m.intruders:
        raise ConfigError(f"[matrix] baseline = {m.baseline!r} is not a column of "
                          f"[matrix.intruders] ({', '.join(m.intruders)})")
    return m


__all__ = ["FACTORS", "KEYS", "METRICS", "Matrix", "parse_matrix"]
