"""The core's compiled phases (numba): one pass over the batch per phase, no temporaries.

``Core.step`` is four calls here with numpy between them: ``turn`` (phase 1a), numpy's
``cos`` and ``sin`` of the new headings, ``move`` (phases 1–3), eq. (4) through
``uavswarm.channel.rate_at`` (numpy's ``**`` and ``log2``), ``settle`` (phases 4–6), the
autoreset's random starts (numpy's generator), ``finish`` (the autoreset and the
observations).  The transcendental functions stay numpy's because numba's (libm's
``sinf``/``powf``/``log2f``) round differently from numpy's SIMD loops in the last bit where
numpy has SIMD loops of its own (it dispatches by the CPU's features); every other operation is
IEEE ``+ − × ÷ √ min max`` in a fixed order and dtype, so trajectories, observations and
rewards are the recorded ones bit for bit (tests/test_core_equivalence.py replays recorded
golden trajectories).

What a kernel reads and writes are named structures:

- ``world``: the world's constants, one record of :func:`world_dtype` (a one-element numpy
  structured array; the kernels read ``w = state.world[0]``, e.g. ``w.step``), in the state's
  dtype where the state's arithmetic uses them, float64 for the reward's penalties, float32
  for the observations', plus the observation layout's offsets;
- :class:`Tables`: lookup tables made once per core (turn angles, intruder displacements, …);
- :class:`Agents`: every UAV's state, ``[U, B]``; :class:`Episodes`: every collector's
  episode, ``[C, B]``; :class:`GNs`: each row's task, its GNs ``[G, B]``;
- :class:`Slot`: a step's scratch, ``[C, B]``; :class:`StepOut`: a step's ``[B, ·]`` results.

The core hands them over as one :class:`State` (a numba structref holding the world's
record and the NamedTuples of its arrays, made by the core with its first tasks), and
each kernel at the boundary reads its parts from it (``ag = state.agents``); the phases below it
take the parts they read and write by name.  A structref is unboxed at a fixed cost, not per
array as the same arrays are given one by one or in plain tuples, and a NamedTuple given to a
compiled function from Python costs more again (benchmarks/README.md).

State arrays are the core's batch-last ``[U, B]``, ``[C, B]``, ``[G, B]`` arrays, changed in
place.  Each kernel calls one function per phase, which loops over the
rows (every row is independent); the phases are documented in ``uavswarm.core``.  Phase
functions are called once per phase, not once per row: a compiled call that takes arrays costs
~80 ns (reference counts), as much as a row's whole phase (one loop over the rows calling every
phase per row, inlined or not, made the step 3× slower at B = 400 and 8192).
Inside a phase, the loops run over the rows innermost on 1-D row views (``xc = x[c]``, then
``xc[b]``): measured 2–3× faster than indexing the 2-D arrays as ``x[c, b]`` (collisions,
restart).  The constants a loop uses are read from the record into locals before it (a load
from the record inside the loop is not hoisted: it may alias the arrays the loop writes).
The kernels are single-threaded: on the project's 2-core machine, which always has
other work (torch, other jobs) on the second core, a numba ``prange`` loop over 32,768 rows
measured 1.7× slower on 2 threads than on 1 (and 14× slower for a light loop: the threads'
start and join), so a threaded step was not pursued.  ``error_model="numpy"``: a float
division is the IEEE one, without numba's check for a zero divisor that raises
``ZeroDivisionError`` (no kernel divides by zero: every divisor is a positive constant or
guarded), which let LLVM vectorise the loops that divide (``_collide`` measured 4× faster).
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import numpy as np
from numba import njit, types
from numba.experimental import structref

_opts = {"cache": True, "nogil": True, "error_model": "numpy"}

FRAMES = ("absolute", "relative", "ego", "ego_cpa")
"""``sensed_frame`` by its code in the world record's ``frame``."""


def world_dtype(dtype) -> np.dtype:
    """The record of the world's constants for a core whose state has ``dtype``.

    State dtype (the step's arithmetic): ``step`` collector_step, ``L`` area side,
    ``tol`` the border tolerance, ``two_pi``, ``pi``, ``col2`` (2·r_u)², ``fa`` the final
    area's lower corner (L − final_area_size), ``data_reward`` ε, ``step_cost``, ``tiny``
    (1e−30, a divisor's floor), ``big`` ("infinitely far"), ``zero``, ``one`` (masking by
    multiplication), ``start_hd`` the collectors' start heading.
    float64 (eq. 5's penalties, the shaping): ``col_penalty``, ``lost_penalty``,
    ``time_penalty``, ``hit_reward`` (an intruder's reward for a hit: ±P_col or 0),
    ``prox_penalty``, ``prox_margin``, ``cpa_horizon``.
    float32 (observations): ``obs_L``, ``inv_L`` (1/L), ``goal_x``, ``goal_y`` (the final
    area's centre), ``goal_norm`` (collector_step · T), ``sense2`` (r_A²), ``ego_scale``
    (L / r_A), ``cpa_q`` (collector_step / r_A), ``intruder_speed`` (intruder_step /
    collector_step).
    int64: ``horizon`` T, ``n_slots`` (sensing slots filled), ``frame`` (code into
    :data:`FRAMES`), the observation offsets of ``uavswarm.layout`` (``c_position``,
    ``c_time``, ``c_heading``, ``c_goal_distance``, ``c_gn_data``, ``c_gn_id``, ``c_center``
    (−1: no centre), ``c_sensed`` for a collector; ``i_position``, ``i_time``, ``i_heading``,
    ``i_sensed`` for an intruder).
    bool: ``swept`` (the swept collision check), ``intruder_reward`` (intruders are rewarded).

    One dtype object per state dtype, made once (``_world_dtype``) and shared by every core:
    numba's dispatcher types a structured array on its fast path only for a dtype object it
    has typed before, and goes through Python's ``typeof`` on every call for an equal but new
    one, which at B = 1 costs as much as a phase (benchmarks/README.md)."""
    return _world_dtype(np.dtype(dtype))


@functools.cache
def _world_dtype(f: np.dtype) -> np.dtype:
    """``world_dtype`` of the state dtype ``f``, one object per ``f``."""
    state = ("step", "L", "tol", "two_pi", "pi", "col2", "fa", "data_reward", "step_cost",
             "tiny", "big", "zero", "one", "start_hd")
    f64 = ("col_penalty", "lost_penalty", "time_penalty", "hit_reward", "prox_penalty",
           "prox_margin", "cpa_horizon")
    f32 = ("obs_L", "inv_L", "goal_x", "goal_y", "goal_norm", "sense2", "ego_scale", "cpa_q",
           "intruder_speed")
    i64 = ("horizon", "n_slots", "frame", "c_position", "c_time", "c_heading",
           "c_goal_distance", "c_gn_data", "c_gn_id", "c_center", "c_sensed", "i_position",
           "i_time", "i_heading", "i_sensed")
    flags = ("swept", "intruder_reward")
    return np.dtype([(n, f) for n in state] + [(n, np.float64) for n in f64]
                    + [(n, np.float32) for n in f32] + [(n, np.int64) for n in i64]
                    + [(n, np.bool_) for n in flags], align=True)


class Tables(NamedTuple):
    """Lookup tables, made once per core (state dtype unless noted)."""

    turn: np.ndarray  # [n_actions] a collector's turn, radians, by action
    step_dx: np.ndarray  # [H] an intruder's displacement in one slot, metres, by heading action
    step_dy: np.ndarray
    reflected: np.ndarray  # [4H] heading after the border's reflection, at 4·k + 2·fx + fy
    start_x: np.ndarray  # [C] the collectors' start points (y = 0)
    gn_id: np.ndarray  # [id_bits, 2^id_bits + 1] float32 ID bits by GN index + 1 (0: no GN)


class Agents(NamedTuple):
    """Every UAV's state, ``[U, B]`` (collectors ``0…C−1``, then intruders), in place."""

    x: np.ndarray  # metres
    y: np.ndarray
    hd: np.ndarray  # heading, radians in [−π, π)
    vx: np.ndarray  # last slot's displacement ÷ collector_step
    vy: np.ndarray
    present: np.ndarray  # bool: still in the world


class Episodes(NamedTuple):
    """Every collector's episode, ``[C, B]`` (``t`` [B]), in place."""

    t: np.ndarray  # int64 slots used
    ended: np.ndarray  # bool
    success: np.ndarray  # bool: reached the final area
    cause: np.ndarray  # int8 code into uavswarm.core.CAUSES
    partner: np.ndarray  # bool: the collision had another collector among its partners
    data: np.ndarray  # state dtype: data collected this episode
    ret: np.ndarray  # float64: the episode's return
    conn: np.ndarray  # int64: the connected GN, −1 none


class GNs(NamedTuple):
    """Each row's task: its GNs ``[G, B]`` (padding GNs hold 0)."""

    x: np.ndarray  # metres
    y: np.ndarray
    remaining: np.ndarray  # data left, in place
    initial: np.ndarray  # data at the start
    center: np.ndarray  # [2, B] the cluster centre, metres
    conn_start: np.ndarray  # [C, B] int64: the GN a collector connects to at its start point


class Slot(NamedTuple):
    """A step's scratch, ``[C, B]`` (``ihit`` [N, B]): overwritten before it is read."""

    hc: np.ndarray  # the collectors' new headings
    cos: np.ndarray  # their cos and sin (numpy's)
    sin: np.ndarray
    d2g: np.ndarray  # squared distance of a collector's new point to its connected GN, m²
    live: np.ndarray  # bool: flying in this slot (not ended)
    lost: np.ndarray
    ok: np.ndarray  # live, neither collided nor lost
    collided: np.ndarray
    ihit: np.ndarray  # [N, B] intruders a collector hit


class StepOut(NamedTuple):
    """A step's ``[B, ·]`` results, fresh arrays for every step."""

    collected: np.ndarray  # [B, C] float64
    reward: np.ndarray  # [B, C] float64
    terminated: np.ndarray  # [B, C] bool
    intruder_reward: np.ndarray  # [B, N] float64
    active: np.ndarray  # [B, C] bool: flying during this slot
    done: np.ndarray  # [B] bool: every collector of the row has ended


@structref.register
class _StateType(types.StructRef):
    """numba's type of a :class:`State`."""

    def preprocess_fields(self, fields):
        return tuple((name, types.unliteral(t)) for name, t in fields)


class State(structref.StructRefProxy):
    """Everything a core's kernels read and write, as one object: ``world`` (the record of
    :func:`world_dtype`, a one-element array), ``tables`` (:class:`Tables`), ``agents``
    (:class:`Agents`), ``episodes`` (:class:`Episodes`), ``gns`` (:class:`GNs`) and ``slot``
    (:class:`Slot`).  Its arrays are the core's own (the kernels change them in place); a core
    makes one with its first tasks (later tasks only replace ``gns``: :func:`set_gns`) and
    one for a copy of itself.
    Made by a cached compiled function (``_new_state``): numba's own constructor of a
    structref is compiled afresh in every process."""

    def __new__(cls, world, tables, agents, episodes, gns, slot):
        return _new_state(world, tables, agents, episodes, gns, slot)


structref.define_proxy(State, _StateType,
                       ["world", "tables", "agents", "episodes", "gns", "slot"])


@njit(**_opts)
def _new_state(world, tables, agents, episodes, gns, slot):
    """A :class:`State` of these parts."""
    return State(world, tables, agents, episodes, gns, slot)


@njit(**_opts)
def set_gns(state, x, y, remaining, initial, center, conn_start):
    """``state.gns`` = the :class:`GNs` of these arrays (a core's new tasks)."""
    state.gns = GNs(x, y, remaining, initial, center, conn_start)


@njit(**_opts)
def turn(state, actions):
    """Phase 1a (``_turn``) of the collectors' ``actions`` [B, C]: writes ``slot.hc``,
    ``slot.live`` and the collectors' ``agents.hd``."""
    ag, sl = state.agents, state.slot
    _turn(state.world[0], state.tables.turn, ag.hd, state.episodes.ended, actions, sl.hc,
          sl.live)


@njit(**_opts)
def _turn(w, turn_tab, hd, ended, actions, hc, live):
    """Phase 1a, headings: ``live`` [C, B] = not ``ended``; ``hc`` [C, B] and the collectors'
    rows of ``hd`` (``Agents.hd``) = heading + ``turn_tab`` (``Tables.turn``) of action
    ``actions`` [B, C] (× 0 for an ended collector), wrapped back into [−π, π)."""
    C, B = ended.shape
    two_pi, pi, zero = w.two_pi, w.pi, w.zero
    for c in range(C):
        for b in range(B):
            lv = not ended[c, b]
            live[c, b] = lv
            t = turn_tab[actions[b, c]]
            h = hd[c, b] + (t if lv else t * zero)
            up, down = h >= pi, h < -pi
            h = (h - (two_pi if up else zero)) + (two_pi if down else zero)
            hc[c, b] = h
            hd[c, b] = h


@njit(**_opts)
def _fly(step, L, tol, zero, ag, sl, nx, ny):
    """Phases 1a–2b for the collectors: fly one step; lost beyond the tolerance, else within
    it snapped onto the border."""
    C, B = sl.live.shape
    x, y, cs, sn, live, lost = ag.x, ag.y, sl.cos, sl.sin, sl.live, sl.lost
    lo, hi = -tol, L + tol
    for c in range(C):
        for b in range(B):
            px, py = step * cs[c, b], step * sn[c, b]
            if not live[c, b]:
                px, py = px * zero, py * zero
            ax, ay = x[c, b] + px, y[c, b] + py
            out = (ax < lo) | (ax > hi) | (ay < lo) | (ay > hi)
            lost[c, b] = live[c, b] and out
            if live[c, b] and not out:  # within the tolerance: onto the border
                ax = _clip(ax, zero, L)
                ay = _clip(ay, zero, L)
            nx[c, b], ny[c, b] = ax, ay


@njit(**_opts)
def _clip(v, lo, hi):
    """``v`` if inside [lo, hi], else the nearer bound (inside: unchanged, −0 stays −0)."""
    return min(max(v, lo), hi) if (v < lo or v > hi) else v


@njit(**_opts)
def _walk(L, zero, tb, ag, ia, row_live, nx, ny):
    """Phase 1b: every intruder of a live row takes one step along heading action ``ia``
    [B, N], reflected at the border (a done row's intruders stay where they are)."""
    x, y, hd = ag.x, ag.y, ag.hd
    step_dx, step_dy, refl_hd = tb.step_dx, tb.step_dy, tb.reflected
    U, B = x.shape
    C = U - ia.shape[1]
    for u in range(C, U):
        xu, yu, hu, nxu, nyu = x[u], y[u], hd[u], nx[u], ny[u]
        for b in range(B):
            if not row_live[b]:
                nxu[b], nyu[b] = xu[b], yu[b]
                continue
            j = ia[b, u - C]
            rx, ry = xu[b] + step_dx[j], yu[b] + step_dy[j]
            flip = 4 * j + 2 * ((rx < zero) | (rx > L)) + ((ry < zero) | (ry > L))
            nxu[b] = L - abs(L - abs(rx))
            nyu[b] = L - abs(L - abs(ry))
            hu[b] = refl_hd[flip]


@njit(**_opts)
def _closest(px, py, vx, vy, zero, one):
    """Squared closest distance of two straight moves: relative start ``px, py`` and relative
    displacement ``vx, vy``, at the time ``s`` in [0, 1] of closest approach."""
    vv = vx * vx + vy * vy
    pv = -(px * vx + py * vy) / (vv + (one if vv == zero else zero))
    s = min(max(pv, zero), one)
    qx, qy = px + vx * s, py + vy * s
    return qx * qx + qy * qy


@njit(**_opts)
def _pair_d2(xc, yc, nxc, nyc, xu, yu, nxu, nyu, swept, zero, one):
    """Squared distance that decides a collision of two UAVs moving from ``(xc, yc)`` to
    ``(nxc, nyc)`` and from ``(xu, yu)`` to ``(nxu, nyu)``: the closest approach of the two
    moves (``swept``) or the distance of their end points."""
    if swept:
        return _closest(xc - xu, yc - yu, (nxc - xc) - (nxu - xu), (nyc - yc) - (nyu - yu),
                        zero, one)
    qx, qy = nxc - nxu, nyc - nyu
    return qx * qx + qy * qy


@njit(**_opts)
def _collide(r2, zero, one, swept, ag, sl, nx, ny):
    """Phase 3: ``sl.collided`` [C, B] live collectors that came closer than 2·r_u to a
    present UAV; ``sl.ihit`` [N, B] intruders that a collector hit.  One pass over the rows
    per pair (c, u), on 1-D row views (measured 3× faster than indexing the [U, B] arrays by
    two indices).  The deciding squared distance is the closest approach of the two moves
    (``swept``) or that of the end points."""
    x, y, present, live, collided, ihit = ag.x, ag.y, ag.present, sl.live, sl.collided, sl.ihit
    C, B = live.shape
    ihit[:] = False
    collided[:] = False
    for c in range(C):
        xc, yc, nxc, nyc, lc, hc = x[c], y[c], nx[c], ny[c], live[c], collided[c]
        for u in range(x.shape[0]):
            if u == c:
                continue
            xu, yu, nxu, nyu, pu = x[u], y[u], nx[u], ny[u], present[u]
            for b in range(B):
                d2 = _pair_d2(xc[b], yc[b], nxc[b], nyc[b], xu[b], yu[b], nxu[b], nyu[b],
                              swept, zero, one)
                hit = lc[b] and pu[b] and d2 < r2
                hc[b] |= hit
                if u >= C:
                    ihit[u - C, b] |= hit


@njit(**_opts)
def _partner(w, x0, y0, ag, sl, ep):
    """After ``_move``: ``ep.partner`` [C, B] |= collectors whose collision this slot
    (``sl.collided``) had another collector among its partners, by the check ``_collide``
    made (``x0, y0`` [C, B] the collectors' points before the move, ``ag`` after it).  Only
    the rows that collided are looked at (called only with several collectors)."""
    x, y, present, collided, out = ag.x, ag.y, ag.present, sl.collided, ep.partner
    C, B = collided.shape
    r2, zero, one, swept = w.col2, w.zero, w.one, w.swept
    for c in range(C):
        for b in range(B):
            if not collided[c, b]:
                continue
            for u in range(C):
                if u != c and present[u, b] and \
                        _pair_d2(x0[c, b], y0[c, b], x[c, b], y[c, b], x0[u, b], y0[u, b],
                                 x[u, b], y[u, b], swept, zero, one) < r2:
                    out[c, b] = True


@njit(**_opts)
def _commit(step, zero, one, ag, nx, ny, row_live):
    """The new points become the state; velocities are the moves ÷ collector_step, except
    that a done row keeps its last velocities (it is frozen)."""
    x, y, vx, vy = ag.x, ag.y, ag.vx, ag.vy
    U, B = x.shape
    for u in range(U):
        for b in range(B):
            fr = zero if row_live[b] else one
            vx[u, b] = (nx[u, b] - x[u, b]) / step + vx[u, b] * fr
            vy[u, b] = (ny[u, b] - y[u, b]) / step + vy[u, b] * fr
            x[u, b], y[u, b] = nx[u, b], ny[u, b]


@njit(**_opts)
def _rows_live(live):
    """[B]: rows with a live collector."""
    C, B = live.shape
    out = np.zeros(B, np.bool_)
    for c in range(C):
        for b in range(B):
            out[b] |= live[c, b]
    return out


@njit(**_opts)
def _move(w, tb, ag, ep, gn, walk, sl):
    """Phases 1–3 and the commit of the moves: ``ag``'s positions, headings and velocities
    become the new state (intruders along heading actions ``walk`` [B, N]); ``sl.collided``,
    ``lost``, ``ok`` (live, neither) [C, B], ``ihit`` [N, B], and ``d2g`` [C, B] the squared
    distance of each collector's new point to its connected GN (``ep.conn``, for the rate)."""
    C, B = sl.live.shape
    x, y, live = ag.x, ag.y, sl.live
    nx, ny = np.empty_like(x), np.empty_like(y)
    row_live = _rows_live(live)
    _fly(w.step, w.L, w.tol, w.zero, ag, sl, nx, ny)
    _walk(w.L, w.zero, tb, ag, walk, row_live, nx, ny)
    _collide(w.col2, w.zero, w.one, w.swept, ag, sl, nx, ny)
    _commit(w.step, w.zero, w.one, ag, nx, ny, row_live)
    collided, lost, ok, conn, gx, gy, d2g = sl.collided, sl.lost, sl.ok, ep.conn, gn.x, gn.y, \
        sl.d2g
    for c in range(C):
        for b in range(B):
            ok[c, b] = live[c, b] and not (collided[c, b] or lost[c, b])
            g = max(conn[c, b], 0)
            ex, ey = x[c, b] - gx[g, b], y[c, b] - gy[g, b]
            d2g[c, b] = ex * ex + ey * ey


@njit(**_opts)
def _want(rate, ok, conn, zero, one, c, b):
    """The data collector c of row b would take: its rate if it collects from a GN, else 0."""
    return rate[c, b] * (one if ok[c, b] and conn[c, b] >= 0 else zero)


@njit(**_opts)
def _share(zero, one, tiny, rate, ok, conn, rem, got):
    """Phase 4 with several collectors: what each collects, collectors on one GN sharing
    what is left in proportion to their rates."""
    C, B = ok.shape
    G = rem.shape[0]
    demand = np.empty(G, rem.dtype)
    for b in range(B):
        for g in range(G):  # Σ over the collectors on GN g of the data they want
            s = zero
            for c in range(C):
                want = _want(rate, ok, conn, zero, one, c, b)
                on_g = max(conn[c, b], 0) == g and ok[c, b] and conn[c, b] >= 0
                s = s + (want if on_g else want * zero)
            demand[g] = s
        for c in range(C):
            g = max(conn[c, b], 0)
            share = rem[g, b] / max(demand[g], tiny) if demand[g] > rem[g, b] else one
            got[c, b] = _want(rate, ok, conn, zero, one, c, b) * share
        for g in range(G):
            rem[g, b] = zero if demand[g] > rem[g, b] else rem[g, b] - demand[g]


@njit(**_opts)
def _collect(zero, one, tiny, rate, ok, conn, rem, data, got):
    """Phase 4: the data each collector collects from its connected GN, taken from the GN's
    remaining data and added to the episode's total."""
    C, B = ok.shape
    if C == 1:
        for b in range(B):
            g = max(conn[0, b], 0)
            rc = rem[g, b]
            v = min(rate[0, b], rc)
            if not (ok[0, b] and conn[0, b] >= 0):
                v = v * zero
            got[0, b] = v
            rem[g, b] = rc - v
    else:
        _share(zero, one, tiny, rate, ok, conn, rem, got)
    for c in range(C):
        for b in range(B):
            data[c, b] += got[c, b]


@njit(**_opts)
def nearest_gn(px, py, gx, gy, rem, big, b):
    """The GN nearest to (px, py) among row b's GNs with data left (lowest index on a tie);
    −1 when every GN is empty."""
    G = gx.shape[0]
    m, j = big, -1
    for g in range(G):
        ex, ey = px - gx[g, b], py - gy[g, b]
        d2 = ex * ex + ey * ey
        if rem[g, b] <= 0:
            d2 = d2 + big
        if g == 0 or d2 < m:
            m, j = d2, g
    return j if m < big / 2 else -1


@njit(**_opts)
def _reconnect(big, ok, conn, rem, x, y, gx, gy):
    """Collectors ``ok`` whose GN was emptied connect to the nearest GN that still has data,
    effective from the next slot."""
    C, B = ok.shape
    for c in range(C):
        for b in range(B):
            if ok[c, b] and conn[c, b] >= 0 and rem[conn[c, b], b] <= 0:
                conn[c, b] = nearest_gn(x[c, b], y[c, b], gx, gy, rem, big, b)


@njit(**_opts)
def _reward(w, got, data, live, collided, lost, goal, deadline):
    """Eq. (5) in the dtypes of the numpy expression it replaces (the data terms in the
    state's dtype, the penalties and the sum in float64)."""
    r = np.float64(w.data_reward * got - w.step_cost) + w.col_penalty * (1.0 if collided
                                                                          else 0.0)
    r = r + w.lost_penalty * (1.0 if lost else 0.0)
    r = r + w.time_penalty * (1.0 if deadline else 0.0)
    r = r + np.float64(w.data_reward * data * (w.one if goal else w.zero))
    return r * (1.0 if live else 0.0)


@njit(**_opts)
def _end(w, ag, ep, sl, got, out):
    """Phases 5–6: the slot counted, goal and deadline, eq. (5), the endings and causes."""
    live, ok, collided, lost = sl.live, sl.ok, sl.collided, sl.lost
    C, B = live.shape
    t = ep.t
    t += _rows_live(live)
    fa, horizon = w.fa, w.horizon
    r_out, term_out = out.reward, out.terminated
    for c in range(C):
        okc, lc, xc, yc, gc, dc = ok[c], live[c], ag.x[c], ag.y[c], got[c], ep.data[c]
        cc, sc, ec, rc = ep.cause[c], ep.success[c], ep.ended[c], ep.ret[c]
        colc, lstc = collided[c], lost[c]
        for b in range(B):
            col, lst = colc[b], lstc[b]
            goal = okc[b] and xc[b] >= fa and yc[b] >= fa
            deadline = okc[b] and not goal and t[b] >= horizon
            r = _reward(w, gc[b], dc[b], lc[b], col, lst, goal, deadline)
            rc[b] += r
            r_out[b, c] = r
            term = lc[b] and (col or lst or goal or deadline)
            cc[b] += 2 * col + 3 * (lst and not col) + 1 * goal + 4 * deadline
            sc[b] |= goal
            ec[b] |= term
            term_out[b, c] = term


@njit(**_opts)
def _settle(w, ag, ep, gn, rate, sl, so):
    """Phases 4–6 and the end of the slot: collect at ``rate`` [C, B], reconnect, goal,
    deadline, reward, endings, intruder rewards; then the done rows' intruders leave.
    Changes ``ep``, ``gn.remaining`` and ``ag.present``; writes every field of ``so`` (a
    :class:`StepOut`; ``active`` = ``sl.live``); returns the number of done rows."""
    C, B = sl.live.shape
    N = sl.ihit.shape[0]
    got = np.empty((C, B), ep.data.dtype)
    _collect(w.zero, w.one, w.tiny, rate, sl.ok, ep.conn, gn.remaining, ep.data, got)
    _reconnect(w.big, sl.ok, ep.conn, gn.remaining, ag.x, ag.y, gn.x, gn.y)
    _end(w, ag, ep, sl, got, so)
    got_out, active_out, done_out, ir_out = so.collected, so.active, so.done, \
        so.intruder_reward
    done_out[:] = True
    for c in range(C):
        gc, lc, pc, ec = got[c], sl.live[c], ag.present[c], ep.ended[c]
        for b in range(B):
            got_out[b, c] = gc[b]
            active_out[b, c] = lc[b]
            pc[b] = not ec[b]
            done_out[b] &= ec[b]
    hit_reward, rewarded = w.hit_reward, w.intruder_reward
    for n in range(N):
        hn, pn = sl.ihit[n], ag.present[C + n]
        for b in range(B):
            hit = 1.0 if hn[b] else 0.0
            ir_out[b, n] = hit_reward * hit if rewarded else 0.0
            pn[b] = not done_out[b]
    return done_out.sum()


@njit(**_opts)
def move(state, walk):
    """Phases 1–3 after ``turn`` (``slot.cos``, ``slot.sin`` hold the new headings'):
    ``_move`` (intruders along heading actions ``walk`` [B, N]), then ``_partner`` (several
    collectors).  Changes ``agents`` (the moves committed) and ``episodes.partner``; writes
    ``slot``'s ``collided``, ``lost``, ``ok``, ``ihit`` and ``d2g`` (for eq. (4))."""
    w, tb, ag, ep, gn, sl = state.world[0], state.tables, state.agents, state.episodes, \
        state.gns, state.slot
    C = sl.live.shape[0]
    # the collectors' points before the move, for ``_partner``
    x0 = ag.x[:C].copy() if C > 1 else np.empty((0, 0), ag.x.dtype)
    y0 = ag.y[:C].copy() if C > 1 else np.empty((0, 0), ag.y.dtype)
    _move(w, tb, ag, ep, gn, walk, sl)
    if C > 1 and sl.collided.any():
        _partner(w, x0, y0, ag, sl, ep)


@njit(**_opts)
def settle(state, rate, out):
    """Phases 4–6 at eq. (4)'s ``rate`` [C, B] (numpy's, ``uavswarm.channel.rate_at`` of
    ``slot.d2g``): ``_settle``, then the proximity shaping when the world has one.  Changes
    ``agents.present``, ``episodes`` and ``gns.remaining``; writes every field of ``out`` (a
    :class:`StepOut`, as a plain tuple); returns the number of done rows."""
    w, ag, ep, gn, sl, so = state.world[0], state.agents, state.episodes, state.gns, \
        state.slot, StepOut(*out)
    n = _settle(w, ag, ep, gn, rate, sl, so)
    if w.prox_penalty > 0:  # a training shaping (docs/model.md §3)
        _proximity(w, ag, ep, so)
    return n


@njit(**_opts)
def _restart(w, tb, gn, done, ip, ihd, ag, ep):
    """Autoreset: the rows ``done`` [B] start a new episode of their task, the i-th of them
    with intruders at ``ip[i]`` [n, N, 2] metres (float64, rounded to the state's dtype) and
    headings ``ihd`` [n, N]; collectors at their start points (``tb.start_x``, y = 0,
    ``start_hd``) connected to ``gn.conn_start``; every counter of ``ep`` zeroed (the
    collision partners too), each GN full."""
    start_x, start_hd = tb.start_x, w.start_hd
    C = ep.conn.shape[0]
    rows = np.flatnonzero(done)  # array row by array row over the done rows (1-D views):
    for u in range(ag.x.shape[0]):  # measured 2.3x faster than all arrays per done row
        xu, yu, hu, vxu, vyu, pu = ag.x[u], ag.y[u], ag.hd[u], ag.vx[u], ag.vy[u], \
            ag.present[u]
        for i, b in enumerate(rows):
            if u < C:
                xu[b], yu[b], hu[b] = start_x[u], 0, start_hd
            else:
                xu[b], yu[b], hu[b] = ip[i, u - C, 0], ip[i, u - C, 1], ihd[i, u - C]
            vxu[b], vyu[b], pu[b] = 0, 0, True
    for c in range(C):
        dc, rc, cc, ec, sc, nc, n0, pc = ep.data[c], ep.ret[c], ep.cause[c], ep.ended[c], \
            ep.success[c], ep.conn[c], gn.conn_start[c], ep.partner[c]
        for b in rows:
            dc[b], rc[b], cc[b], ec[b], sc[b], nc[b], pc[b] = 0, 0, 0, False, False, n0[b], False
    for g in range(gn.remaining.shape[0]):
        rg, ig = gn.remaining[g], gn.initial[g]
        for b in rows:
            rg[b] = ig[b]
    t = ep.t
    for b in rows:
        t[b] = 0


@njit(**_opts)
def _sensing_rows(x, y, present, r2, u, d2, near, rows):
    """The rows in which UAV ``u`` senses some other UAV, written to the start of ``rows``
    [B] (returns how many); ``d2`` [U, B] the squared distances at which it senses each UAV,
    ∞ when it does not (itself, absent, out of range); ``near`` [B] scratch.  One vectorised
    pass over the rows per other UAV, so that ``_sense`` picks the nearest only in these rows
    (with the paper's 10 m range in an 80 m area, about one in eight)."""
    U, B = x.shape
    near[:] = False
    d2[u] = np.inf
    for j in range(U):
        if j == u:
            continue
        lo, hi = min(u, j), max(u, j)
        xl, yl, xh, yh, pj, dj = x[lo], y[lo], x[hi], y[hi], present[j], d2[j]
        for b in range(B):
            ex = np.float32(xl[b]) - np.float32(xh[b])
            ey = np.float32(yl[b]) - np.float32(yh[b])
            e2 = ex * ex + ey * ey
            sensed = pj[b] & (not e2 > r2)
            dj[b] = e2 if sensed else np.inf
            near[b] |= sensed
    n = 0
    for b in range(B):
        rows[n] = b
        n += near[b]
    return n


@njit(**_opts)
def _sense(w, ag, out, first, start):
    """Sensing for UAVs ``first…first+len(out[0])-1``, written from column ``start`` of
    ``out`` [B, n, D]: per UAV the nearest other UAVs present within sensing range, nearest
    first (lowest index on a tie), as (1, x/L, y/L, v_x, v_y); empty slots stay zero (as
    ``_own_fields`` wrote them).  The nearest are picked only in the rows in which the UAV
    senses someone (``_sensing_rows``)."""
    x, y, vx, vy = ag.x, ag.y, ag.vx, ag.vy
    U, B = x.shape
    inv_l, r2, n_slots = w.inv_L, w.sense2, w.n_slots
    d2 = np.empty((U, B), np.float32)
    near, rows = np.empty(B, np.bool_), np.empty(B, np.int64)
    for i in range(out.shape[1] if n_slots > 0 else 0):
        for b in rows[:_sensing_rows(x, y, ag.present, r2, first + i, d2, near, rows)]:
            for s in range(n_slots):
                best, m = -1, np.float32(np.inf)
                for j in range(U):  # the first of the nearest (∞: not sensed)
                    d = d2[j, b]
                    best = j if d < m else best
                    m = d if d < m else m
                if best < 0:
                    break
                d2[best, b] = np.inf
                o = start + 5 * s
                out[b, i, o] = 1
                out[b, i, o + 1] = np.float32(x[best, b]) * inv_l
                out[b, i, o + 2] = np.float32(y[best, b]) * inv_l
                out[b, i, o + 3] = np.float32(vx[best, b])
                out[b, i, o + 4] = np.float32(vy[best, b])


@njit(**_opts)
def _own_fields(w, ag, tn, pos, time, heading, out, first, sx, sy, sh):
    """The fields every agent has, for UAVs ``first…``: position, time ``tn`` [B] (t/T) and
    heading at the offsets ``pos``, ``time``, ``heading``, every other entry of ``out``
    [B, n, D] zeroed first.  The zeros go in as one contiguous fill (measured 1.8× faster
    than zeroing the sensed slots of each agent), the divisions over contiguous rows into
    ``sx, sy, sh`` [B] (vectorised), then the values are written."""
    B, n, D = out.shape
    L, pi = w.obs_L, w.pi
    out.reshape(-1)[:] = 0
    for i in range(n):
        xu, yu, hu = ag.x[first + i], ag.y[first + i], ag.hd[first + i]
        for b in range(B):
            sx[b] = np.float32(xu[b]) / L
            sy[b] = np.float32(yu[b]) / L
            sh[b] = np.float32(hu[b] / pi)
        for b in range(B):
            out[b, i, pos] = sx[b]
            out[b, i, pos + 1] = sy[b]
            out[b, i, time] = tn[b]
            out[b, i, heading] = sh[b]


@njit(**_opts)
def _collector_fields(w, tb, ag, ep, gn, co):
    """A collector's fields beyond ``_own_fields``: goal distance, GN data, GN id, and the
    cluster centre when ``w.c_center >= 0``."""
    B, C, D = co.shape
    gx, gy, norm, L, zero, tiny = w.goal_x, w.goal_y, w.goal_norm, w.obs_L, w.zero, w.tiny
    o_goal, o_data, o_id, o_center = w.c_goal_distance, w.c_gn_data, w.c_gn_id, w.c_center
    rem, ginit, center, id_tab = gn.remaining, gn.initial, gn.center, tb.gn_id
    for c in range(C):
        xc, yc, nc = ag.x[c], ag.y[c], ep.conn[c]
        for b in range(B):
            ex, ey = np.float32(xc[b]) - gx, np.float32(yc[b]) - gy
            co[b, c, o_goal] = np.sqrt(ex * ex + ey * ey) / norm
            g = max(nc[b], 0)
            has = rem[g, b] if nc[b] >= 0 else rem[g, b] * zero
            co[b, c, o_data] = np.float32(has / max(ginit[g, b], tiny))
            for i in range(id_tab.shape[0]):
                co[b, c, o_id + i] = id_tab[i, nc[b] + 1]
            if o_center >= 0:
                co[b, c, o_center] = np.float32(center[0, b] / L)
                co[b, c, o_center + 1] = np.float32(center[1, b] / L)


@njit(**_opts)
def finish(state, done, ip, ihd, co, io):
    """The end of a step (or a reset): when ``ip`` [n, N, 2] has rows, the n rows ``done``
    [B] start anew (``_restart``, intruders at ``ip`` with headings ``ihd``); then every
    agent's observation into ``co`` and ``io`` (``_observe``)."""
    w, tb, ag, ep, gn = state.world[0], state.tables, state.agents, state.episodes, state.gns
    if ip.shape[0] > 0:
        _restart(w, tb, gn, done, ip, ihd, ag, ep)
    _observe(w, tb, ag, ep, gn, co, io)


@njit(**_opts)
def _observe(w, tb, ag, ep, gn, co, io):
    """Every agent's observation: ``co`` [B, C, D_c] and ``io`` [B, N, D_i] float32, field by
    field at the world's offsets of ``uavswarm.layout`` (``c_*`` for a collector, ``i_*`` for
    an intruder); sensing slots past ``n_slots`` are zeros; the sensed slots in the world's
    ``frame`` (:data:`FRAMES`).  An ``io`` of shape [B, 0, D_i] skips the intruders'
    observations (nobody reads them)."""
    B, C = co.shape[0], co.shape[1]
    tn, s1, s2, s3 = np.empty((4, B), np.float32)  # t/T, and _own_fields' scratch
    horizon = w.horizon
    for b in range(B):
        tn[b] = np.float32(ep.t[b] / horizon)
    _own_fields(w, ag, tn, w.c_position, w.c_time, w.c_heading, co, 0, s1, s2, s3)
    _collector_fields(w, tb, ag, ep, gn, co)
    _sense(w, ag, co, 0, w.c_sensed)
    _own_fields(w, ag, tn, w.i_position, w.i_time, w.i_heading, io, C, s1, s2, s3)
    _sense(w, ag, io, C, w.i_sensed)
    frame = w.frame
    if frame == 1:  # sensed positions relative to the observer (docs/model.md §4)
        _relative_sensed(w, ag, w.c_sensed, co, 0)
        _relative_sensed(w, ag, w.i_sensed, io, C)
    elif frame == 2:  # offsets ÷ r_A in the observer's heading frame (§4)
        _ego_sensed(w, ag, w.c_sensed, co, 0)
        _ego_sensed(w, ag, w.i_sensed, io, C)
    elif frame == 3:  # heading frame + closest approach under straight flight (§4)
        _cpa_sensed(w, ag, np.float32(1.0), w.c_sensed, co, 0)
        _cpa_sensed(w, ag, w.intruder_speed, w.i_sensed, io, C)


@njit(**_opts)
def _relative_sensed(w, ag, start, out, first):
    """``sensed_frame = "relative"``: in ``out`` [B, n, D] (UAVs ``first…``, sensing slots
    from column ``start``) each present slot's x/L, y/L becomes x/L − x_own/L, y/L − y_own/L
    (both products with the same float32 1/L, so a UAV at the observer's point reads exactly
    0); empty slots stay zero, velocities are unchanged."""
    B, n, D = out.shape
    inv_l, n_slots = w.inv_L, w.n_slots
    x, y = ag.x, ag.y
    for b in range(B):
        for i in range(n):
            ox = np.float32(x[first + i, b]) * inv_l
            oy = np.float32(y[first + i, b]) * inv_l
            for s in range(n_slots):
                o = start + 5 * s
                if out[b, i, o] != 0:
                    out[b, i, o + 1] -= ox
                    out[b, i, o + 2] -= oy


@njit(**_opts)
def _ego_sensed(w, ag, start, out, first):
    """``sensed_frame = "ego"``: in ``out`` [B, n, D] (UAVs ``first…``, sensing slots from
    column ``start``) each present slot's (x/L, y/L, v_x, v_y) becomes the offset
    Δ = sensed − own position and the sensed UAV's velocity in the observer's heading frame:
    (forward, lateral) = (Δx·cos Φ + Δy·sin Φ, −Δx·sin Φ + Δy·cos Φ), lateral > 0 to the
    observer's left; the offset is divided by the sensing range r_A (``ego_scale`` = L / r_A,
    float32, on the slot's Δ/L, so |Δ| ≤ r_A reads as [−1, 1]), the velocity keeps its unit
    (a collector step per slot).  Empty slots stay zero."""
    B, n, D = out.shape
    inv_l, scale, n_slots = w.inv_L, w.ego_scale, w.n_slots
    for i in range(n):
        xu, yu, hu = ag.x[first + i], ag.y[first + i], ag.hd[first + i]
        for b in range(B):
            ox = np.float32(xu[b]) * inv_l
            oy = np.float32(yu[b]) * inv_l
            cs = np.float32(np.cos(np.float64(hu[b])))
            sn = np.float32(np.sin(np.float64(hu[b])))
            for s in range(n_slots):
                o = start + 5 * s
                if out[b, i, o] == 0:
                    continue
                dx = (out[b, i, o + 1] - ox) * scale
                dy = (out[b, i, o + 2] - oy) * scale
                vx, vy = out[b, i, o + 3], out[b, i, o + 4]
                out[b, i, o + 1] = dx * cs + dy * sn
                out[b, i, o + 2] = dy * cs - dx * sn
                out[b, i, o + 3] = vx * cs + vy * sn
                out[b, i, o + 4] = vy * cs - vx * sn


@njit(**_opts)
def _cpa_sensed(w, ag, speed, start, out, first):
    """``sensed_frame = "ego_cpa"``: in ``out`` [B, n, D] (UAVs ``first…``, sensing slots
    from column ``start``) each present slot's (x/L, y/L, v_x, v_y) becomes
    (Δf/r_A, Δl/r_A, t*/H, μ/r_A): ``_ego_sensed`` turns it into the heading-frame
    offset p = (Δf, Δl)/r_A and velocity (v_f, v_l), then the closest approach if both fly
    straight on replaces the velocity.  The relative velocity, in r_A per slot, is
    w = q·(v_f − ``speed``, v_l) (``cpa_q`` = collector_step / r_A, float32; the observer's
    own straight move is ``speed`` collector steps a slot along its heading, the sensed UAV's
    velocity is its last move); t* = −p·w / |w|² slots, clipped to [0, H] (H the world's
    ``cpa_horizon``; t* = 0 when |w|² ≤ 1e-12), and μ = ±|p + w·t*|, + when
    p × w = p_f·w_l − p_l·w_f ≥ 0 (the sensed UAV's bearing turns counter-clockwise: a UAV
    ahead coming head-on passes on the left), − otherwise.  |μ| ≤ |p| ≤ 1.  Empty slots stay
    zero (docs/model.md §4)."""
    _ego_sensed(w, ag, start, out, first)
    B, n, D = out.shape
    q, horizon, n_slots = w.cpa_q, w.cpa_horizon, w.n_slots
    for b in range(B):
        for i in range(n):
            for s in range(n_slots):
                o = start + 5 * s
                if out[b, i, o] == 0:
                    continue
                pf, pl = out[b, i, o + 1], out[b, i, o + 2]
                wf = (out[b, i, o + 3] - speed) * q
                wl = out[b, i, o + 4] * q
                w2 = wf * wf + wl * wl
                t = min(max(-(pf * wf + pl * wl) / w2, 0.0), horizon) if w2 > 1e-12 else 0.0
                mf, ml = pf + wf * t, pl + wl * t
                miss = np.sqrt(mf * mf + ml * ml)
                out[b, i, o + 3] = np.float32(t / horizon)
                out[b, i, o + 4] = miss if pf * wl - pl * wf >= 0 else -miss


@njit(**_opts)
def _proximity(w, ag, ep, so):
    """``proximity_penalty > 0`` (a training shaping, docs/model.md §3), after ``_settle``:
    every collector c that flew this slot and did not end in it (``so.active`` and not
    ``so.terminated``, [B, C]) loses ``prox_penalty·(1 − d/prox_margin)`` from its reward
    ``so.reward`` [B, C] and its episode return ``ep.ret`` [C, B] when d, its distance at the
    slot's end to the nearest other UAV present (float64 metres), is below the margin."""
    x, y, present, active, term, r, ret = ag.x, ag.y, ag.present, so.active, so.terminated, \
        so.reward, ep.ret
    penalty, margin = w.prox_penalty, w.prox_margin
    B, C = r.shape
    U = x.shape[0]
    for c in range(C):
        for b in range(B):
            if not active[b, c] or term[b, c]:
                continue
            d2 = margin * margin
            for j in range(U):
                if j != c and present[j, b]:
                    ex = np.float64(x[j, b]) - np.float64(x[c, b])
                    ey = np.float64(y[j, b]) - np.float64(y[c, b])
                    d2 = min(d2, ex * ex + ey * ey)
            p = penalty * (1.0 - np.sqrt(d2) / margin)
            r[b, c] -= p
            ret[c, b] -= p


@njit(**_opts)
def connect(world, px, py, gx, gy, rem, out):
    """``out`` [C, n]: ``nearest_gn`` of every collector at ``px, py`` [C, n] among the GNs
    ``gx, gy, rem`` [G, n] (resets)."""
    big = world[0].big
    C, n = px.shape
    for c in range(C):
        for b in range(n):
            out[c, b] = nearest_gn(px[c, b], py[c, b], gx, gy, rem, big, b)
