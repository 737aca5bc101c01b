"""Playing any collector policy on the batched core, with the trajectories recorded.

``agents.rollout.rollout`` plays the stacked MLP and records what a learner needs (observations,
log-probability inputs).  The study and the trajectory plots need something else: any
``Policy`` as the collector (a built-in baseline or a checkpoint), and where every UAV was in
every slot.  :func:`play` draws its randomness exactly as ``rollout`` does, so a greedy
``TorchPolicy`` played here gives the same episodes as ``rollout(..., greedy=True)`` with the
same seed (tested).

Built-in policies (the ``Policy`` protocol, ``act(obs [B, D], rng) -> [B]``):

- :class:`StraightToGoal` (collector): turns towards the final area's centre, as far as the
  largest turn allows; it reads only its own position and heading and avoids nothing, so its
  collision rate measures how often the traffic is in the way.
- :class:`RandomCollector` (collector): a uniform turn every slot.
- :class:`Pursuer` (intruder): heads for the nearest UAV it senses (collector or intruder: the
  observation does not tell them apart), else walks randomly.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from agents.protocol import Policy
from agents.rollout import IntruderPolicies, intruder_actions, intruder_groups
from uavswarm.config import ConfigError, WorldConfig
from uavswarm.core import CAUSES, Core
from uavswarm.tasks import Task


class StraightToGoal:
    """Collector baseline: the turn that points it most nearly at the final area's centre."""

    def __init__(self, cfg: WorldConfig) -> None:
        self.cfg = cfg
        self.turns = np.asarray(cfg.turn_angles)

    def act(self, obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        cfg = self.cfg
        obs = np.asarray(obs, dtype=np.float64)
        x, y = obs[:, 0] * cfg.area_size, obs[:, 1] * cfg.area_size
        heading = obs[:, 4] * np.pi
        gx, gy = cfg.final_area_center
        want = np.arctan2(gy - y, gx - x)
        turn = (want - heading + np.pi) % (2 * np.pi) - np.pi
        return np.abs(turn[:, None] - self.turns[None]).argmin(-1).astype(np.int64)

    def __repr__(self) -> str:
        return "StraightToGoal()"


class RandomCollector:
    """Collector baseline: a uniformly random turn every slot."""

    def __init__(self, cfg: WorldConfig) -> None:
        self.cfg = cfg

    def act(self, obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        return rng.integers(0, self.cfg.n_actions, size=len(obs)).astype(np.int64)

    def __repr__(self) -> str:
        return "RandomCollector()"


class Pursuer:
    """Intruder: flies the heading closest to the nearest sensed UAV; random walk otherwise."""

    def __init__(self, cfg: WorldConfig) -> None:
        self.cfg = cfg

    def act(self, obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        cfg = self.cfg
        obs = np.asarray(obs, dtype=np.float64)
        n = cfg.intruder_headings
        walk = rng.integers(0, n, size=len(obs))
        if cfg.max_sensed == 0:
            return walk.astype(np.int64)
        first = 4  # intruder layout: x/L, y/L, Φ/π, t/T, then the sensed UAVs, nearest first
        present = obs[:, first] > 0.5
        dx = (obs[:, first + 1] - obs[:, 0]) * cfg.area_size
        dy = (obs[:, first + 2] - obs[:, 1]) * cfg.area_size
        k = np.round(np.arctan2(dy, dx) / (2 * np.pi / n)).astype(np.int64) % n
        return np.where(present, k, walk).astype(np.int64)

    def __repr__(self) -> str:
        return "Pursuer()"


@dataclass
class Played:
    """K tasks × M collector-episodes (``M = E·C``, episode-major) of one policy.

    Attributes:
        data_collected, success, cause, episode_return, length: [K, M] per episode.
        positions: [K, E, T+1, U, 2] every UAV's position in every slot (metres), when
            recorded; slot 0 is the start.  ``present`` [K, E, T+1, U] marks UAVs in the world.
        tasks: the K tasks.
    """

    data_collected: np.ndarray
    success: np.ndarray
    cause: np.ndarray
    episode_return: np.ndarray
    length: np.ndarray
    tasks: list[Task]
    positions: np.ndarray | None = None
    present: np.ndarray | None = None
    snapshots: dict[int, list] = field(default_factory=dict)
    """``{row b: [uavswarm.render.Snapshot per slot]}`` for the rows asked for (row
    ``b = k·E + e``)."""

    def cause_rate(self, name: str) -> np.ndarray:
        """[K] fraction of each task's episodes that ended by ``name`` (see ``CAUSES``)."""
        return (self.cause == CAUSES.index(name)).mean(-1)


def play(cfg: WorldConfig, tasks: Sequence[Task], collector: Policy, episodes: int,
         seed: int | np.random.Generator, *, intruders: IntruderPolicies = None,
         record: bool = False, snapshot_rows: Sequence[int] = ()) -> Played:
    """Play ``episodes`` episodes of each task with ``collector`` flying every collector.

    Args:
        cfg: the world.
        tasks: K tasks.
        collector: a ``Policy`` for collector observations.
        episodes: E per task.
        seed: everything random (drawn as ``agents.rollout.rollout`` draws it).
        intruders: ``None`` (random walk), one ``Policy`` or ``{index: Policy}``.
        record: keep every UAV's position in every slot.
        snapshot_rows: rows whose every slot is kept as a ``uavswarm.render.Snapshot``.
    """
    tasks = list(tasks)
    K, E, C, N = len(tasks), int(episodes), cfg.collectors, cfg.intruders
    if K == 0 or E < 1:
        raise ConfigError(f"play needs tasks and episodes >= 1, got {K} tasks, {E} episodes")
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    rng.integers(2 ** 62)  # rollout's action-sampling generator seed: keeps the streams aligned
    B = K * E
    core = Core(cfg, B)
    res = core.reset([t for t in tasks for _ in range(E)], seed=int(rng.integers(2 ** 62)))
    groups = intruder_groups(intruders, N)
    pos, pres = ([core.pos], [core.present]) if record else ([], [])
    snaps: dict[int, list] = {}
    if snapshot_rows:
        from uavswarm.render import Snapshot
        snaps = {int(b): [Snapshot.from_core(core, int(b))] for b in snapshot_rows}
    length = np.zeros((B, C), np.int64)
    for _ in range(cfg.horizon):
        obs = np.ascontiguousarray(res.collector_obs).reshape(B * C, -1)
        a = np.asarray(collector.act(obs, rng)).reshape(B, C)
        ia = intruder_actions(groups, res.intruder_obs, rng, cfg, B, N)  # as rollout draws it
        res = core.step(a, ia)
        length += res.active
        if record:
            pos.append(core.pos)
            pres.append(core.present)
        for b, lst in snaps.items():
            if any(c == "none" for c in lst[-1].cause):  # until the row's last collector ends
                lst.append(Snapshot.from_core(core, b))
        if res.done.all():
            break
    out = Played(data_collected=core.data_collected.reshape(K, E * C),
                 success=core.success.reshape(K, E * C), cause=core.cause.reshape(K, E * C),
                 episode_return=core.episode_return.reshape(K, E * C),
                 length=length.reshape(K, E * C), tasks=tasks, snapshots=snaps)
    if record:
        p = np.stack(pos, 1)  # [B, T+1, U, 2]
        out.positions = p.reshape(K, E, *p.shape[1:])
        q = np.stack(pres, 1)
        out.present = q.reshape(K, E, *q.shape[1:])
    return out


def baseline_collector(name: str, cfg: WorldConfig) -> Policy:
    if name == "straight":
        return StraightToGoal(cfg)
    if name == "random":
        return RandomCollector(cfg)
    raise ConfigError(f"unknown built-in collector {name!r}; known: straight, random")
