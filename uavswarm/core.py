"""The batched simulation core: the only place where the world moves.

``Core`` holds the state of B independent episodes (any mix of tasks, e.g. K tasks × E episodes)
as arrays with a leading batch axis and advances all of them with one vectorised ``step``: no
Python loop over the batch or over UAVs.  The PettingZoo env, the wrappers and the trainers are
views of it.

UAV axis ``U = collectors + intruders``: indices ``0..C-1`` are collectors, ``C..U-1``
intruders.  Shapes below use B (batch), C (collectors), N (intruders), G (GNs, padded to the
largest task of the batch).

One slot of the world (docs/model.md §2–3), in this order.  ``Core.step`` runs the phases as
compiled kernels of ``uavswarm._kernels`` (``turn``: 1a; ``move``: 1–3 and the commit of the
moves; ``settle``: 4–6 and the closing of done rows; ``finish``: the autoreset and the
observations), each calling a function per phase named below, and reading and writing named
structures (the world's constants, ``Agents``, ``Episodes``, ``GNs``, ``Slot``, ``StepOut``);
they are the only implementation of the dynamics, and leave the transcendental functions
(``cos``, ``sin`` of the headings, eq. (4)) to numpy so that trajectories are bit-identical to
the recorded reference (tests/test_core_equivalence.py):

1. *move* (``_fly``, ``_walk``): every live collector turns by its
   action's angle (``cfg.turn_angles``) and flies ``collector_step`` metres; every intruder
   flies ``intruder_step`` metres along its action's heading ``2πk/intruder_headings`` and is
   reflected at the border (it never leaves the area; the swept check uses the straight
   segment from its old to its new point); without given intruder actions the intruders
   random-walk, freshly in every episode or, with ``intruder_paths = "per_task"``, on the
   starts and walk that ``task_paths`` draws from the task's seed (docs/model.md §7);
2. *lost* (``_fly``): a collector whose new point is outside [0, L]² is lost (P_lost);
3. *collision* (``_collide``): a collector whose move comes closer than 2·r_u to another UAV
   present in the slot (closest approach of the two straight-line moves, or the end points only
   with ``collision_check="endpoint"``) collides (P_col).  Intruder–intruder encounters are not
   checked: they do not end anything.  With several collectors, ``collided_with_collector``
   records whether another collector was among the partners (``_kernels._partner``);
   the cause stays 'collision' either way;
4. *collect* (``_collect``, then ``_reconnect``): collectors that neither collided nor got lost
   collect ``c = min(Rate(d at the new point), remaining data of the connected GN)`` (eqs. 3–4
   through ``uavswarm.channel``; several collectors on one GN share what is left in proportion
   to their rates); a collector whose GN is empty connects to the nearest GN that still has
   data, effective from the next slot;
5. *end* (``_end``): *goal*: a collector inside the final area ends with
   R_goal = ε·Σc (its episode's data); *deadline*: a collector that has used T slots outside the
   final area ends with P_time;
6. *reward* (``_reward``, eq. 5) ``r = ε·c + P_col + P_lost + P_time + R_goal − step_cost``;
   then the endings and the intruders' rewards (``_end``, ``_settle``); with
   ``proximity_penalty > 0`` (a training shaping, off by default) a collector still flying
   loses ``proximity_penalty·(1 − d/proximity_margin)`` when the nearest other UAV is
   d < ``proximity_margin`` metres away (``_kernels._proximity``); with
   ``team_reward`` w > 0 (a training shaping too) every collector also gets w·ε times the
   other collectors' data of the slot, and w·ε times their data so far when it reaches the
   goal (``_team_share``).

When every collector of a row has ended, the row is *done* (``_settle``): its
intruders are terminated and the row is frozen (later steps leave it unchanged) until it is
reset.

Observations are built for every agent at every step (``observe``; the intruders' only when
asked, ``step(..., intruder_obs=False)`` skips them), field by field through
:func:`uavswarm.layout.observation_layout`, which also documents them (with the defaults a
collector sees 19 values, an intruder 14).  Sensing: the ``max_sensed`` nearest other UAVs
present in the slot within ``sensing_range`` (``≤``), every UAV alike; with
``sensed_frame = "relative"`` their positions are given minus the observer's
(``_kernels._relative_sensed``, after the absolute ones); with ``"ego"`` their offsets ÷ r_A and
velocities in the observer's heading frame (``_kernels._ego_sensed``); with ``"ego_cpa"`` the
same offsets and, instead of the velocity, the time and signed distance of the closest approach
if both fly straight on (``_kernels._cpa_sensed``).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from . import _kernels, channel
from .config import ConfigError, WorldConfig
from .layout import (
    CPA_HORIZON,
    SENSED_WIDTH,
    collector_obs_dim,
    intruder_obs_dim,
    observation_layout,
)
from .seeding import PATH_STREAM, WALK_STREAM, check_seed, stream
from .tasks import Task

__all__ = ["CAUSES", "Core", "SENSED_WIDTH", "StepResult", "TaskPaths", "collector_obs_dim",
           "draw_intruder_starts", "intruder_obs_dim", "random_walk_actions", "task_paths"]

CAUSES = ("none", "goal", "collision", "lost", "deadline")
"""Cause-of-ending codes: ``CAUSES[core.cause[b, c]]``."""
NONE, GOAL, COLLISION, LOST, DEADLINE = range(5)
_BIG = np.float32(1e30)  # "infinitely far": arithmetic masking, measured far faster than where


def random_walk_actions(rng: np.random.Generator, shape, cfg: WorldConfig) -> np.ndarray:
    """The paper's random walk: a fresh uniform heading every slot, as intruder actions.

    ``shape``: e.g. ``(B, N)`` ([B, N] int64 actions in ``[0, intruder_headings)``), or
    ``None`` for one action.  The one implementation of the random walk: the core plays it
    when ``step`` gets no intruder actions, ``wrappers.RandomWalk`` is it as a policy."""
    return rng.integers(0, cfg.intruder_headings, size=shape)


def draw_intruder_starts(rng: np.random.Generator, n: int, cfg: WorldConfig):
    """Random intruder starts for ``n`` episodes: ``([n, N, 2] uniform points in the area,
    metres; [n, N] uniform heading actions)``.  The one implementation: ``Core`` draws every
    per-episode start with it and :func:`task_paths` a task's fixed start."""
    ip = rng.uniform(0.0, cfg.area_size, size=(n, cfg.intruders, 2))
    ih = rng.integers(0, cfg.intruder_headings, size=(n, cfg.intruders))
    return ip, ih


class TaskPaths(NamedTuple):
    """A task's intruder paths under ``intruder_paths = "per_task"`` (:func:`task_paths`)."""

    positions: np.ndarray  # [N, 2] start points, metres
    headings: np.ndarray  # [N] start heading actions
    walk: np.ndarray  # [T, N] the random walk's action in each slot t = 0 … T−1


def task_paths(task: Task, cfg: WorldConfig) -> TaskPaths:
    """The intruders' starts and walk of ``task`` (docs/model.md §7): drawn, in that order, by
    :func:`draw_intruder_starts` and :func:`random_walk_actions` from the child stream
    ``PATH_STREAM`` of ``task.seed``, so every episode of the task, in any row, core or env,
    meets the same intruders on the same walk."""
    rng = stream(task.seed, PATH_STREAM)
    ip, ih = draw_intruder_starts(rng, 1, cfg)
    return TaskPaths(ip[0], ih[0], random_walk_actions(rng, (cfg.horizon, cfg.intruders), cfg))


class StepResult(NamedTuple):
    """What ``Core.reset`` and ``Core.step`` return.

    Observation arrays are C-contiguous ``[B, ·, D]``.  Every array is fresh for each call.
    """

    collector_obs: np.ndarray  # [B, C, D_c] float32
    intruder_obs: np.ndarray  # [B, N, D_i] float32
    collector_reward: np.ndarray  # [B, C]
    intruder_reward: np.ndarray  # [B, N]
    collected: np.ndarray  # [B, C] data collected in this slot
    terminated: np.ndarray  # [B, C] bool: the collector ended in this slot
    active: np.ndarray  # [B, C] bool: the collector was flying during this slot
    done: np.ndarray  # [B] bool: every collector of the row has ended (before any autoreset)


class _Starts(NamedTuple):
    """``Core.reset``'s checked start arguments (float64 metres / radians, int actions)."""

    collector_positions: np.ndarray  # [B, C, 2]
    collector_headings: np.ndarray  # [B, C]
    intruder_positions: np.ndarray | None  # [B, N, 2], None: random starts
    intruder_actions: np.ndarray | None  # [B, N], None: random headings


class Core:
    """B episodes of the world, stepped together.

    State lives in *batch-last* arrays (``[U, B]``, ``[C, B]``, ``[G, B]``): every reduction over
    the few UAVs or GNs is then a handful of contiguous vector operations, which measured about
    20× faster in numpy than reducing a short trailing axis.  Read the state through the
    ``[B, ...]`` properties (``pos``, ``heading``, ``ended``, ...), which return copies.

    Args:
        cfg: the world.
        batch_size: B.
        dtype: float dtype of the state (float32: measured faster; observations are float32).
    """

    def __init__(self, cfg: WorldConfig | None = None, batch_size: int = 1,
                 dtype=np.float32) -> None:
        self.cfg = cfg = cfg or WorldConfig()
        if isinstance(batch_size, bool) or not isinstance(batch_size, (int, np.integer)) \
                or batch_size < 1:
            raise ConfigError(f"batch_size must be a positive integer, got {batch_size!r}")
        self.B = B = int(batch_size)
        self.C, self.N, self.U = cfg.collectors, cfg.intruders, cfg.n_uavs
        self.dtype = f = np.dtype(dtype).type
        self.rng = np.random.default_rng()
        self._turn = np.asarray(cfg.turn_angles, dtype=f)
        hk = 2 * np.pi * np.arange(cfg.intruder_headings) / cfg.intruder_headings
        # an intruder's displacement (metres) in one slot, by heading action
        self._step_dx = (np.cos(hk) * cfg.intruder_step).astype(f)
        self._step_dy = (np.sin(hk) * cfg.intruder_step).astype(f)
        self._intruder_hd = _wrap_as(hk, f)
        # heading after the reflection at the border, by (action, flipped x, flipped y)
        ref = np.arctan2(np.array([1, -1])[None, None, :] * np.sin(hk)[:, None, None],
                         np.array([1, -1])[None, :, None] * np.cos(hk)[:, None, None])
        self._reflected_hd = _wrap_as(ref, f).ravel()  # index 4·k + 2·fx + fy
        # what each entry of an observation means: ``observe`` writes by these
        self.collector_obs_layout = observation_layout(cfg, "collector")
        self.intruder_obs_layout = observation_layout(cfg, "intruder")
        self._start_x = (np.arange(self.C) * cfg.collector_spacing).astype(f)  # start points
        # ID_g bits by GN index + 1 (column 0: no GN, all zeros), most significant bit first
        g = np.arange(2 ** cfg.id_bits)
        self._id_tab = np.zeros((cfg.id_bits, 2 ** cfg.id_bits + 1), np.float32)
        self._id_tab[:, 1:] = (g[None] >> np.arange(cfg.id_bits - 1, -1, -1)[:, None]) & 1
        self.tasks: list[Task] = []
        self.G = 0
        U, C = self.U, self.C
        self._x = np.zeros((U, B), f)
        self._y = np.zeros((U, B), f)
        self._hd = np.zeros((U, B), f)
        self._vx = np.zeros((U, B), f)
        self._vy = np.zeros((U, B), f)
        self._present = np.zeros((U, B), bool)
        self._t = np.zeros(B, np.int64)
        self._ended = np.ones((C, B), bool)
        self._success = np.zeros((C, B), bool)
        self._cause = np.zeros((C, B), np.int8)
        self._ccol = np.zeros((C, B), bool)  # the collision was with another collector
        self._data = np.zeros((C, B), f)
        self._ret = np.zeros((C, B), np.float64)
        self._conn = np.full((C, B), -1, np.int64)
        self._reset_called = False
        self._consts(cfg)

    def _consts(self, cfg: WorldConfig) -> None:
        """What the kernels read besides the state (``uavswarm._kernels``): the world's
        constants as one record (``_kernels.world_dtype``) and the step's scratch
        (``_kernels.Slot``), made once; ``_bind`` hands them to the kernels with the state."""
        f = self.dtype
        L, tol = f(cfg.area_size), f(BORDER_TOLERANCE)
        lc, li = self.collector_obs_layout, self.intruder_obs_layout
        fx, fy = cfg.final_area_center
        hit = {"none": 0.0, "avoid": 1.0}.get(cfg.intruder_reward, -1.0) * cfg.collision_penalty
        w = np.zeros(1, _kernels.world_dtype(f))
        for name, value in (
                ("step", cfg.collector_step), ("L", L), ("tol", tol), ("two_pi", 2 * np.pi),
                ("pi", np.pi), ("col2", (2 * cfg.uav_radius) ** 2),
                ("fa", L - f(cfg.final_area_size)), ("data_reward", cfg.data_reward),
                ("step_cost", cfg.step_cost), ("tiny", 1e-30), ("big", _BIG), ("zero", 0),
                ("one", 1), ("start_hd", _wrap_as(cfg.start_heading, f)),
                ("col_penalty", cfg.collision_penalty), ("lost_penalty", cfg.lost_penalty),
                ("time_penalty", cfg.time_penalty), ("hit_reward", hit),
                ("prox_penalty", cfg.proximity_penalty), ("prox_margin", cfg.proximity_margin),
                ("cpa_horizon", CPA_HORIZON),
                ("obs_L", cfg.area_size), ("inv_L", 1 / cfg.area_size), ("goal_x", fx),
                ("goal_y", fy), ("goal_norm", cfg.collector_step * cfg.horizon),
                ("sense2", cfg.sensing_range ** 2),
                ("ego_scale", cfg.area_size / cfg.sensing_range if cfg.sensing_range > 0
                 else 0.0),
                ("cpa_q", cfg.collector_step / cfg.sensing_range if cfg.sensing_range > 0
                 else 0.0),
                ("intruder_speed", cfg.intruder_step / cfg.collector_step),
                ("horizon", cfg.horizon), ("n_slots", max(min(cfg.max_sensed, self.U - 1), 0)),
                ("frame", _kernels.FRAMES.index(cfg.sensed_frame)),
                ("c_position", lc.position.start), ("c_time", lc.time.start),
                ("c_heading", lc.heading.start), ("c_goal_distance", lc.goal_distance.start),
                ("c_gn_data", lc.gn_data.start), ("c_gn_id", lc.gn_id.start),
                ("c_center", lc.center.start if cfg.knows_center else -1),
                ("c_sensed", lc.sensed.start), ("i_position", li.position.start),
                ("i_time", li.time.start), ("i_heading", li.heading.start),
                ("i_sensed", li.sensed.start),
                ("swept", cfg.collision_check == "swept"),
                ("intruder_reward", cfg.intruder_reward != "none")):
            w[name] = value
        self._world = w
        self._per_task = cfg.intruder_paths == "per_task"
        self._proximity = cfg.proximity_penalty > 0  # a training shaping (docs/model.md §3)
        self._team = cfg.team_reward > 0  # a training shaping (docs/model.md §3)
        C, N, B = self.C, self.N, self.B
        # the step's scratch (not state: overwritten by every step before it is read)
        self._tmp = _kernels.Slot(*(np.empty((C, B), f) for _ in range(4)),
                                  *(np.empty((C, B), bool) for _ in range(4)),
                                  np.zeros((N, B), bool))
        self._state = None  # the kernels' State, made by set_tasks (``_bind``)
        # ``finish`` without an autoreset: no rows start anew
        self._no_starts = np.zeros((0, N, 2)), np.zeros((0, N), f)
        self._no_rows = np.zeros(B, bool)

    def __getstate__(self) -> dict:
        """A copy (pickle, ``copy.deepcopy``; SuperSuit's vector envs pickle the env) takes the
        arrays, not the kernels' ``State`` (a numba object), which ``__setstate__`` makes
        again for the copy's arrays."""
        state = self.__dict__.copy()
        state.pop("_state", None)
        return state

    def __setstate__(self, state: dict) -> None:
        """The copy's world record goes back onto the one dtype object of
        ``_kernels.world_dtype`` (a pickled record comes back with an equal, new one), and
        its ``State`` is made (once it has tasks)."""
        self.__dict__.update(state)
        self._world = self._world.view(_kernels.world_dtype(self.dtype))
        self._state = None
        if self.tasks:
            self._bind()

    # ------------------------------------------------------------------ [B, ...] views
    pos = property(lambda s: np.stack([s._x.T, s._y.T], -1),
                   doc="[B, U, 2] UAV positions, metres (collectors first).")
    heading = property(lambda s: s._hd.T.copy(),
                       doc="[B, U] headings, radians in [−π, π) (as rounded to the state's "
                           "dtype: Φ/π is in [−1, 1)).")
    vel = property(lambda s: np.stack([s._vx.T, s._vy.T], -1),
                   doc="[B, U, 2] last slot's displacement ÷ collector_step.")
    present = property(lambda s: s._present.T.copy(), doc="[B, U] UAVs still in the world.")
    t = property(lambda s: s._t.copy(), doc="[B] slots used.")
    ended = property(lambda s: s._ended.T.copy(), doc="[B, C] collectors whose episode ended.")
    success = property(lambda s: s._success.T.copy(), doc="[B, C] reached the final area.")
    cause = property(lambda s: s._cause.T.copy(), doc="[B, C] codes into ``CAUSES``.")
    collided_with_collector = property(
        lambda s: s._ccol.T.copy(),
        doc="[B, C] the collector's collision (cause 'collision') had another collector among "
            "its partners (False otherwise, and always with one collector): collisions "
            "between collectors counted apart from those with intruders.")
    data_collected = property(lambda s: s._data.T.astype(np.float64),
                              doc="[B, C] data collected this episode, Σ_t c_t.")
    episode_return = property(lambda s: s._ret.T.copy(), doc="[B, C] Σ_t r_t this episode.")
    connected = property(lambda s: s._conn.T.copy(), doc="[B, C] connected GN (−1: none).")
    gn_remaining = property(lambda s: s._grem.T.astype(np.float64),
                            doc="[B, G] data left at each GN (padding GNs hold 0).")
    gn_pos = property(lambda s: np.stack([s._gx.T, s._gy.T], -1), doc="[B, G, 2] metres.")

    @property
    def done(self) -> np.ndarray:
        """[B] bool: every collector of the row has ended."""
        return self._ended.all(axis=0)

    # ------------------------------------------------------------------ tasks and reset
    def set_tasks(self, tasks: Task | Sequence[Task]) -> None:
        """Give each row its task (one task is broadcast to every row).

        The episodes in flight no longer match their GNs afterwards, so the core must be
        ``reset`` before the next ``step`` (``reset(tasks)`` does both)."""
        if isinstance(tasks, Task):
            tasks = [tasks] * self.B
        tasks = list(tasks)
        if len(tasks) != self.B:
            raise ConfigError(f"need {self.B} tasks (one per row), got {len(tasks)}")
        for task in {id(t): t for t in tasks}.values():  # each distinct task once (B = K·E rows)
            if not isinstance(task, Task):
                raise ConfigError(f"expected a Task, got {type(task).__name__}")
            task.check_fits(self.cfg)
        f = self.dtype
        G = max(t.n_gns for t in tasks)
        gx, gy, gi = np.zeros((G, self.B), f), np.zeros((G, self.B), f), np.zeros((G, self.B), f)
        uniq: dict[int, int] = {}
        for b, task in enumerate(tasks):  # once per set_tasks, not per step
            n = task.n_gns
            gx[:n, b], gy[:n, b] = task.gn_positions[:, 0], task.gn_positions[:, 1]
            gi[:n, b] = task.gn_data
            uniq.setdefault(id(task), b)
        self.tasks, self.G = tasks, G
        # stale episodes: step() refuses, and reset(rows=...) needs every row, until reset()
        self._reset_called = False
        if self._per_task:
            self._set_paths(tasks, uniq)
        self._gx, self._gy, self._ginit = gx, gy, gi
        self._grem = gi.copy()
        # the GN each collector connects to at its start point: what an autoreset needs
        sx = np.broadcast_to(self._start_x[:, None], (self.C, self.B))
        self._conn_start = self._nearest_gn(sx, np.zeros((self.C, self.B), f), gx, gy, gi)
        self._center = np.array([t.cluster_center for t in tasks], f).T  # [2, B]
        P = np.array([t.tx_power for t in tasks])
        s2 = np.array([t.noise_power for t in tasks])
        gam = np.array([t.path_loss_exponent for t in tasks])
        H = np.array([t.altitude for t in tasks])
        # eqs. (3)–(4) as Rate = log2(1 + k·(d² + h2)^e), one (k, h2, e) per row
        self._rk, self._h2, self._e = (v.astype(f) for v in channel.snr_terms(P, s2, gam, H))
        if self._state is None:
            self._bind()
        else:  # the rest of the kernels' State is the same arrays
            _kernels.set_gns(self._state, gx, gy, self._grem, gi, self._center,
                             self._conn_start)

    def _bind(self) -> None:
        """The kernels' :class:`uavswarm._kernels.State` of this core's arrays, made by the
        first ``set_tasks`` (which later gives it only its new GNs) and by a copy."""
        self._state = _kernels.State(
            self._world,
            _kernels.Tables(self._turn, self._step_dx, self._step_dy, self._reflected_hd,
                            self._start_x, self._id_tab),
            _kernels.Agents(self._x, self._y, self._hd, self._vx, self._vy, self._present),
            _kernels.Episodes(self._t, self._ended, self._success, self._cause, self._ccol,
                              self._data, self._ret, self._conn),
            _kernels.GNs(self._gx, self._gy, self._grem, self._ginit, self._center,
                         self._conn_start),
            self._tmp)

    def _set_paths(self, tasks: list[Task], uniq: dict[int, int]) -> None:
        """``intruder_paths = "per_task"``: every row's fixed intruder starts ([B, N, 2],
        [B, N]) and the index of its task's walk in ``_walk_tab`` [K, T, N] (int16: headings are
        at most ``MAX_ACTIONS`` = 4096), one :func:`task_paths` per distinct task."""
        first = {key: k for k, key in enumerate(uniq)}
        paths = [task_paths(tasks[b], self.cfg) for b in uniq.values()]
        self._row_path = np.array([first[id(t)] for t in tasks], np.int64)
        self._path_ip = np.stack([p.positions for p in paths])[self._row_path]
        self._path_ih = np.stack([p.headings for p in paths])[self._row_path]
        self._walk_tab = np.stack([p.walk for p in paths]).astype(np.int16)

    def reset(self, tasks: Task | Sequence[Task] | None = None, seed: int | None = None, *,
              seeds: Sequence[int] | None = None, rows=None, intruder_positions=None,
              intruder_actions=None, collector_positions=None,
              collector_headings=None) -> StepResult:
        """Start new episodes.

        Args:
            tasks: one per row (or one for all); ``None`` keeps the current tasks.
            seed: reseeds the core's generator, from which intruder starts are drawn.
            seeds: one seed per row instead: row b's start is drawn from
                ``default_rng(seeds[b])`` exactly as a B = 1 core reset with ``seed=seeds[b]``
                draws it (so a batch row equals a ParallelEnv episode with that seed); unless
                ``seed`` is given, the core's generator is then reseeded from all of ``seeds``
                (child stream ``WALK_STREAM``, independent of every row's start stream).
                With ``intruder_paths = "per_task"`` neither seed changes the intruders: every
                row starts them, and walks them, on its task's paths (``task_paths``).
            rows: [B] bool: reset only these rows; the others are left untouched.  After
                ``set_tasks`` (or on a new core) every row must be reset first.
            intruder_positions: [B, N, 2] metres instead of random starts (hand-built cases).
            intruder_actions: [B, N] initial intruder headings as actions (default random).
            collector_positions: [B, C, 2] metres in the area instead of the start points
                (collector c at (c·collector_spacing, 0); collector 0 at (0, 0), docs/model.md §1).
            collector_headings: [B, C] radians instead of ``cfg.start_heading``.

        Every argument is validated before anything changes (a ``ConfigError`` leaves the core
        as it was).  Returns the first observations as a ``StepResult`` with zero rewards.
        """
        m, seed, seeds = self._check_reset_rows(tasks, seed, seeds, rows)
        starts = self._check_reset_starts(intruder_positions, intruder_actions,
                                          collector_positions, collector_headings)
        # every argument is valid: from here on the core changes
        if tasks is not None:
            self.set_tasks(tasks)  # validates before it changes anything
        self._apply_reset(m, self._draw_starts(seed, seeds, m), starts)
        B, C, N = self.B, self.C, self.N
        co, io = self.observe()
        zc, zn = np.zeros((B, C)), np.zeros((B, N))
        return StepResult(co, io, zc, zn, zc.copy(), np.zeros((B, C), bool),
                          np.zeros((B, C), bool), self.done)

    def _check_reset_rows(self, tasks, seed, seeds, rows):
        """``reset``'s task, row and seed arguments checked: ``(rows as [B] bool, seed, seeds)``."""
        B = self.B
        if tasks is not None and rows is not None:
            raise ConfigError("reset: give either new tasks or rows, not both")
        if tasks is None and not self.tasks:
            raise ConfigError("reset: no tasks yet; pass tasks on the first reset")
        m = np.ones(B, bool) if rows is None else np.asarray(rows)
        if m.dtype != bool or m.shape != (B,):  # integer indices would be read as a mask
            raise ConfigError(f"rows must have shape [{B}] and dtype bool, got shape {m.shape}, "
                              f"dtype {m.dtype}")
        if not self._reset_called and not m.all():
            # the rows left out would keep the old tasks' state (their GN indices may exceed G)
            raise ConfigError("reset: rows must be all True until a full reset follows new "
                              "tasks (set_tasks) or a new core")
        seed = check_seed(seed, "seed")
        if seeds is not None:
            seeds = list(seeds)
            if len(seeds) != B:
                raise ConfigError(f"need {B} seeds (one per row), got {len(seeds)}")
            seeds = [check_seed(s, f"seeds[{i}]", allow_none=False) for i, s in enumerate(seeds)]
        return m, seed, seeds

    def _check_reset_starts(self, intruder_positions, intruder_actions, collector_positions,
                            collector_headings) -> _Starts:
        """``reset``'s start arguments checked, the collectors' defaults filled in."""
        cfg, B, C, N = self.cfg, self.B, self.C, self.N
        if intruder_positions is not None:
            intruder_positions = _in_area(intruder_positions, (B, N, 2), "intruder_positions",
                                          cfg.area_size)
        if intruder_actions is not None:
            intruder_actions = _check_discrete(intruder_actions, (B, N), cfg.intruder_headings,
                                               "reset: intruder", ConfigError)
        if collector_positions is None:
            cp = np.zeros((B, C, 2))
            cp[..., 0] = self._start_x
        else:
            cp = _in_area(collector_positions, (B, C, 2), "collector_positions", cfg.area_size)
        if collector_headings is None:
            ch = np.full((B, C), cfg.start_heading)
        else:
            ch = _as_shape(collector_headings, (B, C), "collector_headings", float)
        return _Starts(cp, ch, intruder_positions, intruder_actions)

    def _draw_starts(self, seed: int | None, seeds: list[int] | None, m: np.ndarray):
        """Intruder starts ``([B, N, 2] metres, [B, N] heading actions)``: random, or each
        row's task's own with ``intruder_paths = "per_task"``; reseeds the core's generator
        from ``seed`` or, failing that, from ``seeds`` (see ``reset``)."""
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        if self._per_task:
            drawn = self._path_ip, self._path_ih
        elif seeds is None:
            return self._draw_start(self.rng, self.B)
        else:
            ip, ih = np.zeros((self.B, self.N, 2)), np.zeros((self.B, self.N), np.int64)
            for b in np.flatnonzero(m):  # reset only; a step never loops over rows
                ip[b], ih[b] = self._draw_start(np.random.default_rng(seeds[b]), 1)
            drawn = ip, ih
        if seeds is not None and seed is None:  # the random walk and autoreset's starts are
            # seeded too, from a child stream: default_rng(seeds) itself is row 0's start
            # stream when B = 1
            self.rng = np.random.default_rng(
                np.random.SeedSequence(seeds, spawn_key=(WALK_STREAM,)))
        return drawn

    def _apply_reset(self, m: np.ndarray, drawn, starts: _Starts) -> None:
        """Rows ``m`` start their episodes: intruders from ``drawn`` (random starts) unless
        ``starts`` gives them, collectors from ``starts``; each collector connects to its
        nearest GN."""
        ip, ih = drawn
        if starts.intruder_positions is not None:
            ip = starts.intruder_positions
        if starts.intruder_actions is not None:
            ih = starts.intruder_actions
        C, cols = self.C, np.flatnonzero(m)
        cp = starts.collector_positions[cols]
        self._start_rows(cols, cp[..., 0].T, cp[..., 1].T,
                         _wrap_as(starts.collector_headings[cols].T, self.dtype),
                         ip[cols, :, 0].T, ip[cols, :, 1].T, self._intruder_hd[ih[cols].T])
        self._conn[:, cols] = self._nearest_gn(self._x[:C, cols], self._y[:C, cols],
                                               self._gx[:, cols], self._gy[:, cols],
                                               self._grem[:, cols])
        self._reset_called = True

    def _start_rows(self, cols, cx, cy, chd, ix, iy, ihd) -> None:
        """Columns ``cols`` (integer row indices: measured ~4× faster than a boolean mask at
        B = 8192) start a new episode: collectors at ``cx, cy`` [C, n] metres with headings
        ``chd``, intruders at ``ix, iy`` [N, n] with headings ``ihd`` (anything broadcasting to
        those shapes), every counter zeroed and each GN full again.  The caller connects the
        collectors."""
        C = self.C
        self._x[:C, cols], self._y[:C, cols], self._hd[:C, cols] = cx, cy, chd
        self._x[C:, cols], self._y[C:, cols], self._hd[C:, cols] = ix, iy, ihd
        for arr in (self._vx, self._vy, self._data, self._ret, self._cause, self._ccol):
            arr[:, cols] = 0  # _cause: NONE
        self._t[cols] = 0
        self._present[:, cols] = True
        self._ended[:, cols] = False
        self._success[:, cols] = False
        self._grem[:, cols] = self._ginit[:, cols]

    def _draw_start(self, rng: np.random.Generator, n: int):
        """Intruder starts: uniform points in the area, uniform headings."""
        return draw_intruder_starts(rng, n, self.cfg)

    # ------------------------------------------------------------------ step
    def check_actions(self, collector_actions, intruder_actions=None):
        """Validate actions ([B, C] and [B, N] ints; ``intruder_actions`` may be ``None``):
        ``(collector, intruder or None)`` as integer arrays; an error names the offending
        value.  Draws nothing: ``step`` plays the random walk where this returns ``None``."""
        cfg = self.cfg
        a = _check_discrete(collector_actions, (self.B, self.C), cfg.n_actions, "collector")
        if intruder_actions is not None:
            intruder_actions = _check_discrete(intruder_actions, (self.B, self.N),
                                               cfg.intruder_headings, "intruder")
        return a, intruder_actions

    def intruder_walk(self, rng: np.random.Generator | None = None) -> np.ndarray:
        """[B, N] int64: the random-walk intruders' actions of the next step, what ``step``
        plays when it gets no intruder actions.  ``intruder_paths = "per_episode"``: a fresh
        ``random_walk_actions`` draw from ``rng`` (default: the core's generator);
        ``"per_task"``: each row's task's walk at the row's slot t (``task_paths``; ``rng`` is
        not drawn from).  Callers that play some intruders by policies and the others by the
        walk start from this (``agents.rollout``, ``CollectorVectorEnv``)."""
        if self._per_task:
            t = np.minimum(self._t, self.cfg.horizon - 1)  # a done row's t may be T
            return self._walk_tab[self._row_path, t].astype(np.int64)
        return random_walk_actions(self.rng if rng is None else rng, (self.B, self.N), self.cfg)

    def step(self, collector_actions, intruder_actions=None, autoreset: bool = False, *,
             intruder_obs: bool = True) -> StepResult:
        """Advance every row by one slot (see the module docstring for the order of events).

        Args:
            collector_actions: [B, C] ints in ``[0, n_actions)`` (ignored for ended collectors).
            intruder_actions: [B, N] ints in ``[0, intruder_headings)``; ``None`` plays the
                paper's random walk (``intruder_walk``: from the core's generator, or each
                row's task's walk with ``intruder_paths = "per_task"``).
            autoreset: rows that are done after this slot start a new episode of the same task
                at once (intruder starts from the core's generator, or the task's own with
                ``intruder_paths = "per_task"``); the returned observations
                of those rows are then the new episode's first ones, while rewards, ``terminated``
                and ``done`` describe the slot that ended the old one.
            intruder_obs: ``False`` skips building the intruders' observations, and the
                result's ``intruder_obs`` is ``None``: for callers that read none (the
                intruders random-walk or follow their task's paths, e.g. a rollout with no
                intruder policy).  Nothing else changes.
        """
        if not self._reset_called:
            raise RuntimeError("step() called before reset()")
        if not isinstance(intruder_obs, (bool, np.bool_)):
            raise TypeError(f"intruder_obs must be True or False, got {intruder_obs!r}")
        a, ia = self.check_actions(collector_actions, intruder_actions)
        if ia is None:
            ia = self.intruder_walk()
        a, ia = (np.ascontiguousarray(v, dtype=np.int64) for v in (a, ia))
        B, C, N, tmp = self.B, self.C, self.N, self._tmp
        _kernels.turn(self._state, a)  # phase 1a
        np.cos(tmp.hc, out=tmp.cos)  # numpy's transcendental functions: see _kernels
        np.sin(tmp.hc, out=tmp.sin)
        out = _kernels.StepOut(np.empty((B, C)), np.empty((B, C)), np.empty((B, C), bool),
                               np.empty((B, N)), np.empty((B, C), bool), np.empty(B, bool))
        _kernels.move(self._state, ia)  # phases 1-3, the moves committed
        rate = channel.rate_at(tmp.d2g, self._rk, self._h2, self._e)  # eq. (4), [C, B]
        n_done = _kernels.settle(self._state, rate, tuple(out))  # phases 4-6, done rows closed
        if self._team:
            self._team_share(out.collected, out.active, out.terminated, out.reward)
        ip, ihd = self._restart_starts(out.done, n_done if autoreset else 0)
        co, io = self._observations(bool(intruder_obs))
        _kernels.finish(self._state, out.done, ip, ihd, co, io)  # the autoreset, observations
        if not intruder_obs:
            io = None
        return StepResult(co, io, out.reward, out.intruder_reward, out.collected,
                          out.terminated, out.active, out.done)

    def _team_share(self, got: np.ndarray, active: np.ndarray, term: np.ndarray,
                    r: np.ndarray) -> None:
        """``team_reward`` w (a training shaping, docs/model.md §3), added to this slot's
        rewards ``r`` [B, C] and to the episode returns: every collector flying in the slot
        (``active``) gets w·ε·(the data ``got`` [B, C] of the row's other collectors in this
        slot); one that reached the final area in it (``term`` and success) also w·ε·(the
        other collectors' data so far), the team's share of R_goal."""
        w = self.cfg.team_reward * self.cfg.data_reward
        extra = w * (got.sum(1, keepdims=True) - got) * active
        goal = term & self._success.T
        if goal.any():
            data = self._data.T.astype(np.float64)
            extra += w * (data.sum(1, keepdims=True) - data) * goal
        r += extra
        self._ret += extra.T

    def _restart_starts(self, done: np.ndarray, n: int):
        """The intruders' starts ``([n, N, 2] metres, [n, N] headings)`` of the autoreset of
        the ``n`` rows ``done`` [B] (same tasks; fresh intruders from the core's generator,
        drawn as ``_draw_start`` draws them, or, ``per_task``, the task's own); the start GN of
        each row was precomputed by ``set_tasks`` (``uavswarm._kernels.finish``)."""
        if n == 0:
            return self._no_starts
        if self._per_task:  # each row's task's own start
            rows = np.flatnonzero(done)
            ip, ih = self._path_ip[rows], self._path_ih[rows]
        else:
            ip, ih = self._draw_start(self.rng, n)
        return ip, self._intruder_hd[ih]

    # ------------------------------------------------------------------ observations
    def observe(self, intruders: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
        """Every agent's sensing-limited observation: ``([B, C, D_c], [B, N, D_i])`` float32,
        written field by field at the offsets of ``collector_obs_layout`` /
        ``intruder_obs_layout`` (``uavswarm._kernels.finish``); ``intruders=False``: the
        collectors' only, and ``None`` for the intruders'."""
        co, io = self._observations(intruders)
        ip, ihd = self._no_starts
        _kernels.finish(self._state, self._no_rows, ip, ihd, co, io)
        return co, (io if intruders else None)

    def _observations(self, intruders: bool) -> tuple[np.ndarray, np.ndarray]:
        """Fresh observation arrays ``[B, C, D_c]``, ``[B, N or 0, D_i]`` float32."""
        return (np.empty((self.B, self.C, self.collector_obs_layout.dim), np.float32),
                np.empty((self.B, self.N if intruders else 0, self.intruder_obs_layout.dim),
                         np.float32))

    def _nearest_gn(self, px, py, gx, gy, rem) -> np.ndarray:
        """[C, n] index of the GN nearest to the collectors at ``px, py`` [C, n] among those
        with ``rem`` [G, n] > 0 (the lowest index on a tie), −1 where none has data
        (``uavswarm._kernels.nearest_gn``, the one used when a GN is emptied)."""
        out = np.empty(px.shape, np.int64)
        _kernels.connect(self._world, *(np.ascontiguousarray(v) for v in (px, py, gx, gy, rem)),
                         out)
        return out

    # ------------------------------------------------------------------ views
    def row_info(self, b: int) -> dict:
        """Plain-Python summary of row ``b`` (the env's infos and tests read this)."""
        n = self.tasks[b].n_gns
        return {
            "t": int(self._t[b]),
            "positions": np.stack([self._x[:, b], self._y[:, b]], -1).astype(float).tolist(),
            "headings": self._hd[:, b].astype(float).tolist(),
            "connected": self._conn[:, b].tolist(),
            "data_collected": self._data[:, b].astype(float).tolist(),
            "episode_return": self._ret[:, b].tolist(),
            "ended": self._ended[:, b].tolist(),
            "success": self._success[:, b].tolist(),
            "cause": [CAUSES[c] for c in self._cause[:, b]],
            "gn_remaining": self._grem[:n, b].astype(float).tolist(),
        }


def _wrap(angle):
    """Wrap radians to [−π, π)."""
    return (angle + np.pi) % (2 * np.pi) - np.pi


def _wrap_as(angle, dtype):
    """Wrap radians to [−π, π) in ``dtype``: a value that rounds up to ``dtype(π)`` becomes
    ``−dtype(π)``, the same convention as the step's own wrapping (Φ/π stays in [−1, 1))."""
    dtype = np.dtype(dtype).type
    a = np.asarray(_wrap(np.asarray(angle, np.float64))).astype(dtype)
    a = a - dtype(2 * np.pi) * (a >= dtype(np.pi))
    return a if a.ndim else dtype(a)


def _in_area(value, shape, name, side):
    """``value`` as float64 points of ``shape`` (metres) inside [0, side]², else a ConfigError."""
    arr = _as_shape(value, shape, name, float)
    if np.any(arr < 0) or np.any(arr > side):
        raise ConfigError(f"{name} must lie in [0, {side}]²")
    return arr


def _as_shape(value, shape, name, kind):
    arr = np.asarray(value, dtype=np.float64 if kind is float else np.int64)
    if arr.shape != shape:
        raise ConfigError(f"{name} must have shape {list(shape)}, got {list(arr.shape)}")
    if kind is float and not np.all(np.isfinite(arr)):
        raise ConfigError(f"{name} must be finite")
    return arr


BORDER_TOLERANCE = 1e-4
"""Metres beyond [0, L]² that still count as inside (docs/model.md §7): a float32 position can
put a collector that exact arithmetic puts on the border (a move at 75° then one at 105°) at
−1e−6 m, and that is not "lost"."""


def _check_discrete(actions, shape, n, who, error=ValueError):
    """``actions`` as an integer array of ``shape`` in [0, n); else ``error`` naming the first
    offending value (integral floats are accepted)."""
    a = np.asarray(actions)
    if a.shape != shape:
        raise error(f"{who} actions must have shape {list(shape)}, got {list(a.shape)}")
    if a.dtype.kind not in "iuf":
        first = a.flat[0] if a.size else a
        raise error(f"{who} actions must be integers in [0, {n}), got {first!r} "
                    f"(dtype {a.dtype})")
    if a.dtype.kind == "f":
        bad = ~np.isfinite(a) | (a != np.round(a))
        if bad.any():
            raise error(f"{who} actions must be integers in [0, {n}), got "
                        f"{a[bad].flat[0].item()!r} (dtype {a.dtype})")
    if a.size and (a.min() < 0 or a.max() >= n):  # checked before any cast: 1e20 stays 1e20
        raise error(f"{who} action {a[(a < 0) | (a >= n)].flat[0].item()!r} is outside "
                    f"Discrete({n})")
    return a.astype(np.int64) if a.dtype.kind == "f" else a
