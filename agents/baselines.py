"""Scripted policies: the study's built-in collectors and intruder, and the benchmark's oracle.

All follow the ``Policy`` protocol of ``agents.protocol`` (``act(obs [B, D], rng) -> [B]``
int64) and are played by ``agents.rollout.rollout`` like any learned policy.

- :class:`StraightToGoal` (collector): turns towards the final area's centre, as far as the
  largest turn allows; it reads only its own position and heading and avoids nothing, so its
  collision rate measures how often the traffic is in the way.
- :class:`RandomCollector` (collector): a uniform turn every slot.
- :class:`Avoider` (collector): flies like ``StraightToGoal`` but, reading only its own
  observation (its position and heading, and the sensed UAVs' positions and velocities), turns
  away from a move that could pass within ``margin`` metres of a sensed UAV during the slot.
  It and the ``Pursuer`` read the sensed positions in every ``sensed_frame``; in ``"ego_cpa"``,
  which holds the closest approach instead of the velocity, the Avoider takes the speed that
  ``uavswarm.layout.sensed_offset`` recovers from it (the own speed for a receding UAV).
- :class:`NoTurn` (collector): the middle action every slot (no turn when ``n_actions`` is odd):
  from the start, the diagonal to the final area.
- :class:`NearestGNOracle` (collector, *privileged*): reads every GN's position and remaining
  data from the core it is bound to, flies to the nearest GN that still has data and heads for
  the final area's centre once every GN is empty or the slots left are just enough to get
  there (+3).  It bounds what a collector could collect (``benchmarks/oracle_headroom.py``).
- :class:`Pursuer` (intruder): heads for the nearest UAV it senses (collector or intruder: the
  observation does not tell them apart), else walks randomly.

:func:`intruder_policy` reads any intruder policy (a scripted name, an intruder checkpoint, an
import path ``package.module:factory`` of the user's own code, a policy object) and checks it
against the intruders' spaces (:func:`check_fits`): the one reader behind the commands'
``--intruder-policy`` and the columns of ``uavswarm matrix``.
"""

from __future__ import annotations

import importlib
import os
import re
import sys
from typing import Any

import numpy as np

from uavswarm.config import ConfigError, WorldConfig
from uavswarm.core import BORDER_TOLERANCE, Core, intruder_obs_dim, random_walk_actions
from uavswarm.layout import observation_layout, sensed_offset
from uavswarm.tasks import TaskSampler
from uavswarm.wrappers import resolve_intruder_policy

from .protocol import Policy


def _wrap(a: np.ndarray) -> np.ndarray:
    """Angles wrapped to [−π, π)."""
    return (a + np.pi) % (2 * np.pi) - np.pi


def _turn_towards(cfg: WorldConfig, want: np.ndarray, heading: np.ndarray) -> np.ndarray:
    """[B] the action whose turn brings ``heading`` closest to ``want`` (radians, [B] each)."""
    turn = _wrap(want - heading)
    return np.abs(turn[:, None] - np.asarray(cfg.turn_angles)[None]).argmin(-1).astype(np.int64)


class _Scripted:
    """A scripted policy of one world (``cfg``); ``repr`` is its class name."""

    def __init__(self, cfg: WorldConfig) -> None:
        self.cfg = cfg

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"


class StraightToGoal(_Scripted):
    """Collector baseline: the turn that points it most nearly at the final area's centre."""

    def act(self, obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        cfg, lay = self.cfg, observation_layout(self.cfg, "collector")
        obs = np.asarray(obs, dtype=np.float64)
        x = obs[:, lay.position.start] * cfg.area_size
        y = obs[:, lay.position.start + 1] * cfg.area_size
        gx, gy = cfg.final_area_center
        return _turn_towards(cfg, np.arctan2(gy - y, gx - x), obs[:, lay.heading.start] * np.pi)


class Avoider(_Scripted):
    """Collector baseline that avoids what it senses, from its own observation only.

    Every slot it scores each allowed turn by its *clearance*: the least, over the sensed UAVs
    and over the slot (``samples`` points s ∈ [0, 1] of the straight move), of the distance
    between the collector at s and the sensed UAV's current point, minus the distance that UAV
    can fly by s at the speed it last flew (``|v|·collector_step`` metres per slot, from its
    observed velocity).  That is the closest approach to the disc the UAV can reach, whatever
    heading it takes: the paper's intruders draw a fresh heading every slot, so their last
    velocity tells their speed, not their next direction.  A UAV that is not sensed does not
    count (clearance +inf); clearances above ``margin`` (metres) count as equal.  It takes the
    turn of the largest clearance, ties broken by the turn closest to the final area's centre
    (the one ``StraightToGoal`` takes, so without a sensed UAV within reach it flies exactly
    like it).  A turn whose end point leaves the serving area is never taken, one after which
    every turn would leave it (a corner trap) only when nothing else is left; a point inside
    the final area is never a trap (the episode ends there).  Collision is closer than 2·r_u,
    so a clearance below 2·r_u = 1 m means the UAV could hit it (docs/model.md §3).
    """

    def __init__(self, cfg: WorldConfig, margin: float = 4.0, samples: int = 21) -> None:
        super().__init__(cfg)
        if not margin > 0 or samples < 2:
            raise ConfigError(f"Avoider needs margin > 0 and samples >= 2, got {margin!r}, "
                              f"{samples!r}")
        self.margin, self.samples = float(margin), int(samples)

    def act(self, obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        cfg, lay = self.cfg, observation_layout(self.cfg, "collector")
        obs = np.asarray(obs, dtype=np.float64)
        pos = obs[:, lay.position] * cfg.area_size  # [B, 2] metres
        heading = obs[:, lay.heading.start] * np.pi
        gx, gy = cfg.final_area_center
        want = np.arctan2(gy - pos[:, 1], gx - pos[:, 0])
        turns = np.asarray(cfg.turn_angles)
        off_goal = np.abs(_wrap(want - heading)[:, None] - turns[None])  # as _turn_towards
        new_heading = heading[:, None] + turns[None]  # [B, A]
        move = cfg.collector_step * np.stack([np.cos(new_heading), np.sin(new_heading)], -1)
        score = np.minimum(self._clearance(obs, pos, move), self.margin)
        end = pos[:, None] + move  # [B, A, 2]
        score = np.where(self._trapped(end, new_heading), -1e9, score)
        score = np.where(self._leaves(end), -np.inf, score)
        best = score.max(1, keepdims=True)
        return np.where(score >= best - 1e-9, off_goal, np.inf).argmin(1).astype(np.int64)

    def _clearance(self, obs: np.ndarray, pos: np.ndarray, move: np.ndarray) -> np.ndarray:
        """[B, A] each turn's clearance (metres) from the sensed UAVs (see the class)."""
        cfg, lay = self.cfg, observation_layout(self.cfg, "collector")
        s = np.linspace(0.0, 1.0, self.samples)
        path = pos[:, None, None] + s[None, None, :, None] * move[:, :, None]  # [B, A, S, 2]
        clear = np.full(move.shape[:2], np.inf)
        for k in range(cfg.max_sensed):
            slot = lay.slot(k)
            other = obs[:, [slot.x, slot.y]] * cfg.area_size
            if lay.relative:  # sensed_frame = "relative": Δ from own position
                other = other + pos
            elif lay.ego or lay.cpa:  # the offset in the own heading frame, rotated back
                other = pos + np.stack(sensed_offset(cfg, lay, obs, k)[:2], -1)
            v = sensed_offset(cfg, lay, obs, k)[2:] if lay.cpa else (obs[:, slot.vx],
                                                                      obs[:, slot.vy])
            speed = np.hypot(*v) * cfg.collector_step  # ego_cpa: recovered from the approach
            gap = np.linalg.norm(path - other[:, None, None], axis=-1) - s * speed[:, None, None]
            sensed = obs[:, slot.present] > 0.5
            clear = np.minimum(clear, np.where(sensed[:, None], gap.min(-1), np.inf))
        return clear

    def _leaves(self, end: np.ndarray) -> np.ndarray:
        """[B, A] the end point ``end`` [B, A, 2] lies outside the serving area (would be lost:
        beyond [0, L]² by more than the core's ``BORDER_TOLERANCE``)."""
        L = self.cfg.area_size
        return ((end < -BORDER_TOLERANCE) | (end > L + BORDER_TOLERANCE)).any(-1)

    def _trapped(self, end: np.ndarray, new_heading: np.ndarray) -> np.ndarray:
        """[B, A] every turn from ``end`` [B, A, 2] at ``new_heading`` [B, A] leaves the area,
        and ``end`` is not inside the final area."""
        cfg = self.cfg
        h2 = new_heading[..., None] + np.asarray(cfg.turn_angles)
        end2 = end[:, :, None] + cfg.collector_step * np.stack([np.cos(h2), np.sin(h2)], -1)
        home = (end >= cfg.area_size - cfg.final_area_size).all(-1)
        return self._leaves(end2).all(-1) & ~home


class RandomCollector(_Scripted):
    """Collector baseline: a uniformly random turn every slot."""

    def act(self, obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        return rng.integers(0, self.cfg.n_actions, size=len(obs)).astype(np.int64)


class NoTurn(_Scripted):
    """Collector baseline: always the middle action ``n_actions // 2``."""

    def act(self, obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        return np.full(len(obs), self.cfg.n_actions // 2, np.int64)


class NearestGNOracle(_Scripted):
    """Privileged collector: nearest GN with data first, then home (see the module docstring).

    It reads the state of ``core`` (positions and headings of its collectors, GN positions and
    remaining data, the slot), not the observations, so it must be played on that core:
    ``rollout(cfg, tasks, NearestGNOracle(cfg, core), E, seed, core=core)`` with
    ``core.B = len(tasks)·E``; ``obs`` only gives the batch size (rows ``b·C + c``).
    """

    def __init__(self, cfg: WorldConfig, core: Core) -> None:
        super().__init__(cfg)
        self.core = core

    def act(self, obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        cfg, core, C = self.cfg, self.core, self.cfg.collectors
        if len(obs) != core.B * C:
            raise ConfigError(f"NearestGNOracle is bound to a core of {core.B} rows x {C} "
                              f"collectors, got {len(obs)} observations")
        pos = core.pos[:, :C].reshape(-1, 2)  # [B·C, 2], row b·C + c
        heading = core.heading[:, :C].reshape(-1)
        gp, rem, t = (np.repeat(a, C, axis=0) for a in (core.gn_pos, core.gn_remaining, core.t))
        d = np.linalg.norm(gp - pos[:, None], axis=-1) + np.where(rem > 1e-9, 0, np.inf)
        j, has = d.argmin(1), np.isfinite(d.min(1))
        fa = np.asarray(cfg.final_area_center)
        need = np.linalg.norm(fa - pos, axis=-1) / cfg.collector_step + 3
        home = ~has | (cfg.horizon - t <= need)
        tgt = np.where(home[:, None], fa, gp[np.arange(len(pos)), j])
        want = np.arctan2(tgt[:, 1] - pos[:, 1], tgt[:, 0] - pos[:, 0])
        # the residual turn is wrapped per action (StraightToGoal wraps before subtracting)
        turns = np.asarray(cfg.turn_angles)
        return np.abs(_wrap(want[:, None] - heading[:, None] - turns[None])).argmin(1)


class Pursuer(_Scripted):
    """Intruder: flies the heading closest to the nearest sensed UAV; random walk otherwise."""

    def act(self, obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        cfg, lay = self.cfg, observation_layout(self.cfg, "intruder")
        obs = np.asarray(obs, dtype=np.float64)
        n = cfg.intruder_headings
        walk = random_walk_actions(rng, (len(obs),), cfg)
        if cfg.max_sensed == 0:
            return walk.astype(np.int64)
        near = lay.slot(0)  # the nearest sensed UAV
        present = obs[:, near.present] > 0.5
        dx, dy = sensed_offset(cfg, lay, obs, 0)[:2]  # in any sensed_frame
        k = np.round(np.arctan2(dy, dx) / (2 * np.pi / n)).astype(np.int64) % n
        return np.where(present, k, walk).astype(np.int64)


BUILTIN_COLLECTORS = {"straight": StraightToGoal, "random": RandomCollector,
                      "avoider": Avoider, "oracle": NearestGNOracle}
"""The collectors ``[study] collector`` and ``[study] baselines`` name."""


def baseline_collector(name: str, cfg: WorldConfig, core: Core | None = None) -> Policy:
    """The built-in collector ``name`` (``BUILTIN_COLLECTORS``) for world ``cfg``; the
    privileged ``oracle`` reads the state of ``core`` and must be played on it."""
    if name not in BUILTIN_COLLECTORS:
        raise ConfigError(f"unknown built-in collector {name!r}; known: "
                          + ", ".join(BUILTIN_COLLECTORS))
    if name == "oracle":
        if core is None:
            raise ConfigError("the built-in collector 'oracle' needs the core it plays on")
        return NearestGNOracle(cfg, core)
    return BUILTIN_COLLECTORS[name](cfg)


INTRUDER_POLICIES = ("random_walk", "pursuer")
"""The intruder policies :func:`intruder_policy` knows by name (besides a checkpoint's path and
an import path)."""
IMPORT_PATH = re.compile(r"[A-Za-z_][\w.]*:[A-Za-z_]\w*")
"""``package.module:factory``: an intruder policy of the user's own code."""


def intruder_policy(which: Any, cfg: WorldConfig, *, greedy: bool = True) -> Any:
    """The intruder policy ``which`` for world ``cfg``: the one reader of intruder policies,
    for the commands' ``--intruder-policy`` / ``--intruder-checkpoint``, the columns of
    ``uavswarm matrix`` and Python callers.  ``which`` is

    - a name of ``INTRUDER_POLICIES``: ``"random_walk"`` (the paper's,
      ``uavswarm.RandomWalk``; None too) or ``"pursuer"`` (:class:`Pursuer`);
    - the path of an intruder checkpoint (``.pt``: the ``intruders.pt`` of ``uavswarm train
      --algo pursuit`` or of a ``uavswarm reproduce`` of intruders), played greedily unless
      ``greedy=False`` (the commands sample, as the intruders were trained).  A collector's
      checkpoint is refused, and so is one made for another observation layout than this
      world's intruders';
    - an import path ``package.module:factory`` of the user's own code, importable from the
      working folder (searched first, as ``python -m`` does) or the environment:
      ``factory(cfg)`` returns the policy (``examples/custom_intruder.py``);
    - what ``uavswarm.resolve_intruder_policy`` takes: a policy object, or a factory of one.

    Everything but the two scripted policies is checked against the intruders' spaces before it
    plays (:func:`check_fits`).  Every refusal is one ``ConfigError`` line naming ``which``."""
    label = os.fspath(which) if isinstance(which, os.PathLike) else which
    if cfg.intruders == 0:
        raise ConfigError(f"intruder policy {label!r}: the world has no intruders ([world] "
                          "intruders = 0)")
    if which is None or (isinstance(which, str) and which in INTRUDER_POLICIES):
        return resolve_intruder_policy(Pursuer if which == "pursuer" else which, cfg)
    if isinstance(which, (str, os.PathLike)) and label.endswith(".pt"):
        policy = _from_checkpoint(label, cfg, greedy)
    elif isinstance(which, (str, os.PathLike)):
        policy = resolve_intruder_policy(_imported(label), cfg, name=label)
    else:
        policy = resolve_intruder_policy(which, cfg)
    check_fits(policy, cfg, label)
    return policy


def _from_checkpoint(path: str, cfg: WorldConfig, greedy: bool) -> Any:
    """The policy of intruder checkpoint ``path`` (torch is imported here, on first use: the
    scripted policies need none)."""
    from .checkpoint import CheckpointError, load_checkpoint, policy_from_checkpoint
    from .policy import PolicySpec
    try:
        return policy_from_checkpoint(path, greedy=greedy,
                                      expect_layout=PolicySpec.for_intruder(cfg))
    except CheckpointError as e:
        ck = load_checkpoint(path)  # a missing or corrupt file keeps its own one-line error
        if ck.spec.layout.startswith("collector/") or ck.meta.get("role") == "collector":
            raise ConfigError(f"intruder policy {path!r} is a collector's checkpoint "
                              f"(observation layout {ck.spec.layout!r}), not an intruder "
                              "policy: give an intruders.pt (e.g. of uavswarm reproduce "
                              "pursuing_adversary)") from None
        raise ConfigError(f"intruder policy {path!r} does not fit this world's intruders: "
                          f"{e}") from None


def _imported(spec: str) -> Any:
    """The factory that import path ``spec`` names, the working folder searched first."""
    if not IMPORT_PATH.fullmatch(spec):
        raise ConfigError(f"intruder_policy must be one of {', '.join(INTRUDER_POLICIES)}, an "
                          "intruder checkpoint's path (.pt), an import path "
                          "package.module:factory, a policy with act(obs, rng) or a factory "
                          f"of one, got {spec!r}")
    module, name = spec.split(":")
    cwd = os.getcwd()
    added = cwd not in sys.path
    if added:
        sys.path.insert(0, cwd)
    try:
        mod = importlib.import_module(module)
    except ImportError as e:
        raise ConfigError(f"intruder policy {spec!r}: cannot import module {module!r} "
                          f"({type(e).__name__}: {e})") from None
    finally:
        if added:
            sys.path.remove(cwd)
    factory = getattr(mod, name, None)
    if not callable(factory):
        raise ConfigError(f"intruder policy {spec!r}: module {module!r} has no callable "
                          f"{name!r}")
    return factory


def check_fits(policy: Any, cfg: WorldConfig, label: Any) -> None:
    """Refuse ``policy`` (named ``label`` in the error) unless it fits the intruders' spaces of
    world ``cfg``: a declared ``observation_space`` / ``action_space`` (Gymnasium spaces, e.g.
    a Stable-Baselines3 model's) must be the intruders' (a ``Box`` of D values, ``Discrete`` of
    ``intruder_headings``), and ``act`` called once on real intruder observations (a reset of
    the world, two episodes) must return one integer in ``[0, intruder_headings)`` per row."""
    D, A = intruder_obs_dim(cfg), cfg.intruder_headings
    obs_space, act_space = (getattr(policy, a, None) for a in ("observation_space",
                                                                "action_space"))
    if obs_space is not None and tuple(getattr(obs_space, "shape", ()) or ()) != (D,):
        raise ConfigError(f"intruder policy {label!r} declares the observation space "
                          f"{obs_space}; the intruders observe Box of shape ({D},)")
    if act_space is not None and getattr(act_space, "n", None) != A:
        raise ConfigError(f"intruder policy {label!r} declares the action space {act_space}; "
                          f"the intruders act in Discrete({A})")
    core = Core(cfg, 2)
    obs = core.reset(TaskSampler(cfg).sample(1, seed=0)[0], seed=0).intruder_obs.reshape(-1, D)
    try:
        got = np.asarray(policy.act(obs, np.random.default_rng(0)))
    except Exception as e:  # the user's code: its failure, in one line
        raise ConfigError(f"intruder policy {label!r}: act(obs [{len(obs)}, {D}], rng) failed: "
                          f"{type(e).__name__}: {e}") from None
    whole = got.dtype.kind in "iu" or (got.dtype.kind == "f" and np.all(got == np.round(got)))
    if got.shape != (len(obs),) or not whole or (got.size and (got.min() < 0
                                                                or got.max() >= A)):
        values = (f" values in [{got.min()}, {got.max()}]" if got.size and got.dtype.kind
                  in "iuf" else "")
        raise ConfigError(f"intruder policy {label!r}: act(obs [{len(obs)}, {D}], rng) returned "
                          f"shape {list(got.shape)} dtype {got.dtype}{values}; the intruders "
                          f"need [{len(obs)}] integers in [0, {A})")


__all__ = ["Avoider", "BUILTIN_COLLECTORS", "IMPORT_PATH", "INTRUDER_POLICIES",
           "NearestGNOracle", "NoTurn", "Pursuer", "RandomCollector", "StraightToGoal",
           "baseline_collector", "check_fits", "intruder_policy"]
