"""A frozen copy of the numpy core before the compiled kernels (commit 71a10d1), kept only as
the reference that tests/test_core_equivalence.py replays episodes through.

The batched simulation core: the only place where the world moves.

``Core`` holds the state of B independent episodes (any mix of tasks, e.g. K tasks × E episodes)
as arrays with a leading batch axis and advances all of them with one vectorised ``step``: no
Python loop over the batch or over UAVs.  The PettingZoo env, the wrappers and the trainers are
views of it.

UAV axis ``U = collectors + intruders``: indices ``0..C-1`` are collectors, ``C..U-1``
intruders.  Shapes below use B (batch), C (collectors), N (intruders), G (GNs, padded to the
largest task of the batch).

One slot of the world (docs/model.md §2–3), in this order (``Core.step`` calls one method per
phase):

1. *move* (``_move_collectors``, ``_move_intruders``): every live collector turns by its
   action's angle (``cfg.turn_angles``) and flies ``collector_step`` metres; every intruder
   flies ``intruder_step`` metres along its action's heading ``2πk/intruder_headings`` and is
   reflected at the border (it never leaves the area; the swept check uses the straight
   segment from its old to its new point);
2. *lost* (``_lost``): a collector whose new point is outside [0, L]² is lost (P_lost);
3. *collision* (``_collisions``): a collector whose move comes closer than 2·r_u to another UAV
   present in the slot (closest approach of the two straight-line moves, or the end points only
   with ``collision_check="endpoint"``) collides (P_col).  Intruder–intruder encounters are not
   checked: they do not end anything;
4. *collect* (``_collect``, then ``_reconnect``): collectors that neither collided nor got lost
   collect ``c = min(Rate(d at the new point), remaining data of the connected GN)`` (eqs. 3–4
   through ``uavswarm.channel``; several collectors on one GN share what is left in proportion
   to their rates); a collector whose GN is empty connects to the nearest GN that still has
   data, effective from the next slot;
5. *end* (``_goal_and_deadline``): *goal*: a collector inside the final area ends with
   R_goal = ε·Σc (its episode's data); *deadline*: a collector that has used T slots outside the
   final area ends with P_time;
6. *reward* (``_reward``, eq. 5) ``r = ε·c + P_col + P_lost + P_time + R_goal − step_cost``;
   then ``_record_endings`` and ``_intruder_reward``.

When every collector of a row has ended, the row is *done* (``_close_done_rows``): its
intruders are truncated and the row is frozen (later steps leave it unchanged) until it is
reset.

Observations are built for every agent at every step (``observe``), field by field through
:func:`uavswarm.layout.observation_layout`, which also documents them (with the defaults a
collector sees 19 values, an intruder 14).  Sensing: the ``max_sensed`` nearest other UAVs
present in the slot within ``sensing_range`` (``≤``), every UAV alike.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from uavswarm import channel
from uavswarm._malloc import keep_freed_memory
from uavswarm.config import ConfigError, WorldConfig
from uavswarm.layout import SENSED_WIDTH, collector_obs_dim, intruder_obs_dim, observation_layout
from uavswarm.seeding import WALK_STREAM, check_seed
from uavswarm.tasks import Task

__all__ = ["CAUSES", "Core", "SENSED_WIDTH", "StepResult", "collector_obs_dim",
           "intruder_obs_dim", "random_walk_actions"]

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


class StepResult(NamedTuple):
    """What ``Core.reset`` and ``Core.step`` return.

    Observation arrays are ``[B, ·, D]`` views of batch-last buffers (not C-contiguous; use
    ``np.ascontiguousarray`` where that matters).  Every array is fresh for each call.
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
        if B >= 256:
            keep_freed_memory()  # see uavswarm/_malloc.py: measured 1.4× faster steps at 8192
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
        self._start_hd = _wrap_as(cfg.start_heading, f)
        # what each entry of an observation means: ``observe`` writes by these
        self.collector_obs_layout = observation_layout(cfg, "collector")
        self.intruder_obs_layout = observation_layout(cfg, "intruder")
        self._start_x = (np.arange(self.C) * cfg.collector_spacing).astype(f)  # start points
        # ID_g bits by GN index + 1 (column 0: no GN, all zeros), most significant bit first
        g = np.arange(2 ** cfg.id_bits)
        self._id_tab = np.zeros((cfg.id_bits, 2 ** cfg.id_bits + 1), np.float32)
        self._id_tab[:, 1:] = (g[None] >> np.arange(cfg.id_bits - 1, -1, -1)[:, None]) & 1
        iu, ju = np.triu_indices(self.U, 1)
        self._pairs = (iu, ju)
        pair_of = np.full((self.U, self.U), len(iu))  # the diagonal reads the "far" row
        pair_of[iu, ju] = pair_of[ju, iu] = np.arange(len(iu))
        self._pair_of = pair_of
        self._arB = np.arange(B)
        self._not_self = ~np.eye(self.U, dtype=bool)[:, :, None]  # [U, U, 1]
        # sensing scratch: argmin keys as small unsigned ints (measured ~15× faster than the
        # same arithmetic in float32), flat offsets of each observer's row of the [U, U, B]
        # distances, and the sensed features with a zero sentinel entry at the end
        self._key_t = np.uint8 if 2 * self.U - 1 <= 255 else np.uint16
        self._arU_key = np.arange(self.U, dtype=self._key_t)[None, :, None]
        self._row_off = (np.arange(self.U) * self.U * B)[:, None]
        self._feat = np.zeros((SENSED_WIDTH - 1, self.U * B + 1), np.float32)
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
        self._data = np.zeros((C, B), f)
        self._ret = np.zeros((C, B), np.float64)
        self._conn = np.full((C, B), -1, np.int64)
        self._reset_called = False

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
        for task in tasks:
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
        self._reset_called = False  # stale episodes: step() refuses until reset()
        self._gx, self._gy, self._ginit = gx, gy, gi
        self._grem = gi.copy()
        # the GN each collector connects to at its start point: what an autoreset needs
        sx = np.broadcast_to(self._start_x[:, None], (self.C, self.B))
        self._conn_start = _nearest_gn(sx, np.zeros((self.C, self.B), f), gx, gy, gi)
        self._center = np.array([t.cluster_center for t in tasks], f).T  # [2, B]
        P = np.array([t.tx_power for t in tasks])
        s2 = np.array([t.noise_power for t in tasks])
        gam = np.array([t.path_loss_exponent for t in tasks])
        H = np.array([t.altitude for t in tasks])
        # eqs. (3)–(4) as Rate = log2(1 + k·(d² + h2)^e), one (k, h2, e) per row
        self._k, self._h2, self._e = (v.astype(f) for v in channel.snr_terms(P, s2, gam, H))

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
            rows: [B] bool: reset only these rows; the others are left untouched.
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
        m = np.ones(B, bool) if rows is None else np.asarray(rows, bool)
        if m.shape != (B,):
            raise ConfigError(f"rows must have shape [{B}], got {m.shape}")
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
        """Random intruder starts ``([B, N, 2] metres, [B, N] heading actions)``; reseeds the
        core's generator from ``seed`` or, failing that, from ``seeds`` (see ``reset``)."""
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        if seeds is None:
            return self._draw_start(self.rng, self.B)
        ip, ih = np.zeros((self.B, self.N, 2)), np.zeros((self.B, self.N), np.int64)
        for b in np.flatnonzero(m):  # reset only; a step never loops over rows
            ip[b], ih[b] = self._draw_start(np.random.default_rng(seeds[b]), 1)
        if seed is None:  # the random walk and autoreset's starts are seeded too, from a child
            # stream: default_rng(seeds) itself is row 0's start stream when B = 1
            self.rng = np.random.default_rng(
                np.random.SeedSequence(seeds, spawn_key=(WALK_STREAM,)))
        return ip, ih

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
        self._conn[:, cols] = _nearest_gn(self._x[:C, cols], self._y[:C, cols],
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
        for arr in (self._vx, self._vy, self._data, self._ret, self._cause):
            arr[:, cols] = 0  # _cause: NONE
        self._t[cols] = 0
        self._present[:, cols] = True
        self._ended[:, cols] = False
        self._success[:, cols] = False
        self._grem[:, cols] = self._ginit[:, cols]

    def _draw_start(self, rng: np.random.Generator, n: int):
        """Intruder starts: uniform points in the area, uniform headings."""
        ip = rng.uniform(0.0, self.cfg.area_size, size=(n, self.N, 2))
        ih = rng.integers(0, self.cfg.intruder_headings, size=(n, self.N))
        return ip, ih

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

    def step(self, collector_actions, intruder_actions=None, autoreset: bool = False
             ) -> StepResult:
        """Advance every row by one slot (see the module docstring for the order of events).

        Args:
            collector_actions: [B, C] ints in ``[0, n_actions)`` (ignored for ended collectors).
            intruder_actions: [B, N] ints in ``[0, intruder_headings)``; ``None`` plays the
                paper's random walk (``random_walk_actions``) from the core's generator.
            autoreset: rows that are done after this slot start a new episode of the same task
                at once (intruder starts from the core's generator); the returned observations
                of those rows are then the new episode's first ones, while rewards, ``terminated``
                and ``done`` describe the slot that ended the old one.
        """
        if not self._reset_called:
            raise RuntimeError("step() called before reset()")
        a, ia = self.check_actions(collector_actions, intruder_actions)
        if ia is None:
            ia = random_walk_actions(self.rng, (self.B, self.N), self.cfg)
        live = ~self._ended  # [C, B]
        row_live = live.any(0)  # [B]
        nx, ny = self._move_collectors(a, live)
        lost = self._lost(nx, ny, live)
        self._snap_to_area(nx, ny, live & ~lost)
        self._move_intruders(ia, row_live, nx, ny)
        dx, dy = nx - self._x, ny - self._y
        pair = self._collisions(nx, ny, dx, dy, live)  # [C, U, B]
        collided = pair.any(1)  # [C, B]
        ok = live & ~(collided | lost)
        got = self._collect(nx, ny, ok)
        self._commit_moves(nx, ny, dx, dy, row_live)
        self._reconnect(ok)
        goal, deadline = self._goal_and_deadline(ok, row_live)
        r = self._reward(live, got, collided, lost, goal, deadline)
        term = self._record_endings(live, collided, lost, goal, deadline)
        ir = self._intruder_reward(pair)
        done = self._close_done_rows(autoreset)
        co, io = self.observe()
        return StepResult(co, io, r.T.astype(np.float64), ir.T, got.T.astype(np.float64),
                          term.T.copy(), live.T.copy(), done)

    def _move_collectors(self, a: np.ndarray, live: np.ndarray):
        """Phase 1a: every live collector turns by action ``a`` [B, C] and flies one step;
        sets their headings and returns the new positions of every UAV ``(nx, ny)`` [U, B]
        (intruders still at their old points).  An ended collector turns by 0 and flies 0 m:
        its heading is kept."""
        cfg, C, f = self.cfg, self.C, self.dtype
        hc = self._hd[:C] + self._turn[a.T] * live
        hc = hc - f(2 * np.pi) * (hc >= np.pi) + f(2 * np.pi) * (hc < -np.pi)  # |turn| ≤ π
        nx, ny = self._x.copy(), self._y.copy()
        nx[:C] += f(cfg.collector_step) * np.cos(hc) * live
        ny[:C] += f(cfg.collector_step) * np.sin(hc) * live
        self._hd[:C] = hc
        return nx, ny

    def _move_intruders(self, ia: np.ndarray, row_live: np.ndarray, nx: np.ndarray,
                        ny: np.ndarray) -> None:
        """Phase 1b: every intruder of a live row flies along heading action ``ia`` [B, N],
        reflected at the border; writes its new point into ``nx, ny`` [U, B] and its heading.

        Done rows are rare and few (none at all under autoreset): move every row, then put the
        done ones back, instead of a np.where over the whole batch."""
        if not self.N:
            return
        C, L = self.C, self.dtype(self.cfg.area_size)
        x, y, hd = self._x, self._y, self._hd
        dead = np.flatnonzero(~row_live)
        iaT = ia.T
        rx, ry = x[C:] + self._step_dx.take(iaT), y[C:] + self._step_dy.take(iaT)
        flip = 4 * iaT + 2 * ((rx < 0) | (rx > L)) + ((ry < 0) | (ry > L))
        nx[C:] = L - np.abs(L - np.abs(rx))
        ny[C:] = L - np.abs(L - np.abs(ry))
        hd_dead = hd[C:, dead]
        hd[C:] = self._reflected_hd.take(flip)
        if dead.size:
            nx[C:, dead], ny[C:, dead] = x[C:, dead], y[C:, dead]
            hd[C:, dead] = hd_dead

    def _lost(self, nx: np.ndarray, ny: np.ndarray, live: np.ndarray) -> np.ndarray:
        """Phase 2: [C, B] live collectors whose new point is outside the area: beyond
        [0, L]² by more than ``BORDER_TOLERANCE`` (the border belongs to the area)."""
        C, tol = self.C, self.dtype(BORDER_TOLERANCE)
        lo, hi = -tol, self.dtype(self.cfg.area_size) + tol
        pcx, pcy = nx[:C], ny[:C]
        return live & ((pcx < lo) | (pcx > hi) | (pcy < lo) | (pcy > hi))

    def _snap_to_area(self, nx: np.ndarray, ny: np.ndarray, flying: np.ndarray) -> None:
        """Phase 2b: a flying collector (``flying`` [C, B]: live and not lost) that lies within
        ``BORDER_TOLERANCE`` outside the area (float rounding of a point that exact arithmetic
        puts on the border) is put on the border, so every position and observation of a
        flying collector is in [0, L]²."""
        C, L = self.C, self.dtype(self.cfg.area_size)
        for p in (nx[:C], ny[:C]):
            off = ((p < 0) | (p > L)) & flying
            if off.any():
                p[off] = np.clip(p[off], 0, L)

    def _collisions(self, nx, ny, dx, dy, live) -> np.ndarray:
        """Phase 3: [C, U, B] live collector c came closer than 2·r_u to UAV u, present in the
        slot, during the slot's straight moves (``dx, dy`` [U, B]; only at the new points
        ``nx, ny`` with ``collision_check="endpoint"``)."""
        cfg, C, x, y = self.cfg, self.C, self._x, self._y
        if cfg.collision_check == "swept":
            px, py = x[:C, None] - x[None], y[:C, None] - y[None]  # [C, U, B]
            vx, vy = dx[:C, None] - dx[None], dy[:C, None] - dy[None]
            vv = vx * vx
            vv += vy * vy
            pv = px * vx
            pv += py * vy
            np.negative(pv, out=pv)
            pv /= vv + (vv == 0)
            s = np.minimum(np.maximum(pv, 0, out=pv), 1, out=pv)  # closest approach in [0, 1]
            vx *= s
            vy *= s
            qx, qy = px + vx, py + vy
        else:
            qx, qy = nx[:C, None] - nx[None], ny[:C, None] - ny[None]
        qx *= qx
        qy *= qy
        qx += qy
        pair = (qx < self.dtype((2 * cfg.uav_radius) ** 2)) & self._present[None]
        pair &= self._not_self[:C]
        pair &= live[:, None]
        return pair

    def _collect(self, nx: np.ndarray, ny: np.ndarray, ok: np.ndarray) -> np.ndarray:
        """Phase 4: the data [C, B] that collectors ``ok`` collect at their new points from
        their connected GN (eq. 4 through ``channel.rate_at``), taken from the GNs' remaining
        data and added to the episodes' totals."""
        C, f = self.C, self.dtype
        pcx, pcy = nx[:C], ny[:C]
        conn = self._conn
        gi = np.maximum(conn, 0) * self.B + self._arB  # flat index of each collector's GN
        has = ok & (conn >= 0)
        d2g = (pcx - self._gx.take(gi)) ** 2 + (pcy - self._gy.take(gi)) ** 2
        rate = channel.rate_at(d2g, self._k, self._h2, self._e)
        rem = self._grem
        rem_c = rem.take(gi)
        if C == 1:
            got = np.minimum(rate, rem_c) * has
            rem.reshape(-1)[gi] = rem_c - got
        else:  # collectors on one GN share what is left in proportion to their rates
            want = rate * has
            ci = np.maximum(conn, 0)
            onehot = (ci[:, None] == np.arange(self.G)[None, :, None]) & has[:, None]
            demand = (onehot * want[:, None]).sum(0)  # [G, B]
            short = demand > rem
            share = np.where(short, rem / np.maximum(demand, f(1e-30)), 1)
            got = want * share.take(gi)
            rem[:] = np.where(short, 0, rem - demand)
        self._data += got
        return got

    def _commit_moves(self, nx, ny, dx, dy, row_live) -> None:
        """The new points become the state; velocities are the moves ÷ collector_step, except
        that a done row keeps its last velocities (it is frozen)."""
        step = self.dtype(self.cfg.collector_step)
        self._x, self._y = nx, ny
        frozen = ~row_live
        self._vx = dx / step + self._vx * frozen
        self._vy = dy / step + self._vy * frozen

    def _goal_and_deadline(self, ok: np.ndarray, row_live: np.ndarray):
        """Phase 5: counts the slot, then ``(goal, deadline)`` [C, B] among collectors ``ok``:
        inside the final area, or out of slots outside it."""
        cfg, C, f = self.cfg, self.C, self.dtype
        self._t += row_live
        fa = f(cfg.area_size) - f(cfg.final_area_size)
        goal = ok & (self._x[:C] >= fa) & (self._y[:C] >= fa)
        deadline = ok & ~goal & (self._t >= cfg.horizon)
        return goal, deadline

    def _reward(self, live, got, collided, lost, goal, deadline) -> np.ndarray:
        """Phase 6: eq. (5) for live collectors [C, B], added to the episodes' returns."""
        cfg = self.cfg
        r = (cfg.data_reward * got - cfg.step_cost + cfg.collision_penalty * collided
             + cfg.lost_penalty * lost + cfg.time_penalty * deadline
             + cfg.data_reward * self._data * goal) * live
        self._ret += r
        return r

    def _record_endings(self, live, collided, lost, goal, deadline) -> np.ndarray:
        """The collectors [C, B] that ended in this slot, with their cause and success."""
        term = live & (collided | lost | goal | deadline)
        # one cause per ended collector, in this priority (the events below are all ⊂ live)
        self._cause += (COLLISION * collided + LOST * (lost & ~collided) + GOAL * goal
                        + DEADLINE * deadline).astype(np.int8)
        self._success |= goal
        self._ended |= term
        return term

    def _intruder_reward(self, pair: np.ndarray) -> np.ndarray:
        """[N, B]: the ``cfg.intruder_reward`` preset for intruders a collector hit (``pair``
        from ``_collisions``); zeros with ``"none"``."""
        cfg, C, N = self.cfg, self.C, self.N
        if not N or cfg.intruder_reward == "none":
            return np.zeros((N, self.B))
        sign = 1.0 if cfg.intruder_reward == "avoid" else -1.0
        return sign * cfg.collision_penalty * pair[:, C:].any(0)

    def _close_done_rows(self, autoreset: bool) -> np.ndarray:
        """[B] rows whose collectors have all ended: their intruders leave (are no longer
        present); with ``autoreset`` those rows start a new episode at once."""
        done = self._ended.all(0)
        np.logical_not(self._ended, out=self._present[:self.C])
        self._present[self.C:] = ~done
        if autoreset and done.any():
            self._reset_rows_inplace(done)
        return done

    def _reset_rows_inplace(self, m: np.ndarray) -> None:
        """Reset of rows ``m`` [B] for autoreset (same tasks, fresh intruders), with the start
        GN of each row precomputed by ``set_tasks``."""
        rows = np.flatnonzero(m)
        ip, ih = self._draw_start(self.rng, rows.size)
        self._start_rows(rows, self._start_x[:, None], 0, self._start_hd,
                         ip[..., 0].T, ip[..., 1].T, self._intruder_hd[ih.T])
        self._conn[:, rows] = self._conn_start[:, rows]

    def _reconnect(self, mask: np.ndarray) -> None:
        """Collectors in ``mask`` [C, B] whose GN was emptied connect to the nearest GN that
        still has data (−1 when every GN is empty: data never comes back within an episode,
        so a collector connected to none stays so until its row is reset)."""
        conn, rem, C = self._conn, self._grem, self.C
        cur = rem.take(np.maximum(conn, 0) * self.B + self._arB)
        need = mask & (conn >= 0) & (cur <= 0)
        cols = np.flatnonzero(need.any(0))  # few rows per slot: work on those columns only
        if not cols.size:
            return
        j = _nearest_gn(self._x[:C, cols], self._y[:C, cols], self._gx[:, cols],
                        self._gy[:, cols], rem[:, cols])
        conn[:, cols] = np.where(need[:, cols], j, conn[:, cols])

    # ------------------------------------------------------------------ observations
    def observe(self) -> tuple[np.ndarray, np.ndarray]:
        """Every agent's sensing-limited observation: ``([B, C, D_c], [B, N, D_i])`` float32,
        written field by field through ``collector_obs_layout`` / ``intruder_obs_layout``."""
        cfg, C, N, B = self.cfg, self.C, self.N, self.B
        lc, li = self.collector_obs_layout, self.intruder_obs_layout
        L = np.float32(cfg.area_size)
        x, y = self._x.astype(np.float32, copy=False), self._y.astype(np.float32, copy=False)
        co = np.empty((lc.dim, C, B), np.float32)
        pos = co[lc.position]
        pos[0], pos[1] = x[:C] / L, y[:C] / L
        co[lc.time] = self._t / cfg.horizon
        fx, fy = cfg.final_area_center
        co[lc.goal_distance] = (np.sqrt((x[:C] - fx) ** 2 + (y[:C] - fy) ** 2)
                                / (cfg.collector_step * cfg.horizon))
        co[lc.heading] = self._hd[:C] / np.pi
        conn = self._conn
        gi = np.maximum(conn, 0) * B + self._arB
        co[lc.gn_data] = (conn >= 0) * self._grem.take(gi) / np.maximum(self._ginit.take(gi),
                                                                        1e-30)
        gn_id = co[lc.gn_id]
        for bit in range(cfg.id_bits):
            np.take(self._id_tab[bit], conn + 1, out=gn_id[bit], mode="wrap")
        if cfg.knows_center:
            co[lc.center] = (self._center / L)[:, None, :]
        io = np.empty((li.dim, N, B), np.float32)
        if N:
            pos = io[li.position]
            pos[0], pos[1] = x[C:] / L, y[C:] / L
            io[li.heading] = self._hd[C:] / np.pi
            io[li.time] = self._t / cfg.horizon
        self._sense(x, y, co[lc.sensed], io[li.sensed])
        return co.transpose(2, 1, 0), io.transpose(2, 1, 0)

    def _sense(self, x: np.ndarray, y: np.ndarray, out_c: np.ndarray, out_i: np.ndarray) -> None:
        """Write, per UAV, the nearest other UAVs present within sensing range, nearest first,
        each as (present, x/L, y/L, v_x, v_y) (empty slots all zero), into ``out_c``
        [5·max_sensed, C, B] (collectors) and ``out_i`` [5·max_sensed, N, B] (intruders)."""
        cfg, U, B, C = self.cfg, self.U, self.B, self.C
        n_slots = min(cfg.max_sensed, U - 1)
        out_c[SENSED_WIDTH * max(n_slots, 0):] = 0  # slots no UAV can fill
        out_i[SENSED_WIDTH * max(n_slots, 0):] = 0
        if n_slots <= 0:
            return
        # squared distances of the U(U−1)/2 unordered pairs, then spread to [U, U, B]
        iu, ju = self._pairs
        ddx, ddy = x[iu] - x[ju], y[iu] - y[ju]
        d2p = ddx * ddx
        d2p += ddy * ddy
        d2p += (d2p > np.float32(cfg.sensing_range ** 2)) * _BIG  # out of range: "infinitely" far
        d2 = np.concatenate([d2p, np.full((1, B), _BIG, np.float32)])[self._pair_of]
        d2 += (~self._present * _BIG)[None]  # absent UAVs are not sensed
        feat = self._feat  # [4, U·B + 1]: x/L, y/L, v_x, v_y of every UAV, then a zero
        inv_l = np.float32(1 / cfg.area_size)
        np.multiply(x.ravel(), inv_l, out=feat[0, :-1])
        np.multiply(y.ravel(), inv_l, out=feat[1, :-1])
        feat[2, :-1] = self._vx.ravel()
        feat[3, :-1] = self._vy.ravel()
        none = U * B  # the sentinel: an empty slot reads zeros
        for slot in range(n_slots):  # a loop over sensing slots, not over UAVs
            m = d2.min(1)  # [U, B]
            # first index of the minimum: min over (d2 > m)·U + u, in small unsigned ints
            key = (d2 > m[:, None]).view(np.uint8).astype(self._key_t, copy=False)
            key *= self._key_t(U)
            key += self._arU_key
            idx = key.min(1).astype(np.int64)
            idx *= B
            idx += self._arB  # flat index of the sensed UAV into [U, B]
            if slot + 1 < n_slots:  # the sensed UAV is not sensed again
                d2.reshape(-1)[self._row_off + idx] = _BIG  # (setitem: ~2× faster than put)
            hit = m < _BIG / 2
            idx -= none
            idx *= hit
            idx += none
            r = SENSED_WIDTH * slot
            out_c[r], out_i[r] = hit[:C], hit[C:]
            for i in range(SENSED_WIDTH - 1):  # indices are valid: "wrap" skips take's buffering
                np.take(feat[i], idx[:C], out=out_c[r + 1 + i], mode="wrap")
                np.take(feat[i], idx[C:], out=out_i[r + 1 + i], mode="wrap")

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


def _nearest_gn(px, py, gx, gy, rem) -> np.ndarray:
    """[C, n] index of the GN nearest to the collectors at ``px, py`` [C, n] among those with
    ``rem`` [G, n] > 0 (the lowest index on a tie), −1 where none has data."""
    G = gx.shape[0]
    d2 = (px[:, None] - gx[None]) ** 2 + (py[:, None] - gy[None]) ** 2
    d2 = d2 + (rem <= 0)[None] * _BIG  # [C, G, n]
    m = d2.min(1)
    j = ((d2 > m[:, None]) * np.float32(G) + np.arange(G, dtype=np.float32)[None, :, None]).min(1)
    return np.where(m < _BIG / 2, j.astype(np.int64), -1)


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
