"""Rollout: the package's one episode loop, K tasks × E episodes at once on the batched core.

Row ``b = k·E + e`` of the core plays episode e of task k.  The collectors play either

- stacked policy parameters (``agents.policy``; copy k on task k, collectors of one row sharing
  it: parameter sharing, decentralised execution), their actions sampled by an
  ``agents.policy.Actor`` (``sample_actions``' Gumbel-max, without autograd) or greedy, or
- per-agent parameter groups ``{collector index: params}`` (each group its own stacked
  parameters, read on its own collectors' observations only; all groups in the same batched
  pass, sampling from the same generator in group order), or
- any ``Policy`` object (``agents.protocol``: a scripted baseline of ``agents.baselines``, a
  checkpoint's ``TorchPolicy``): ``act(obs [B·C, D], rng)``, rows ``b·C + c``.

Intruders play their own policies on their own observations: the paper's random walk by
default, any ``Policy`` object (e.g. one loaded from a checkpoint), or learned stacked
parameters (``intruder_params``, sampled like the collector's, for multi-agent learning).

Randomness, all from ``seed`` and always in this order: one draw seeds the torch generator of
every sampled action, one draws the core's reset (intruder starts, and the core's own random
walk when no intruder action is given); then, every slot, a collector ``Policy``'s ``act``, the
intruders' random walk (``uavswarm.core.random_walk_actions`` through ``Core.intruder_walk``,
drawn for every intruder when any intruder has its own policy; with
``intruder_paths = "per_task"`` the tasks' own walks, nothing drawn) and the intruder
``Policy`` objects' ``act``.

The result is padded tensors ``[K, M, T, ...]`` with ``M = E·C`` (episode-major, collector-minor)
and a ``mask`` of the slots in which the collector was flying, plus per-episode metrics
(``Rollout.per_task`` and ``Rollout.summary`` aggregate them), among them the *encounters*:
the slots in which the agent flew while its observation showed another UAV (a sensing slot's
``present`` flag set; :func:`count_encounters`), so that collisions can be counted per
encounter.  With ``record_intruders=True``
the intruders' experience comes back too, as a second ``Rollout``, ``Rollout.intruder_rows``
``[K, E·N, T, ...]`` (episode-major, intruder-minor): an intruder is active in a slot while its
row is not done, its reward is the core's intruder reward (``cfg.intruder_reward``).
A :class:`Trajectories` recorder keeps every UAV's position in every slot and render
snapshots (the figures).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np
import torch

from uavswarm.config import ConfigError, WorldConfig
from uavswarm.core import CAUSES, Core, intruder_obs_dim, random_walk_actions
from uavswarm.layout import observation_layout
from uavswarm.swarm_env import global_state, gn_state, state_dim
from uavswarm.tasks import Task

from . import _kernels
from .policy import Actor, GumbelNoise, Params, n_copies
from .protocol import Policy

SUMMARY_KEYS = ("reward", "data_collected", "success_rate", "length",
                *(f"cause_{c}" for c in CAUSES[1:]), "encounters")
"""The metrics of ``Rollout.per_task`` and ``Rollout.summary``, in this order."""


@dataclass
class Rollout:
    """Experience of K tasks × M agent-episodes, padded to the longest episode (T steps).

    Attributes:
        obs: [K, M, T, D] float32 observations s_t.
        actions: [K, M, T] int64 actions a_t (0 where the agent was not flying).
        rewards: [K, M, T] float32 rewards r_t (0 on padding).
        mask: [K, M, T] bool, True where the agent was flying in slot t.
        data_collected, success, cause, episode_return, length: [K, M] numpy per-episode
            metrics (``cause`` indexes ``uavswarm.CAUSES``; for intruders data, success and
            cause are 0: an intruder's episode ends when its row does).
        encounters: [K, M] int64 slots in which the agent flew while sensing another UAV
            (:func:`count_encounters`); None when the batch was built without them.
        collector_collision: [K, M] bool, the episode ended in a collision with another
            collector among its partners (``Core.collided_with_collector``; a collision with
            cause 'collision' and this False was with intruders only); None when not built.
        intruder_rows: the intruders' recorded experience ``[K, E·N, T, ...]``
            (``rollout(..., record_intruders=True)``), else None.
        sensed: [K, M, T] bool, the encounter slots (:func:`encounter_slots`; the collision
            head's ``collision_slots = "encounter"``); None when not built (intruders).
        state: [K, M, T, D_s] float32, the world's global state (``uavswarm.global_state``,
            the env's ``state()``) in the slot each agent-episode acted in, for a centralised
            critic in training (``rollout(..., record_state=True)``); None otherwise.
        values: [K, M, T] float32, a centralised critic's V of every slot
            (``agents.critic``, ``agents.learners.adversary``), set by a learner before its loss
            reads them (``agents.loss`` ``value_baseline = "critic"``); None otherwise.
    """

    obs: torch.Tensor
    actions: torch.Tensor
    rewards: torch.Tensor
    mask: torch.Tensor
    data_collected: np.ndarray
    success: np.ndarray
    cause: np.ndarray
    episode_return: np.ndarray
    length: np.ndarray
    encounters: np.ndarray | None = None
    intruder_rows: Rollout | None = None
    collector_collision: np.ndarray | None = None
    sensed: torch.Tensor | None = None
    state: torch.Tensor | None = None
    values: torch.Tensor | None = None

    def _means(self, axis: int | None) -> dict[str, np.ndarray]:
        """``SUMMARY_KEYS`` as means over ``axis`` (None: every episode; 1: per task)."""
        if self.cause.size == 0:  # e.g. the intruders of a world without intruders
            shape = () if axis is None else self.cause.shape[:1]
            return {k: np.full(shape, np.nan) for k in SUMMARY_KEYS}
        out = {"reward": self.episode_return.mean(axis),
               "data_collected": self.data_collected.mean(axis),
               "success_rate": self.success.mean(axis),
               "length": self.length.mean(axis)}
        out.update({f"cause_{c}": (self.cause == i).mean(axis)
                    for i, c in enumerate(CAUSES) if i})
        enc = self.encounters
        out["encounters"] = (np.full(self.cause.shape, np.nan) if enc is None else enc).mean(axis)
        return out

    def per_task(self) -> dict[str, np.ndarray]:
        """``{metric: [K] array}``: each task's means over its episodes of the reward, data
        collected, success (a fraction), length (slots), the fraction of its episodes
        ending in each way (``cause_goal``, ``cause_collision``, ``cause_lost``,
        ``cause_deadline``) and the encounters per episode (``encounters``, slots; so
        ``cause_collision / encounters`` is the task's collisions per encounter).  Every
        per-task number of the package comes from here."""
        return self._means(1)

    def summary(self) -> dict[str, float]:
        """The metrics of ``per_task`` as means over every episode (all tasks together)."""
        return {k: float(v) for k, v in self._means(None).items()}

    def cause_counts(self, per_task: bool = False) -> dict[str, int | np.ndarray]:
        """How many episodes ended in each way: all tasks together, or ``[K]`` per task."""
        if per_task:
            return {name: (self.cause == i).sum(1) for i, name in enumerate(CAUSES) if i}
        return {name: int((self.cause == i).sum()) for i, name in enumerate(CAUSES) if i}

    def subset(self, tasks=None, rows=None) -> Rollout:
        """The experience of some tasks (index/slice on K) and/or rows (on M), e.g.
        ``batch.intruder_rows.subset(rows=slice(i, None, N))`` is intruder i's."""
        t = slice(None) if tasks is None else tasks
        r = slice(None) if rows is None else rows
        if isinstance(t, (int, np.integer)):
            t = slice(int(t), int(t) + 1)
        if isinstance(r, (int, np.integer)):
            r = slice(int(r), int(r) + 1)
        ten = {n: getattr(self, n)[t][:, r] for n in ("obs", "actions", "rewards", "mask")}
        arr = {n: getattr(self, n)[t][:, r] for n in ("data_collected", "success", "cause",
                                                     "episode_return", "length")}
        for n in ("encounters", "collector_collision", "sensed", "state", "values"):
            if getattr(self, n) is not None:
                arr[n] = getattr(self, n)[t][:, r]
        return Rollout(**ten, **arr, intruder_rows=None)


@dataclass
class Trajectories:
    """A recorder for ``rollout(..., recorder=)``: where every UAV was in every slot, and
    render snapshots of some rows (the figures, ``uavswarm render``).

    Args:
        snapshot_rows: rows ``b = k·E + e`` whose every slot is kept as a
            ``uavswarm.render.Snapshot``, until the row's last collector has ended.

    Attributes (after the rollout):
        positions: [K, E, T+1, U, 2] every UAV's position in every slot (metres); slot 0 is
            the start.
        present: [K, E, T+1, U] the UAVs in the world.
        snapshots: ``{row b: [Snapshot per slot]}`` for ``snapshot_rows``.
    """

    snapshot_rows: Sequence[int] = ()
    positions: np.ndarray | None = None
    present: np.ndarray | None = None
    snapshots: dict[int, list] = field(default_factory=dict)

    def start(self, core: Core) -> None:
        """Record the state just after the reset."""
        from uavswarm.render import Snapshot  # matplotlib-free; imported only when recording
        self._snapshot = Snapshot
        self._pos, self._pres = [core.pos], [core.present]
        self.snapshots = {int(b): [Snapshot.from_core(core, int(b))] for b in self.snapshot_rows}

    def step(self, core: Core) -> None:
        """Record the state after a step."""
        self._pos.append(core.pos)
        self._pres.append(core.present)
        for b, lst in self.snapshots.items():
            if any(c == "none" for c in lst[-1].cause):  # until the row's last collector ends
                lst.append(self._snapshot.from_core(core, b))

    def finish(self, K: int, E: int) -> None:
        """Stack the slots into ``positions`` and ``present`` ([K, E, T+1, ...])."""
        p, q = np.stack(self._pos, 1), np.stack(self._pres, 1)  # [B, T+1, U, ...]
        self.positions = p.reshape(K, E, *p.shape[1:])
        self.present = q.reshape(K, E, *q.shape[1:])


IntruderPolicies = Policy | Mapping[int, Policy] | None
IntruderParams = Params | Mapping[int, Params] | None
Collector = Params | Policy
CollectorActions = Callable[..., np.ndarray]
"""``act(obs [B, C, D], rng, live [B, C]) -> [B·C]`` actions."""


def rollout(cfg: WorldConfig, tasks: Sequence[Task], params: Collector, episodes: int,
            seed: int | np.random.Generator, *, greedy: bool = False,
            intruder_policies: IntruderPolicies = None, intruder_params: IntruderParams = None,
            record_intruders: bool = False, core: Core | None = None,
            recorder: Trajectories | None = None, collision_mask: float | None = None,
            record_state: bool = False) -> Rollout:
    """Play ``episodes`` episodes of each task with collector policy copy k on task k.

    Args:
        cfg: the world.
        tasks: K tasks; ``params`` must hold K copies (or one, shared by all tasks).
        params: stacked collector policy parameters (``agents.policy``; not modified) shared
            by every collector, ``{collector index: params}`` (per-agent groups: collectors
            given the same object share it; every group plays in this one batched pass, on
            its own collectors' observations), or a ``Policy`` object that plays every
            collector of every task.
        episodes: E, episodes per task.
        seed: seeds everything random here (see the module docstring); a ``Generator`` is
            drawn from (so successive rollouts on one generator differ).
        greedy: every policy given as parameters here takes its most probable action
            (evaluation, §III.E) instead of sampling (a ``Policy`` object acts as it acts).
        intruder_policies: ``None`` for the paper's random walk, one ``Policy`` for every
            intruder, or ``{intruder index: Policy}`` (missing indices walk randomly).
        intruder_params: learned intruder policies as stacked parameters (1 or K copies, copy
            k plays on task k): one set shared by every intruder, or ``{index: params}``.
            Indices named here must not be named in ``intruder_policies`` too.
        record_intruders: also return the intruders' experience as ``result.intruder_rows``.
        core: a ``Core`` of this world with B = K·E rows to play on (reused across rollouts:
            saves building it and, for the same tasks, setting them); results are the same.
        recorder: a :class:`Trajectories` to fill with every slot's positions (and
            snapshots); it changes nothing else.
        collision_mask: the collision head's hard mask for collector policies given as parameters
            (``agents.policy.risky_actions``: actions whose predicted collision probability
            exceeds it are not taken; ``None``: none).
        record_state: also return every slot's global state as ``result.state`` (a
            centralised critic's input, training only); it changes nothing else.
    """
    tasks, E = _check_batch(tasks, episodes)
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    gen = torch.Generator().manual_seed(int(rng.integers(2 ** 62)))
    K, C, N = len(tasks), cfg.collectors, cfg.intruders
    B, M = K * E, E * C
    learned_idx = [idx for _, idx in _learned_groups(intruder_params, N, K)]
    noise = GumbelNoise(gen, ahead=0 if greedy else _NOISE_SLOTS * _draws_per_slot(
        params, B, C, cfg, learned_idx))
    act = _collector_actions(params, K, C, noise, greedy, collision_mask)
    groups, learned = _intruder_players(intruder_policies, intruder_params, N, K, noise, greedy)
    own_actions = bool(groups or learned or record_intruders) and N > 0
    core, res = _reset(cfg, core, tasks, E, rng)
    if recorder is not None:
        recorder.start(core)
    slots = _Slots(B * C, cfg.horizon, res.collector_obs)
    islots = _Slots(B * N, cfg.horizon, res.intruder_obs) if record_intruders and N else None
    row_done = np.zeros(B, bool)
    walk = core.intruder_walk
    states = _States(core, cfg.horizon) if record_state else None
    with torch.inference_mode(), one_torch_thread():  # only the actors' numbers are torch's
        for _ in range(cfg.horizon):
            obs, iobs = res.collector_obs, res.intruder_obs
            if states is not None:
                states.add(core)
            a = act(obs, rng, ~core.ended).reshape(B, C)  # live: the collectors flying now
            ia = intruder_actions(groups, iobs, rng, cfg, B, N, learned=learned,
                                  always=True, walk=walk, live=~row_done) \
                if own_actions else None
            res = core.step(a, ia, intruder_obs=own_actions)  # read only by own actions
            slots.add(obs, a, res.collector_reward, res.active)
            if islots is not None:
                islots.add(iobs, ia, res.intruder_reward, np.repeat(~row_done, N))
            if recorder is not None:
                recorder.step(core)
            row_done = res.done
            if row_done.all():
                break
    if recorder is not None:
        recorder.finish(K, E)
    out = _collector_rollout(slots, core, K, M)
    if states is not None:
        out.state = states.tensor(K, C)
    if record_intruders:
        out.intruder_rows = _intruder_rollout(islots, K, E, N, cfg, out.obs.shape[2])
    return out


@contextmanager
def one_torch_thread():
    """torch on one thread inside, its count restored after: the episode loop's torch calls
    are small (the actors' last layer, a few slots' noise), where a second thread only adds
    its start and join to every call, and a stall whenever the machine's other work has
    descheduled it (benchmarks/README.md, "Threads"); their values are the same on any
    number of threads (tested)."""
    n = torch.get_num_threads()
    if n > 1:
        torch.set_num_threads(1)
    try:
        yield
    finally:
        if n > 1:
            torch.set_num_threads(n)


_NOISE_SLOTS = 8
"""A rollout draws its sampled actions' Gumbel noise this many slots at a time
(``agents.policy.GumbelNoise``: the same values as slot by slot)."""


def _draws_per_slot(params: Collector, B: int, C: int, cfg: WorldConfig,
                    learned: list[list[int]]) -> int:
    """How many noise values the sampling actors of a rollout take per slot: ``n_actions``
    per collector row played from parameters, ``intruder_headings`` per learned intruder."""
    per = B * C * cfg.n_actions if isinstance(params, Mapping) else 0
    return per + sum(B * len(idx) * cfg.intruder_headings for idx in learned)


class _Slots:
    """Every slot's experience of ``n`` agent rows (the core's rows × agents, row-major),
    written slot by slot into ``[n, horizon, ...]`` buffers: one compiled pass per slot for
    the four fields, where stacking the slots' tensors at the end (along the slot axis) cost
    more than the copies.  ``tensors(K)`` gives them as ``[K, n/K, T, ...]`` tensors of the T slots
    played (obs float as the core's, actions int64, rewards float32, mask bool)."""

    def __init__(self, n: int, horizon: int, obs: np.ndarray) -> None:
        self.n, self.t = n, 0
        self.obs = np.empty((n, horizon, obs.shape[-1]), obs.dtype)
        self.actions = np.empty((n, horizon), np.int64)
        self.rewards = np.empty((n, horizon), np.float32)
        self.mask = np.empty((n, horizon), bool)

    def add(self, obs: np.ndarray, actions, rewards: np.ndarray, mask: np.ndarray) -> None:
        """Record one slot: what each row observed and did, its reward and whether it flew
        (one compiled pass, ``agents._kernels.record``)."""
        t, n = self.t, self.n
        _kernels.record(t, obs.reshape(n, -1), np.asarray(actions, np.int64).reshape(n),
                        rewards.reshape(n), mask.reshape(n), self.obs, self.actions,
                        self.rewards, self.mask)
        self.t = t + 1

    def tensors(self, K: int) -> tuple[torch.Tensor, ...]:
        """``(obs [K, M, T, D], actions, rewards, mask [K, M, T])`` of the slots recorded;
        the actions are 0 where the agent was not flying (the actors compute only the flying
        rows' actions, and the core ignores the others)."""
        T = self.t
        np.putmask(self.actions[:, :T], ~self.mask[:, :T], 0)
        return tuple(torch.from_numpy(np.ascontiguousarray(a[:, :T])).view(K, -1, T, *a.shape[2:])
                     for a in (self.obs, self.actions, self.rewards, self.mask))


class _States:
    """Every slot's global state (``uavswarm.global_state``) of the core's B rows, written
    into a ``[B, horizon, D_s]`` buffer; the GN part fixed by the tasks is laid out once."""

    def __init__(self, core: Core, horizon: int) -> None:
        self.gns = gn_state(core.tasks, core.cfg)
        self.buf = np.empty((core.B, horizon, state_dim(core.cfg)), np.float32)
        self.t = 0

    def add(self, core: Core) -> None:
        self.buf[:, self.t] = global_state(core, self.gns)
        self.t += 1

    def tensor(self, K: int, C: int) -> torch.Tensor:
        """``[K, E·C, T, D_s]``: row b's state for each of its C collectors (rows e·C + c)."""
        B, _, D = self.buf.shape
        st = torch.from_numpy(self.buf[:, :self.t]).view(K, B // K, 1, self.t, D)
        return st.expand(K, B // K, C, self.t, D).reshape(K, B // K * C, self.t, D)


def _check_batch(tasks: Sequence[Task], episodes: int) -> tuple[list[Task], int]:
    tasks = list(tasks)
    if not tasks:
        raise ConfigError("rollout needs at least one task")
    if isinstance(episodes, bool) or not isinstance(episodes, (int, np.integer)) \
            or episodes < 1:
        raise ConfigError(f"episodes must be a positive integer, got {episodes!r}")
    return tasks, int(episodes)


def _collector_actions(params: Collector, K: int, C: int, noise: GumbelNoise,
                       greedy: bool, collision_mask: float | None = None) -> CollectorActions:
    """``act(obs [B, C, D], rng) -> [B·C]`` actions for the core, from stacked parameters
    (sampled with ``noise``), per-collector parameter groups (``{collector index: params}``,
    see :func:`collector_groups`) or a ``Policy`` (its ``act`` on ``[B·C, D]``, drawing from
    ``rng``; what it returns goes to the core as it is, so the core checks it);
    ``collision_mask``: the collision head's hard mask of parameter policies (:class:`Actor`)."""
    if isinstance(params, Mapping) and "w1" in params:
        actor = Actor(_stacked(params, K, "params"), None, greedy, noise, collision_mask)
        return lambda o, rng, live=None: actor.act(
            o.reshape(K, -1, o.shape[-1]), None if live is None else live.reshape(K, -1))
    if isinstance(params, Mapping):
        return _GroupActions(K, collector_groups(params, C, K), noise, greedy, collision_mask)
    if isinstance(params, Policy):
        return lambda o, rng, live=None: np.asarray(params.act(o.reshape(-1, o.shape[-1]), rng))
    raise ConfigError(f"the collector must be stacked parameters or a Policy (act(obs, rng)), "
                      f"got {type(params).__name__}")


def collector_groups(params: Mapping[int, Params], C: int, K: int
                     ) -> list[tuple[Params, list[int]]]:
    """``{collector index: params}`` grouped by parameter object (collectors given the same
    object share it: one group, one batched policy pass), each stacked to K copies; every
    collector 0..C−1 must be named exactly once."""
    _check_indices(list(params), C, "collector")
    missing = sorted(set(range(C)) - {int(c) for c in params})
    if missing:
        raise ConfigError(f"collectors {missing} have no parameters (give every collector "
                          f"0..{C - 1} its group's)")
    groups: dict[int, tuple[Params, list[int]]] = {}
    for c, p in sorted(params.items()):
        groups.setdefault(id(p), (_stacked(p, K, f"params[{c}]"), []))[1].append(int(c))
    return list(groups.values())


class _GroupActions:
    """``act`` of per-collector parameter groups: group g reads only its collectors'
    observations (decentralised: no collector's action depends on another's) and samples
    after the groups before it.  Groups of as many collectors each and parameters of the same
    shapes play in ONE batched pass, their copies stacked group-major on the task axis (G·K
    copies; per copy the same matmuls on data at the same memory alignment, and the same noise
    in the same order, as one pass per group), when each group's block of every layer is a
    whole number of 64-byte lines (B·c a multiple of 16 for groups of c collectors: MKL's
    narrow gemm, e.g. the 5-action layer, rounds by alignment); other layouts play one pass
    per group."""

    def __init__(self, K: int, groups: list[tuple[Params, list[int]]], noise: GumbelNoise,
                 greedy: bool, collision_mask: float | None = None) -> None:
        self.K, self.stacked = K, None
        self.each = [(Actor(p, None, greedy, noise, collision_mask), idx) for p, idx in groups]
        sizes = {len(idx) for _, idx in groups}
        shapes = {tuple((n, tuple(v.shape[1:])) for n, v in sorted(p.items()))
                  for p, _ in groups}
        if len(groups) > 1 and len(sizes) == 1 and len(shapes) == 1:
            stacked = {n: torch.cat([p[n] for p, _ in groups]) for n in groups[0][0]}
            self.perm = np.array([c for _, idx in groups for c in idx])
            self.stacked = Actor(stacked, None, greedy, noise, collision_mask)

    def __call__(self, obs: np.ndarray, rng: np.random.Generator,
                 live: np.ndarray | None = None) -> np.ndarray:
        B, C, D = obs.shape
        G = len(self.each)
        if self.stacked is None or B * (C // G) % 16:
            return _grouped_actions(self.K, self.each, obs, rng, live)
        K, c, perm = self.K, C // G, self.perm
        og = _aligned((G, B, c, D))  # [G·K, E·c, D]: group g's collectors, rows k·E + e
        np.copyto(og, obs[:, perm].reshape(B, G, c, D).transpose(1, 0, 2, 3))
        lv = None if live is None else np.ascontiguousarray(
            live[:, perm].reshape(B, G, c).transpose(1, 0, 2)).reshape(G * K, -1)
        a = self.stacked.act(og.reshape(G * K, -1, D), lv).reshape(G, B, c)
        out = np.empty((B, C), np.int64)
        out[:, perm] = a.transpose(1, 0, 2).reshape(B, C)
        return out


def _aligned(shape: tuple[int, ...]) -> np.ndarray:
    """An empty float32 array in torch's allocation (64-byte aligned, as torch's own copies:
    the groups' observations keep the alignment of the indexing copies they replace)."""
    return torch.empty(shape).numpy()


def _grouped_actions(K: int, groups: list[tuple[Actor, list[int]]], obs: np.ndarray,
                     rng: np.random.Generator, live: np.ndarray | None = None) -> np.ndarray:
    """One pass per group: group g's actor on its collectors' rows of ``obs [B, C, D]``."""
    B, C, D = obs.shape
    a = np.empty((B, C), np.int64)
    for actor, idx in groups:
        og = _aligned((B, len(idx), D))
        np.copyto(og, obs[:, idx])
        og = og.reshape(K, -1, D)
        lv = None if live is None else live[:, idx].reshape(K, -1)
        a[:, idx] = actor.act(og, lv).reshape(B, len(idx))
    return a


def _intruder_players(intruder_policies: IntruderPolicies, intruder_params: IntruderParams,
                      N: int, K: int, noise: GumbelNoise, greedy: bool) -> tuple[list, list]:
    """The intruders' ``Policy`` groups and learned groups (as ``Actor``s sampling with
    ``noise``), refusing an index in both."""
    groups = intruder_groups(intruder_policies, N)
    learned = _learned_groups(intruder_params, N, K)
    taken = [i for _, idx in groups for i in idx]
    clash = sorted({i for _, idx in learned for i in idx} & set(taken))
    if clash:
        raise ConfigError(f"intruders {clash} are given both a Policy and learned params")
    return groups, [(Actor(p, None, greedy, noise), idx) for p, idx in learned]


def _reset(cfg: WorldConfig, core: Core | None, tasks: list[Task], E: int,
           rng: np.random.Generator):
    """The core to play on (``core`` when it fits, else a new one), reset with every row's
    task (set only when they changed) and a seed drawn from ``rng``."""
    row_tasks = [t for t in tasks for _ in range(E)]
    B = len(row_tasks)
    if core is None or core.B != B or (core.cfg is not cfg and core.cfg != cfg):
        core = Core(cfg, B)
    same = len(core.tasks) == B and all(a is b for a, b in zip(core.tasks, row_tasks))
    return core, core.reset(None if same else row_tasks, seed=int(rng.integers(2 ** 62)))


def encounter_slots(obs: torch.Tensor | np.ndarray, mask: torch.Tensor | np.ndarray,
                    cfg: WorldConfig, kind: str = "collector") -> torch.Tensor:
    """``[..., T]`` bool: the slots ``t`` in which the agent flew (``mask [..., T]``) and its
    observation ``obs [..., T, D]`` (the one it acted on) had a sensing slot's ``present``
    flag set, i.e. another UAV within ``sensing_range`` (``kind``: whose observation layout,
    ``uavswarm.layout.observation_layout``)."""
    lay = observation_layout(cfg, kind)
    obs, mask = torch.as_tensor(obs), torch.as_tensor(mask)
    if lay.max_sensed == 0:
        return torch.zeros(mask.shape, dtype=torch.bool)
    sensed = obs[..., lay.slot(0).present] > 0.5
    for k in range(1, lay.max_sensed):  # column views: no copy of the observations
        sensed |= obs[..., lay.slot(k).present] > 0.5
    return sensed & mask.bool()


def count_encounters(obs: torch.Tensor | np.ndarray, mask: torch.Tensor | np.ndarray,
                     cfg: WorldConfig, kind: str = "collector") -> np.ndarray:
    """Encounters per agent-episode: ``[...]`` int64 counts of :func:`encounter_slots`."""
    return encounter_slots(obs, mask, cfg, kind).sum(-1).numpy().astype(np.int64)


def _collector_rollout(slots: _Slots, core: Core, K: int, M: int) -> Rollout:
    obs, act, rew, mask = slots.tensors(K)
    sensed = encounter_slots(obs, mask, core.cfg)
    return Rollout(obs=obs, actions=act, rewards=rew, mask=mask,
                   data_collected=core.data_collected.reshape(K, M),
                   success=core.success.reshape(K, M), cause=core.cause.reshape(K, M),
                   episode_return=core.episode_return.reshape(K, M),
                   length=mask.sum(-1).numpy(),
                   encounters=sensed.sum(-1).numpy().astype(np.int64),
                   collector_collision=core.collided_with_collector.reshape(K, M),
                   sensed=sensed)


def _intruder_rollout(islots: _Slots | None, K, E, N, cfg, T) -> Rollout:
    if islots is None:  # no intruders in this world
        D = intruder_obs_dim(cfg)
        z = np.zeros((K, 0))
        return Rollout(torch.zeros(K, 0, T, D), torch.zeros(K, 0, T, dtype=torch.int64),
                       torch.zeros(K, 0, T), torch.zeros(K, 0, T, dtype=torch.bool),
                       z, z.astype(bool), z.astype(np.int8), z, z.astype(np.int64),
                       z.astype(np.int64))
    obs, act, rew, mask = islots.tensors(K)
    ret = (rew.double() * mask).sum(-1).numpy()
    z = np.zeros((K, E * N))
    return Rollout(obs=obs, actions=act, rewards=rew * mask, mask=mask, data_collected=z,
                   success=z.astype(bool), cause=z.astype(np.int8), episode_return=ret,
                   length=mask.sum(-1).numpy(),
                   encounters=count_encounters(obs, mask, cfg, "intruder"))


def _stacked(params: Params, K: int, what: str) -> Params:
    kp = n_copies(params)
    if kp not in (1, K):
        raise ConfigError(f"{what} hold {kp} copies for {K} tasks")
    p = {n: v.detach() for n, v in params.items()}
    if kp == 1 and K > 1:
        p = {n: v.expand(K, *v.shape[1:]) for n, v in p.items()}
    return p


def _check_indices(idx, n: int, what: str = "intruder") -> None:
    bad = [i for i in idx if not (isinstance(i, (int, np.integer)) and 0 <= i < n)]
    if bad:
        raise ConfigError(f"{what} indices {bad} out of range [0, {n})")


def intruder_groups(intruder_policies: IntruderPolicies, n: int
                    ) -> list[tuple[Policy, list[int]]]:
    """Group intruder indices by policy object, so one policy plays all of its intruders in
    one batched call."""
    if intruder_policies is None or n == 0:
        return []
    if isinstance(intruder_policies, Mapping):
        _check_indices(list(intruder_policies), n)
        groups: dict[int, tuple[Policy, list[int]]] = {}
        for i, pol in intruder_policies.items():
            groups.setdefault(id(pol), (pol, []))[1].append(int(i))
        return list(groups.values())
    return [(intruder_policies, list(range(n)))]


def intruder_actions(groups, obs: np.ndarray, rng: np.random.Generator, cfg: WorldConfig,
                      B: int, N: int, *, learned=(), always: bool = False, walk=None,
                      live: np.ndarray | None = None):
    """[B, N] intruder actions: the random walk (``walk(rng)``, default
    ``random_walk_actions`` from ``rng``; the rollout passes ``Core.intruder_walk``, which is
    that draw or, under ``intruder_paths = "per_task"``, the tasks' walks) where no policy is
    assigned, ``Policy`` groups, then learned groups (``(Actor, indices)``, computing the
    actions of the rows ``live`` [B] only when given); ``None`` (the core plays the random
    walk itself) when nothing is assigned and ``always`` is False."""
    if not (groups or learned or always) or N == 0:
        return None
    ia = random_walk_actions(rng, (B, N), cfg) if walk is None else walk(rng)
    for pol, idx in groups:
        o = np.ascontiguousarray(obs[:, idx]).reshape(B * len(idx), -1)
        ia[:, idx] = np.asarray(pol.act(o, rng)).reshape(B, len(idx))
    for actor, idx in learned:
        K = actor.params["w1"].shape[0]
        o = np.ascontiguousarray(obs[:, idx]).reshape(K, B // K * len(idx), -1)
        lv = None if live is None else np.repeat(live, len(idx)).reshape(K, -1)
        ia[:, idx] = actor.act(o, lv).reshape(B, len(idx))
    return ia


def _learned_groups(params: IntruderParams, n: int, K: int) -> list[tuple[Params, list[int]]]:
    """Learned intruder parameters grouped like ``intruder_groups`` (stacked to K copies)."""
    if params is None or n == 0:
        return []
    if "w1" in params:  # one parameter set for every intruder
        return [(_stacked(params, K, "intruder_params"), list(range(n)))]
    _check_indices(list(params), n)
    groups: dict[int, tuple[Params, list[int]]] = {}
    for i, p in params.items():
        groups.setdefault(id(p), (_stacked(p, K, f"intruder_params[{i}]"), []))[1].append(int(i))
    return list(groups.values())
