"""Compiling the numba kernels ahead of the first run: ``python -m scenarios.warmup``.

The kernels (``uavswarm._kernels``, ``agents._kernels``) are compiled on their first call and
cached by numba (``cache=True``), in ``NUMBA_CACHE_DIR`` when it is set, else in the
``__pycache__`` folder beside their source when that is writable (an editable install, a
checkout), else in numba's per-user cache folder (``~/.cache/numba``: where a read-only
site-packages sends them).  Later processes load them from there until the kernels' source
changes.  Compiling them all takes tens of seconds, which without this step the first command
pays in its first iteration.

This module pays it at install time instead (``bootstrap.py`` runs it after an install and
whenever the kernels' source changed): it runs :data:`TINY`, a reproduction of the main job's
scenario (``paper_adapt``'s quick preset) shrunk to one iteration of every method on two tasks,
into a temporary folder, so that every kernel the main job calls is compiled with the argument
types the main job gives it, and matplotlib's font cache, which its first figure would build,
is built too.  Nothing is kept but those caches.  The kernels the main job does not call
(``Core.step``'s autoreset, several collectors' partners, the other sensed frames, the
proximity penalty) compile on their first use, about a second each.  Choice: a whole tiny
reproduction rather than a list of kernel calls, so that no kernel or signature the main job
reaches is missed when the code changes.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

from .reproduce import reproduce
from .scenario import load_scenario

SCENARIO, PRESET = "paper_adapt", "quick"
"""The main job's scenario and preset (``bootstrap.py reproduce``)."""
TINY = ("tasks.n_train=2", "tasks.n_validation=1", "tasks.n_eval=2", "train.meta_batch=2",
        "train.inner_updates=1", "train.episodes=2", "train.iterations=1",
        "train.vanilla_iterations=1", "train.checkpoint_every=1", "train.validate_every=1",
        "train.validation_updates=1", "train.validation_episodes=2", "eval.updates=1",
        "eval.episodes=2", "eval.eval_episodes=2")
"""The overrides that shrink the main job to one iteration per method on two tasks."""


def warm_up(scenario: str = SCENARIO, preset: str | None = PRESET) -> float:
    """Run ``scenario`` (with ``preset``) shrunk by :data:`TINY` into a temporary folder,
    silently; return its wall seconds."""
    t0 = time.perf_counter()
    scn = load_scenario(scenario, list(TINY), preset)
    with tempfile.TemporaryDirectory(prefix="uavswarm-warmup-") as tmp:
        reproduce(scn, Path(tmp), progress=False, log=lambda *a, **k: None, threads=1)
    return time.perf_counter() - t0


def main() -> int:
    print(f"compiling the kernels (a tiny {SCENARIO} reproduction) ...", flush=True)
    print(f"compiled and cached in {warm_up():.1f} s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
