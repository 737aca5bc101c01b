"""Tasks and the task distribution p(T) (paper §II.B, §V.A; docs/model.md §1).

A *task* is data: where the ground nodes (GNs) are, how much data each holds, the cluster centre
they were drawn around, and the channel constants (P, σ², Γ, H_v).  The intruders' starting
points are *not* part of a task's data: by default they are drawn at every episode's reset, so
two episodes of one task see different intruder trajectories (the paper: "different
trajectories of other UAVs").  With ``intruder_paths = "per_task"`` they follow from the task
instead: ``Task.seed``, a digest of the task's data, seeds its intruders' starts and walks
(docs/model.md §7).

Tasks are reproducible from a seed (``TaskSampler(cfg).sample(n, seed)``) and serialisable to
JSON (``save_tasks`` / ``load_tasks``), so a task set can be saved and shared.
"""

from __future__ import annotations

import hashlib
import json
import math
import numbers
import os
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from .config import (
    MAX_DATA,
    MAX_ID_BITS,
    MAX_LENGTH,
    MAX_TASK_SET,
    WHY_LENGTH,
    ConfigError,
    WorldConfig,
    check_channel,
    check_value,
)

TASK_FORMAT = "uavswarm-tasks/1"
MAX_GNS = 2 ** MAX_ID_BITS
"""Most GNs of a task: as many as ``WorldConfig.id_bits`` can name at its largest."""

_UMASK = os.umask(0o022)  # the process's umask, read once (os.umask can only swap it)
os.umask(_UMASK)


def _check_array(name: str, arr: np.ndarray, lo: float, hi: float, why: str) -> None:
    """Every value of ``arr`` finite and in [lo, hi]; the error names the first one that is not
    and, past ``hi`` (a bound of ``uavswarm.config``), ``why``."""
    if not np.all(np.isfinite(arr)):
        raise ConfigError(f"{name} must be finite, got {arr.tolist()}")
    shown = arr.tolist() if arr.size <= 20 else f"an array of shape {list(arr.shape)}"
    for bad, text in ((arr < lo, f">= {lo:g}"), (arr > hi, f"<= {hi:g} ({why})")):
        if bad.any():
            raise ConfigError(f"{name} must be {text}, got {float(arr[bad][0])!r} in "
                              f"{shown}")


@dataclass(frozen=True, eq=False)
class Task:
    """One data-collection task.

    Attributes:
        gn_positions: [G, 2] GN positions, metres.
        gn_data: [G] data each GN holds at the start (rate × slot units).
        cluster_center: [2] centre the GNs were drawn around, metres.
        tx_power, noise_power, path_loss_exponent, altitude: the channel (P W, σ² W, Γ, H_v m).
    """

    gn_positions: np.ndarray
    gn_data: np.ndarray
    cluster_center: np.ndarray
    tx_power: float = 0.1
    noise_power: float = 1e-6
    path_loss_exponent: float = 4.0
    altitude: float = 10.0

    def __post_init__(self) -> None:
        pos = np.array(self.gn_positions, dtype=np.float64, copy=True)
        data = np.array(self.gn_data, dtype=np.float64, copy=True)
        centre = np.array(self.cluster_center, dtype=np.float64, copy=True)
        if pos.ndim != 2 or pos.shape[1] != 2 or pos.shape[0] < 1:
            raise ConfigError(f"gn_positions must have shape [G>=1, 2], got {pos.shape}")
        if pos.shape[0] > MAX_GNS:
            raise ConfigError(f"a task holds at most 2^{MAX_ID_BITS} = {MAX_GNS} GNs (the most "
                              f"that id_bits can name), got {pos.shape[0]}")
        if data.shape != (pos.shape[0],):
            raise ConfigError(f"gn_data must have shape [{pos.shape[0]}], got {data.shape}")
        if centre.shape != (2,):
            raise ConfigError(f"cluster_center must have shape [2], got {centre.shape}")
        _check_array("gn_positions", pos, -MAX_LENGTH, MAX_LENGTH, WHY_LENGTH)
        _check_array("gn_data", data, 0, MAX_DATA, "rewards and returns are float32")
        _check_array("cluster_center", centre, -MAX_LENGTH, MAX_LENGTH, WHY_LENGTH)
        for name in ("tx_power", "noise_power", "path_loss_exponent", "altitude"):
            v = getattr(self, name)
            if (isinstance(v, bool) or not isinstance(v, numbers.Real) or not math.isfinite(v)
                    or v <= 0):
                raise ConfigError(f"{name} must be a positive number, got {v!r}")
            object.__setattr__(self, name, float(v))
        check_value("altitude", self.altitude, WorldConfig.rules("altitude"))
        check_channel(self.tx_power, self.noise_power, self.altitude)
        for arr in (pos, data, centre):
            arr.setflags(write=False)
        object.__setattr__(self, "gn_positions", pos)
        object.__setattr__(self, "gn_data", data)
        object.__setattr__(self, "cluster_center", centre)

    @cached_property
    def seed(self) -> int:
        """The task's own seed, in [0, 2^63): the first 8 bytes of the SHA-256 of its JSON
        (``to_dict``, keys sorted), little-endian, shifted right by one bit, so equal tasks
        have equal seeds in every process and any change of a GN, of the data or of the
        channel gives another seed.  It seeds the
        intruders' paths under ``intruder_paths = "per_task"``."""
        text = json.dumps(self.to_dict(), sort_keys=True).encode("utf-8")
        return int.from_bytes(hashlib.sha256(text).digest()[:8], "little") >> 1

    @property
    def n_gns(self) -> int:
        return int(self.gn_positions.shape[0])

    def check_fits(self, cfg: WorldConfig) -> None:
        """Raise if this task cannot be played in ``cfg``'s world: more GNs than IDs, or a
        cluster centre outside the area (the ``knows_center`` observation reads it)."""
        if self.n_gns > 2 ** cfg.id_bits:
            raise ConfigError(f"task has {self.n_gns} GNs, more than 2^id_bits = "
                              f"{2 ** cfg.id_bits} IDs (id_bits={cfg.id_bits})")
        c = self.cluster_center
        if np.any(c < 0) or np.any(c > cfg.area_size):
            raise ConfigError(f"cluster_center {c.tolist()} lies outside the area "
                              f"[0, {cfg.area_size}]²")

    def to_dict(self) -> dict[str, Any]:
        return {"gn_positions": self.gn_positions.tolist(), "gn_data": self.gn_data.tolist(),
                "cluster_center": self.cluster_center.tolist(), "tx_power": self.tx_power,
                "noise_power": self.noise_power, "path_loss_exponent": self.path_loss_exponent,
                "altitude": self.altitude}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Task:
        if not isinstance(d, dict):
            raise ConfigError(f"a task must be a mapping, got {d!r}")
        known = {"gn_positions", "gn_data", "cluster_center", "tx_power", "noise_power",
                 "path_loss_exponent", "altitude"}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ConfigError(f"unknown task key(s) {unknown}; known: {sorted(known)}")
        missing = sorted({"gn_positions", "gn_data", "cluster_center"} - set(d))
        if missing:
            raise ConfigError(f"task lacks key(s) {missing}")
        return cls(**d)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Task):
            return NotImplemented
        return self.to_dict() == other.to_dict()

    def __repr__(self) -> str:
        c = self.cluster_center
        return (f"Task(G={self.n_gns}, centre=({c[0]:.1f}, {c[1]:.1f}), P={self.tx_power:g}, "
                f"σ²={self.noise_power:g}, Γ={self.path_loss_exponent:g}, H={self.altitude:g})")


class TaskSampler:
    """Draws tasks from p(T): G ~ U{gn_min..gn_max}, centre ~ U([0,L]²), GN ~ N(centre, σ_c²I)
    clipped to the area, every GN holding ``gn_data``; channel constants from the config or,
    where a ``*_range`` is set, uniformly from it (σ² log-uniformly)."""

    def __init__(self, cfg: WorldConfig | None = None) -> None:
        self.cfg = cfg or WorldConfig()

    def sample_one(self, rng: np.random.Generator) -> Task:
        cfg = self.cfg
        g = int(rng.integers(cfg.gn_min, cfg.gn_max + 1))
        centre = rng.uniform(0.0, cfg.area_size, size=2)
        pos = np.clip(centre + cfg.cluster_std * rng.standard_normal((g, 2)), 0.0, cfg.area_size)

        def draw(name: str, log: bool = False) -> float:
            r = getattr(cfg, name + "_range")
            if r is None:
                return float(getattr(cfg, name))
            if log:
                return float(np.exp(rng.uniform(np.log(r[0]), np.log(r[1]))))
            return float(rng.uniform(r[0], r[1]))

        return Task(gn_positions=pos, gn_data=np.full(g, cfg.gn_data), cluster_center=centre,
                    tx_power=draw("tx_power"), noise_power=draw("noise_power", log=True),
                    path_loss_exponent=draw("path_loss_exponent"), altitude=draw("altitude"))

    def sample(self, n: int, seed: int | np.random.Generator | None = None) -> list[Task]:
        """``n`` tasks, reproducible from ``seed``."""
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
            raise ConfigError(f"number of tasks must be a non-negative integer, got {n!r}")
        if n > MAX_TASK_SET:
            raise ConfigError(f"number of tasks must be <= {MAX_TASK_SET} (more would exhaust "
                              f"memory), got {n!r}")
        rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
        return [self.sample_one(rng) for _ in range(int(n))]


def save_tasks(tasks: Sequence[Task], path: str | Path, meta: dict | None = None) -> None:
    """Write a task set as JSON, atomically (a temp file renamed into place)."""
    doc = {"format": TASK_FORMAT, "meta": meta or {}, "tasks": [t.to_dict() for t in tasks]}
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent if str(path.parent) else ".", suffix=".tmp")
    try:
        os.fchmod(fd, 0o666 & ~_UMASK)  # mkstemp's 0600 would hide the file from other users
        with os.fdopen(fd, "w") as fh:
            json.dump(doc, fh)
        os.replace(tmp, path)
    except OSError as e:  # a full disk or a file-size limit names no file: name this one
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise OSError(e.errno, e.strerror, str(path)) from e
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def load_tasks(path: str | Path) -> list[Task]:
    """Read a task set written by :func:`save_tasks`; a malformed file is a clear error."""
    try:
        with open(path, encoding="utf-8") as fh:
            doc = json.load(fh)
    except ValueError as e:  # JSONDecodeError and UnicodeDecodeError
        raise ConfigError(f"{path} is not a valid task file: {e}") from None
    if not isinstance(doc, dict) or doc.get("format") != TASK_FORMAT:
        raise ConfigError(f"{path} is not a uavswarm task file (format {TASK_FORMAT!r} expected)")
    if not isinstance(doc.get("tasks"), list):
        raise ConfigError(f"{path}: 'tasks' must be a list of tasks")
    tasks = []
    for i, t in enumerate(doc["tasks"]):
        try:
            tasks.append(Task.from_dict(t))
        except (ConfigError, TypeError, ValueError) as e:
            raise ConfigError(f"{path}: task {i}: {e}") from None
    return tasks
