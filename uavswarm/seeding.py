"""Seeds: the one check of a seed argument, and the independent random streams of an episode seed.

One episode seed ``e`` drives every random draw of an episode: the core draws the intruder starts
from ``default_rng(e)`` itself; everything else draws from a *child stream*
``SeedSequence(e, spawn_key=(key,))`` (:func:`stream`), independent of ``default_rng(e)`` and of
the other children.  The keys are listed here so that no two users pick the same one.
"""

from __future__ import annotations

import numpy as np

from .config import ConfigError

TASK_STREAM = 0
"""Child stream of the episode seed that draws the task (when the reset gives none)."""
ACTION_STREAM = 1
"""Child stream that plays agents whose action is missing from ``step`` (random walk)."""
SEED_STREAM = 2
"""Child stream of a ``reset(seed=s)`` that draws the episode seeds of later unseeded resets."""
SCRIPT_STREAM = 3
"""Child stream that ``wrappers.ScriptedAgents`` gives its policies after ``reset(seed=s)``."""
WALK_STREAM = 4
"""Child stream of ``Core.reset(seeds=...)`` that reseeds the core's own generator (random walk,
autoreset starts)."""
PATH_STREAM = 5
"""Child stream of a task's seed (``Task.seed``) that draws its intruders' starts and walks when
``intruder_paths = "per_task"`` (``uavswarm.core.task_paths``)."""


def check_seed(value, name: str = "seed", allow_none: bool = True) -> int | None:
    """``value`` as a non-negative Python int (``None`` passes through when ``allow_none``);
    else a ``ConfigError`` naming ``name`` and the value.

    Bools and floats are refused even when integral.  Callers check seeds before they change
    any state: numpy's own error would come only once the seed is used."""
    if value is None and allow_none:
        return None
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) \
            or value < 0:
        allowed = "None or a non-negative integer" if allow_none else "a non-negative integer"
        raise ConfigError(f"{name} must be {allowed}, got {value!r}")
    return int(value)


def stream(seed: int, key: int) -> np.random.Generator:
    """Generator of child stream ``key`` of seed ``seed`` (``SeedSequence(seed, spawn_key=(key,))``,
    independent of ``default_rng(seed)`` and of the other children)."""
    return np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(key,)))
