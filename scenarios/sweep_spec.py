"""What a sweep is: its seeds, grid and cells (``uavswarm sweep``'s options, parsed), before
any of it runs.

A sweep is the product of ``--seeds`` (``0-9``, ``0,3,5``), of ``--algo`` (``train`` only) and of
every ``--grid TABLE.KEY=V1,V2,...`` (each value a ``--set`` literal): one :class:`Cell` per
member, named by its seed, algo and grid point (``s3_fomaml_world.intruders=5``), each with its
own folder ``OUT/cells/<cell>/``.
"""

from __future__ import annotations

import hashlib
import json
import re
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from uavswarm.config import MAX_SEED

from .scenario import ScenarioError, parse_override

COMMANDS = ("reproduce", "train", "study")
"""What a sweep's cells may run."""


class SweepError(ScenarioError):
    """A sweep cannot start: a bad --seeds, --grid or option, or Ray is missing."""


MAX_SEEDS = 10_000
"""The most seeds one ``--seeds`` gives (a sweep of more cells is a typo, not a plan)."""


def parse_seeds(text: str) -> list[int]:
    """``"0-9"``, ``"0,3,5"``, ``"0-2,7"`` → the sorted distinct seeds."""
    seeds: set[int] = set()
    for part in text.split(","):
        m = re.fullmatch(r"\s*(\d+)\s*(?:-\s*(\d+)\s*)?", part)
        if not m:
            raise SweepError(f"--seeds {text!r}: expected seeds and ranges such as 0-9 or "
                             f"0,3,5, got {part.strip()!r}")
        lo, hi = int(m[1]), int(m[2] if m[2] is not None else m[1])
        if hi < lo:
            raise SweepError(f"--seeds {text!r}: the range {lo}-{hi} goes down")
        if hi > MAX_SEED:
            raise SweepError(f"--seeds {text!r}: seed {hi} is above {MAX_SEED} (a seed is a "
                             "signed 64-bit integer)")
        if hi - lo + 1 > MAX_SEEDS - len(seeds):
            raise SweepError(f"--seeds {text!r}: more than {MAX_SEEDS} seeds")
        seeds.update(range(lo, hi + 1))
    return sorted(seeds)


def split_values(text: str) -> list[str]:
    """Split ``v1,v2,...`` at the commas outside brackets and quotes, so that a value can be
    any TOML literal a ``--set`` takes (``[50, 20]``, ``"a,b"``)."""
    out, cur, depth, quote = [], [], 0, ""
    for ch in text:
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            out.append("".join(cur).strip())
            cur = []
            continue
        cur.append(ch)
    out.append("".join(cur).strip())
    return out


def parse_grid(text: str) -> tuple[str, list[str]]:
    """``"world.intruders=1,3"`` → ``("world.intruders", ["1", "3"])``; the key
    is checked as ``--set`` checks it (a known table), the values are checked by the cells."""
    if "=" not in text:
        raise SweepError(f"--grid {text!r}: expected TABLE.KEY=V1,V2,..., e.g. "
                         "world.intruders=1,3,5")
    key, values_text = (s.strip() for s in text.split("=", 1))
    values = split_values(values_text)
    if not all(values):
        raise SweepError(f"--grid {text!r}: an empty value")
    parse_override(f"{key}={values[0]}")
    if len(set(values)) < len(values):
        raise SweepError(f"--grid {text!r}: a value repeats")
    return key, values


@dataclass(frozen=True)
class Cell:
    """One trial: a seed, an algo (train only), a grid point, and the folder it writes."""

    id: str
    seed: int
    grid: tuple[str, ...]
    """The grid point as ``--set`` texts (``("world.intruders=3",)``); empty without --grid."""
    out: str
    algo: str | None = None

    @property
    def grid_label(self) -> str:
        return ", ".join(self.grid) or "(none)"


def _slug(text: str) -> str:
    """A folder-name-safe form of a grid point: the characters of ``[A-Za-z0-9._=+-]`` kept,
    the others ``_``; a long one is cut and suffixed with a hash of the whole."""
    s = re.sub(r"[^A-Za-z0-9._=+,-]", "_", text)
    if len(s) > 80:
        s = s[:70] + "~" + hashlib.sha1(text.encode()).hexdigest()[:8]
    return s


@dataclass
class SweepSpec:
    """What a sweep runs: ``command`` on ``scenario`` (a name or an absolute path) with the
    common ``sets`` and ``preset``, over ``seeds`` x ``algos`` x the ``grid``'s product."""

    scenario: str
    command: str
    seeds: list[int]
    out: Path
    grid: list[tuple[str, list[str]]] = field(default_factory=list)
    sets: list[str] = field(default_factory=list)
    preset: str | None = None
    algos: list[str] = field(default_factory=list)
    cell_args: list[str] = field(default_factory=list)

    def grid_points(self) -> list[tuple[str, ...]]:
        points: list[tuple[str, ...]] = [()]
        for key, values in self.grid:
            points = [p + (f"{key}={v}",) for p in points for v in values]
        return points

    def cells(self) -> list[Cell]:
        cells = []
        for point in self.grid_points():
            for algo in self.algos or [None]:
                for seed in self.seeds:
                    cid = "_".join([f"s{seed}", *([algo] if algo else []),
                                    *([_slug(",".join(point))] if point else [])])
                    cells.append(Cell(cid, seed, point, str(self.out / "cells" / cid), algo))
        seen: dict[str, Cell] = {}
        for c in cells:  # distinct grid values whose folder names would be one (a vs "a")
            if c.id in seen:
                raise SweepError(f"grid points {seen[c.id].grid_label!r} and {c.grid_label!r} "
                                 f"give the same cell folder {c.id!r}; write the values alike")
            seen[c.id] = c
        return cells

    def experiment_name(self, *tune_args: Any) -> str:
        """``<command>-<hash>``: the same sweep (the same cells, arguments and ``tune_args``,
        the options that Tune stores with the experiment) restores the same Tune experiment;
        another sweep into the same OUT starts its own (and still skips the cells done with
        the same command lines; :func:`check_not_stale` refuses those of others)."""
        what = {**{k: v for k, v in asdict(self).items() if k != "out"}, "tune": tune_args}
        digest = hashlib.sha1(json.dumps(what, sort_keys=True, default=str).encode())
        return f"{self.command}-{digest.hexdigest()[:10]}"

    def describe(self) -> str:
        parts = [f"uavswarm {self.command} {self.scenario}"]
        parts += [f"--algo {','.join(self.algos)}"] if self.algos else []
        parts += [f"--preset {self.preset}"] if self.preset else []
        parts += [f"--set {s}" for s in self.sets] + self.cell_args
        return " ".join(parts)


def scenario_ref(ref: str) -> str:
    """A scenario file given by path becomes absolute (Tune starts trials in their own
    folders); a packaged name stays a name."""
    p = Path(ref)
    return str(p.resolve()) if (ref.endswith(".toml") or "/" in ref) and p.is_file() else ref
