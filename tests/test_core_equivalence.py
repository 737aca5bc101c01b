"""The compiled core plays the same episodes as the numpy core it replaced.

``tests/_core_reference.py`` is that numpy core, frozen.  Both cores get the same tasks, seeds
and random actions; every slot their positions, headings, velocities, observations, rewards,
collected data, endings, causes and GN data must agree.  They are in fact bit-identical (the
compiled kernels do the same IEEE operations in the same order and leave the transcendental
functions to numpy), which the tolerances below would also let pass at 1e−5 m.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from tests import _core_reference as ref
from uavswarm import Core, TaskSampler, WorldConfig

STATE = ("pos", "heading", "vel", "present", "t", "ended", "success", "cause", "data_collected",
         "episode_return", "connected", "gn_remaining")
RESULT = ("collector_obs", "intruder_obs", "collector_reward", "intruder_reward", "collected",
          "terminated", "active", "done")


def _same(new, old, what: str) -> None:
    new, old = np.asarray(new), np.asarray(old)
    assert new.shape == old.shape, what
    if new.dtype.kind == "f":
        tol = 1e-5 if what in ("pos", "vel") else 1e-6
        np.testing.assert_allclose(new, old, rtol=0, atol=tol, err_msg=what)
        assert np.array_equal(new, old), f"{what}: not bit-identical"
    else:
        np.testing.assert_array_equal(new, old, err_msg=what)


def _replay(cfg: WorldConfig, B: int, steps: int, seed: int, autoreset: bool,
            intruder_actions: bool = False) -> int:
    """Play ``steps`` slots of B rows through both cores; returns the episodes that ended."""
    tasks = TaskSampler(cfg).sample(B, seed=seed)
    new, old = Core(cfg, B), ref.Core(cfg, B)
    results = new.reset(tasks, seed=seed), old.reset(tasks, seed=seed)
    rng = np.random.default_rng(seed + 1)
    ended = 0
    for _ in range(steps):
        for name in RESULT:
            _same(getattr(results[0], name), getattr(results[1], name), name)
        for name in STATE:
            _same(getattr(new, name), getattr(old, name), name)
        a = rng.integers(0, cfg.n_actions, (B, cfg.collectors))
        ia = rng.integers(0, cfg.intruder_headings, (B, cfg.intruders)) \
            if intruder_actions else None
        results = new.step(a, ia, autoreset=autoreset), old.step(a, ia, autoreset=autoreset)
        ended += int(results[0].terminated.sum())
    return ended


def test_ten_thousand_random_episodes_match_the_numpy_core():
    """10,000 rows, each playing its random episodes to the end (autoreset: later slots start
    new ones), in the paper's world."""
    cfg = WorldConfig()
    ended = _replay(cfg, 10_000, cfg.horizon + 10, seed=0, autoreset=True)
    assert ended >= 10_000  # every row's first episode ended, many later ones too


@pytest.mark.parametrize("changes", [
    {"collectors": 3, "intruders": 2, "max_sensed": 4},
    {"collectors": 2, "intruders": 0, "collision_check": "endpoint"},
    {"collectors": 1, "intruders": 5, "intruder_reward": "avoid", "knows_center": True},
    {"collectors": 4, "intruders": 1, "max_sensed": 0, "intruder_reward": "pursue"},
])
def test_other_worlds_match_the_numpy_core(changes):
    cfg = dataclasses.replace(WorldConfig(), **changes)
    assert _replay(cfg, 500, cfg.horizon + 5, seed=3, autoreset=True, intruder_actions=True) > 0


def test_frozen_rows_and_float64_match_the_numpy_core():
    """Without autoreset, done rows stay frozen; a float64 core matches too."""
    cfg = WorldConfig()
    _replay(cfg, 300, cfg.horizon + 3, seed=5, autoreset=False)
    tasks = TaskSampler(cfg).sample(50, seed=1)
    new, old = Core(cfg, 50, dtype=np.float64), ref.Core(cfg, 50, dtype=np.float64)
    new.reset(tasks, seed=2), old.reset(tasks, seed=2)
    rng = np.random.default_rng(0)
    for _ in range(cfg.horizon):
        a = rng.integers(0, cfg.n_actions, (50, cfg.collectors))
        r0, r1 = new.step(a, autoreset=True), old.step(a, autoreset=True)
        for name in RESULT:
            _same(getattr(r0, name), getattr(r1, name), name)
    _same(new.pos, old.pos, "pos")
