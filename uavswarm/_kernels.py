"""The core's compiled phases (numba): one pass over the batch per phase, no temporaries.

``Core.step`` is four calls here (five with an autoreset: ``restart``) with three numpy calls
between them: the transcendental
functions (``cos``, ``sin`` of the new headings, and eqs. (3)–(4) through
``uavswarm.channel.rate_at``) stay numpy's, on contiguous ``[C, B]`` arrays, because numba's
``sinf``/``powf``/``log2f`` round differently from numpy's SIMD loops in the last bit; every
other operation is IEEE ``+ − × ÷ √ min max`` in a fixed order and dtype, so trajectories,
observations and rewards are the recorded ones bit for bit (tests/test_core_equivalence.py
replays recorded golden trajectories).

State arrays are the core's batch-last ``[U, B]``, ``[C, B]``, ``[G, B]`` arrays, changed in
place; ``k`` holds the world's constants in the state's dtype (indices ``K_*``), ``k64`` the
float64 ones of the reward.  Each kernel calls one function per phase, which loops over the
rows (every row is independent); the phases are documented in ``uavswarm.core``.  Phase
functions are called once per phase, not once per row: a compiled call that takes arrays costs
~80 ns (reference counts), as much as a row's whole phase (one loop over the rows calling every
phase per row, inlined or not, made the step 3× slower at B = 400 and 8192).
Inside a phase, the loops run over the rows innermost on 1-D row views (``xc = x[c]``, then
``xc[b]``): measured 2–3× faster than indexing the 2-D arrays as ``x[c, b]`` (collisions,
restart).  The kernels are single-threaded: on the project's 2-core machine, which always has
other work (torch, other jobs) on the second core, a numba ``prange`` loop over 32,768 rows
measured 1.7× slower on 2 threads than on 1 (and 14× slower for a light loop: the threads'
start and join), so a threaded step was not pursued.  ``error_model="numpy"``: a float
division is the IEEE one, without numba's check for a zero divisor that raises
``ZeroDivisionError`` (no kernel divides by zero: every divisor is a positive constant or
guarded), which let LLVM vectorise the loops that divide (``_collide`` measured 4× faster).
"""

from __future__ import annotations

import numpy as np
from numba import njit

# indices into the state-dtype constants ``k`` (see Core.__init__)
K_STEP, K_L, K_TOL, K_2PI, K_PI, K_COL2, K_FA, K_DR, K_SC, K_TINY, K_BIG, K_ZERO, K_ONE = range(13)
# indices into the float64 constants ``k64``
K64_CP, K64_LP, K64_TP, K64_IR = range(4)
# indices into the float32 observation constants ``ko``
KO_L, KO_INV_L, KO_FX, KO_FY, KO_GD, KO_R2 = range(6)

_opts = {"cache": True, "nogil": True, "error_model": "numpy"}


@njit(**_opts)
def turn(hd, ended, a, turn_tab, k, hc, live):
    """Phase 1a, headings: ``live`` [C, B] = not ended; ``hc`` [C, B] = heading + turn of
    action ``a`` [B, C] (× 0 for an ended collector), wrapped back into [−π, π)."""
    C, B = ended.shape
    two_pi, pi, zero = k[K_2PI], k[K_PI], k[K_ZERO]
    for c in range(C):
        for b in range(B):
            lv = not ended[c, b]
            live[c, b] = lv
            t = turn_tab[a[b, c]]
            h = hd[c, b] + (t if lv else t * zero)
            up, down = h >= pi, h < -pi
            h = (h - (two_pi if up else zero)) + (two_pi if down else zero)
            hc[c, b] = h
            hd[c, b] = h


@njit(**_opts)
def _fly(x, y, cs, sn, live, k, nx, ny, lost):
    """Phases 1a–2b for the collectors: fly one step; lost beyond the tolerance, else within
    it snapped onto the border."""
    C, B = live.shape
    step, L, tol, zero = k[K_STEP], k[K_L], k[K_TOL], k[K_ZERO]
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
def _walk(x, y, hd, ia, k, step_dx, step_dy, refl_hd, row_live, nx, ny):
    """Phase 1b: every intruder of a live row takes one step along heading action ``ia``
    [B, N], reflected at the border (a done row's intruders stay where they are)."""
    U, B = x.shape
    C = U - ia.shape[1]
    L, zero = k[K_L], k[K_ZERO]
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
def _collide(x, y, nx, ny, present, live, k, swept, collided, ihit):
    """Phase 3: ``collided`` [C, B] live collectors that came closer than 2·r_u to a present
    UAV; ``ihit`` [N, B] intruders that a collector hit.  One pass over the rows per pair
    (c, u), on 1-D row views (measured 3× faster than indexing the [U, B] arrays by two
    indices).  The deciding squared distance is the closest approach of the two moves
    (``swept``) or that of the end points."""
    C, B = live.shape
    r2, zero, one = k[K_COL2], k[K_ZERO], k[K_ONE]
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
def collector_partner(x0, y0, x, y, present, collided, k, swept, out):
    """After ``move``: ``out`` [C, B] |= collectors whose collision this slot (``collided``)
    had another collector among its partners, by the check ``_collide`` made (``x0, y0`` [C, B]
    the collectors' points before the move, ``x, y`` [U, B] after it).  Only the rows that
    collided are looked at; the core calls it only with several collectors."""
    C, B = collided.shape
    r2, zero, one = k[K_COL2], k[K_ZERO], k[K_ONE]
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
def _commit(x, y, vx, vy, nx, ny, row_live, k):
    """The new points become the state; velocities are the moves ÷ collector_step, except
    that a done row keeps its last velocities (it is frozen)."""
    U, B = x.shape
    step, zero, one = k[K_STEP], k[K_ZERO], k[K_ONE]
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
def move(x, y, hd, vx, vy, present, live, cs, sn, ia, k, step_dx, step_dy, refl_hd, swept,
         conn, gx, gy, collided, lost, ok, ihit, d2g):
    """Phases 1–3 and the commit of the moves: positions, headings and velocities become the
    new state; ``collided``, ``lost``, ``ok`` (live, neither) [C, B], ``ihit`` [N, B], and
    ``d2g`` [C, B] the squared distance of each collector's new point to its connected GN (for
    the rate)."""
    C, B = live.shape
    nx, ny = np.empty_like(x), np.empty_like(y)
    row_live = _rows_live(live)
    _fly(x, y, cs, sn, live, k, nx, ny, lost)
    _walk(x, y, hd, ia, k, step_dx, step_dy, refl_hd, row_live, nx, ny)
    _collide(x, y, nx, ny, present, live, k, swept, collided, ihit)
    _commit(x, y, vx, vy, nx, ny, row_live, k)
    for c in range(C):
        for b in range(B):
            ok[c, b] = live[c, b] and not (collided[c, b] or lost[c, b])
            g = max(conn[c, b], 0)
            ex, ey = x[c, b] - gx[g, b], y[c, b] - gy[g, b]
            d2g[c, b] = ex * ex + ey * ey


@njit(**_opts)
def _want(rate, ok, conn, k, c, b):
    """The data collector c of row b would take: its rate if it collects from a GN, else 0."""
    return rate[c, b] * (k[K_ONE] if ok[c, b] and conn[c, b] >= 0 else k[K_ZERO])


@njit(**_opts)
def _share(rate, ok, conn, rem, k, got):
    """Phase 4 with several collectors: what each collects, collectors on one GN sharing
    what is left in proportion to their rates."""
    C, B = ok.shape
    G = rem.shape[0]
    zero, one, tiny = k[K_ZERO], k[K_ONE], k[K_TINY]
    demand = np.empty(G, rem.dtype)
    for b in range(B):
        for g in range(G):  # Σ over the collectors on GN g of the data they want
            s = zero
            for c in range(C):
                want = _want(rate, ok, conn, k, c, b)
                on_g = max(conn[c, b], 0) == g and ok[c, b] and conn[c, b] >= 0
                s = s + (want if on_g else want * zero)
            demand[g] = s
        for c in range(C):
            g = max(conn[c, b], 0)
            share = rem[g, b] / max(demand[g], tiny) if demand[g] > rem[g, b] else one
            got[c, b] = _want(rate, ok, conn, k, c, b) * share
        for g in range(G):
            rem[g, b] = zero if demand[g] > rem[g, b] else rem[g, b] - demand[g]


@njit(**_opts)
def _collect(rate, ok, conn, rem, data, k, got):
    """Phase 4: the data each collector collects from its connected GN, taken from the GN's
    remaining data and added to the episode's total."""
    C, B = ok.shape
    if C == 1:
        for b in range(B):
            g = max(conn[0, b], 0)
            rc = rem[g, b]
            v = min(rate[0, b], rc)
            if not (ok[0, b] and conn[0, b] >= 0):
                v = v * k[K_ZERO]
            got[0, b] = v
            rem[g, b] = rc - v
    else:
        _share(rate, ok, conn, rem, k, got)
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
def _reconnect(ok, conn, rem, x, y, gx, gy, k):
    """Collectors ``ok`` whose GN was emptied connect to the nearest GN that still has data,
    effective from the next slot."""
    C, B = ok.shape
    for c in range(C):
        for b in range(B):
            if ok[c, b] and conn[c, b] >= 0 and rem[conn[c, b], b] <= 0:
                conn[c, b] = nearest_gn(x[c, b], y[c, b], gx, gy, rem, k[K_BIG], b)


@njit(**_opts)
def _reward(got, data, live, collided, lost, goal, deadline, k, k64):
    """Eq. (5) in the dtypes of the numpy expression it replaces (the data terms in the
    state's dtype, the penalties and the sum in float64)."""
    zero, one = k[K_ZERO], k[K_ONE]
    r = np.float64(k[K_DR] * got - k[K_SC]) + k64[K64_CP] * (1.0 if collided else 0.0)
    r = r + k64[K64_LP] * (1.0 if lost else 0.0)
    r = r + k64[K64_TP] * (1.0 if deadline else 0.0)
    r = r + np.float64(k[K_DR] * data * (one if goal else zero))
    return r * (1.0 if live else 0.0)


@njit(**_opts)
def _end(got, data, live, ok, collided, lost, x, y, t, ret, ended, success, cause, k, k64,
         horizon, r_out, term_out):
    """Phases 5–6: the slot counted, goal and deadline, eq. (5), the endings and causes."""
    C, B = live.shape
    t += _rows_live(live)
    fa = k[K_FA]
    for c in range(C):
        okc, lc, xc, yc, gc, dc = ok[c], live[c], x[c], y[c], got[c], data[c]
        cc, sc, ec, rc, colc, lstc = cause[c], success[c], ended[c], ret[c], collided[c], lost[c]
        for b in range(B):
            col, lst = colc[b], lstc[b]
            goal = okc[b] and xc[b] >= fa and yc[b] >= fa
            deadline = okc[b] and not goal and t[b] >= horizon
            r = _reward(gc[b], dc[b], lc[b], col, lst, goal, deadline, k, k64)
            rc[b] += r
            r_out[b, c] = r
            term = lc[b] and (col or lst or goal or deadline)
            cc[b] += 2 * col + 3 * (lst and not col) + 1 * goal + 4 * deadline
            sc[b] |= goal
            ec[b] |= term
            term_out[b, c] = term


@njit(**_opts)
def settle(rate, ok, live, collided, lost, ihit, conn, rem, gx, gy, data, ret, t, x, y, ended,
           success, cause, present, k, k64, horizon, intruder_reward, got_out, r_out, term_out,
           ir_out, active_out, done_out):
    """Phases 4–6 and the end of the slot: collect, reconnect, goal, deadline, reward,
    endings, intruder rewards; then the done rows' intruders leave.  Writes the step's
    ``[B, ·]`` results (``got_out``, ``r_out`` float64, ``term_out``, ``ir_out``,
    ``active_out`` = ``live``, ``done_out``); returns the number of done rows."""
    C, B = live.shape
    N = ihit.shape[0]
    got = np.empty((C, B), data.dtype)
    _collect(rate, ok, conn, rem, data, k, got)
    _reconnect(ok, conn, rem, x, y, gx, gy, k)
    _end(got, data, live, ok, collided, lost, x, y, t, ret, ended, success, cause, k, k64,
         horizon, r_out, term_out)
    done_out[:] = True
    for c in range(C):
        gc, lc, pc, ec = got[c], live[c], present[c], ended[c]
        for b in range(B):
            got_out[b, c] = gc[b]
            active_out[b, c] = lc[b]
            pc[b] = not ec[b]
            done_out[b] &= ec[b]
    for n in range(N):
        hn, pn = ihit[n], present[C + n]
        for b in range(B):
            hit = 1.0 if hn[b] else 0.0
            ir_out[b, n] = k64[K64_IR] * hit if intruder_reward else 0.0
            pn[b] = not done_out[b]
    return done_out.sum()


@njit(**_opts)
def restart(done, ipx, ipy, ihd, start_x, start_hd, conn_start, x, y, hd, vx, vy, data, ret,
            cause, t, present, ended, success, rem, ginit, conn):
    """Autoreset: the rows ``done`` [B] start a new episode of their task, the i-th of them
    with intruders at ``ipx[i], ipy[i]`` [n, N] metres (float64, rounded to the state's dtype)
    and headings ``ihd`` [n, N]; collectors at their start points (``start_x`` [C], y = 0,
    ``start_hd``) connected to ``conn_start`` [C, B]; every counter zeroed, each GN full."""
    C = conn.shape[0]
    rows = np.flatnonzero(done)  # array row by array row over the done rows (1-D views):
    for u in range(x.shape[0]):  # measured 2.3x faster than all arrays per done row
        xu, yu, hu, vxu, vyu, pu = x[u], y[u], hd[u], vx[u], vy[u], present[u]
        for i, b in enumerate(rows):
            if u < C:
                xu[b], yu[b], hu[b] = start_x[u], 0, start_hd
            else:
                xu[b], yu[b], hu[b] = ipx[i, u - C], ipy[i, u - C], ihd[i, u - C]
            vxu[b], vyu[b], pu[b] = 0, 0, True
    for c in range(C):
        dc, rc, cc, ec, sc, nc, n0 = data[c], ret[c], cause[c], ended[c], success[c], conn[c], \
            conn_start[c]
        for b in rows:
            dc[b], rc[b], cc[b], ec[b], sc[b], nc[b] = 0, 0, 0, False, False, n0[b]
    for g in range(rem.shape[0]):
        rg, ig = rem[g], ginit[g]
        for b in rows:
            rg[b] = ig[b]
    for b in rows:
        t[b] = 0


@njit(**_opts)
def _sensing_rows(x, y, present, ko, u, d2, near, rows):
    """The rows in which UAV ``u`` senses some other UAV, written to the start of ``rows``
    [B] (returns how many); ``d2`` [U, B] the squared distances at which it senses each UAV,
    ∞ when it does not (itself, absent, out of range); ``near`` [B] scratch.  One vectorised
    pass over the rows per other UAV, so that ``_sense`` picks the nearest only in these rows
    (with the paper's 10 m range in an 80 m area, about one in eight)."""
    U, B = x.shape
    r2 = ko[KO_R2]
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
def _sense(x, y, vx, vy, present, ko, n_slots, out, first, start):
    """Sensing for UAVs ``first…first+len(out[0])-1``, written from column ``start`` of
    ``out`` [B, n, D]: per UAV the nearest other UAVs present within sensing range, nearest
    first (lowest index on a tie), as (1, x/L, y/L, v_x, v_y); empty slots stay zero (as
    ``_own_fields`` wrote them).  The nearest are picked only in the rows in which the UAV
    senses someone (``_sensing_rows``)."""
    U, B = x.shape
    inv_l = ko[KO_INV_L]
    d2 = np.empty((U, B), np.float32)
    near, rows = np.empty(B, np.bool_), np.empty(B, np.int64)
    for i in range(out.shape[1] if n_slots > 0 else 0):
        for b in rows[:_sensing_rows(x, y, present, ko, first + i, d2, near, rows)]:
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
def _own_fields(x, y, hd, tn, k, ko, lay, out, first, sx, sy, sh):
    """The fields every agent has, for UAVs ``first…``: position, time ``tn`` [B] (t/T) and
    heading at the offsets ``lay`` (position, time, heading, …), every other entry of
    ``out`` [B, n, D] zeroed first.  The zeros go in as one contiguous fill (measured 1.8×
    faster than zeroing the sensed slots of each agent), the divisions over contiguous rows
    into ``sx, sy, sh`` [B] (vectorised), then the values are written."""
    B, n, D = out.shape
    L, pi = ko[KO_L], k[K_PI]
    out.reshape(-1)[:] = 0
    for i in range(n):
        xu, yu, hu = x[first + i], y[first + i], hd[first + i]
        for b in range(B):
            sx[b] = np.float32(xu[b]) / L
            sy[b] = np.float32(yu[b]) / L
            sh[b] = np.float32(hu[b] / pi)
        for b in range(B):
            out[b, i, lay[0]] = sx[b]
            out[b, i, lay[0] + 1] = sy[b]
            out[b, i, lay[1]] = tn[b]
            out[b, i, lay[2]] = sh[b]


@njit(**_opts)
def _collector_fields(x, y, conn, rem, ginit, center, id_tab, k, ko, lay, co):
    """A collector's fields beyond ``_own_fields``: goal distance, GN data, GN id, and the
    cluster centre when ``lay[6] >= 0``."""
    B, C, D = co.shape
    for c in range(C):
        xc, yc, nc = x[c], y[c], conn[c]
        for b in range(B):
            ex, ey = np.float32(xc[b]) - ko[KO_FX], np.float32(yc[b]) - ko[KO_FY]
            co[b, c, lay[3]] = np.sqrt(ex * ex + ey * ey) / ko[KO_GD]
            g = max(nc[b], 0)
            has = rem[g, b] if nc[b] >= 0 else rem[g, b] * k[K_ZERO]
            co[b, c, lay[4]] = np.float32(has / max(ginit[g, b], k[K_TINY]))
            for i in range(id_tab.shape[0]):
                co[b, c, lay[5] + i] = id_tab[i, nc[b] + 1]
            if lay[6] >= 0:
                co[b, c, lay[6]] = np.float32(center[0, b] / ko[KO_L])
                co[b, c, lay[6] + 1] = np.float32(center[1, b] / ko[KO_L])


@njit(**_opts)
def observe(x, y, hd, vx, vy, present, t, conn, rem, ginit, center, id_tab, k, ko, horizon,
            n_slots, lay_c, lay_i, co, io):
    """Every agent's observation: ``co`` [B, C, D_c] and ``io`` [B, N, D_i] float32, field by
    field at the offsets ``lay_c`` (position, time, heading, goal_distance, gn_data, gn_id,
    center or −1, sensed) and ``lay_i`` (position, time, heading, sensed) of
    ``uavswarm.layout``; sensing slots past ``n_slots`` are zeros.  An ``io`` of shape
    [B, 0, D_i] skips the intruders' observations (nobody reads them)."""
    B, C = co.shape[0], co.shape[1]
    tn, s1, s2, s3 = np.empty((4, B), np.float32)  # t/T, and _own_fields' scratch
    for b in range(B):
        tn[b] = np.float32(t[b] / horizon)
    _own_fields(x, y, hd, tn, k, ko, lay_c, co, 0, s1, s2, s3)
    _collector_fields(x, y, conn, rem, ginit, center, id_tab, k, ko, lay_c, co)
    _sense(x, y, vx, vy, present, ko, n_slots, co, 0, lay_c[-1])
    _own_fields(x, y, hd, tn, k, ko, lay_i, io, C, s1, s2, s3)
    _sense(x, y, vx, vy, present, ko, n_slots, io, C, lay_i[-1])


@njit(**_opts)
def relative_sensed(x, y, ko, n_slots, start, out, first):
    """``sensed_frame = "relative"``, after ``observe``: in ``out`` [B, n, D] (UAVs
    ``first…``, sensing slots from column ``start``) each present slot's x/L, y/L becomes
    x/L − x_own/L, y/L − y_own/L (both products with the same float32 1/L, so a UAV at the
    observer's point reads exactly 0); empty slots stay zero, velocities are unchanged."""
    B, n, D = out.shape
    inv_l = ko[KO_INV_L]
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
def ego_sensed(x, y, hd, ko, scale, n_slots, start, out, first):
    """``sensed_frame = "ego"``, after ``observe``: in ``out`` [B, n, D] (UAVs ``first…``,
    sensing slots from column ``start``) each present slot's (x/L, y/L, v_x, v_y) becomes the
    offset Δ = sensed − own position and the sensed UAV's velocity in the observer's heading
    frame: (forward, lateral) = (Δx·cos Φ + Δy·sin Φ, −Δx·sin Φ + Δy·cos Φ), lateral > 0 to
    the observer's left; the offset is divided by the sensing range r_A (``scale`` = L / r_A,
    float32, on the slot's Δ/L, so |Δ| ≤ r_A reads as [−1, 1]), the velocity keeps its unit
    (a collector step per slot).  Empty slots stay zero."""
    B, n, D = out.shape
    inv_l = ko[KO_INV_L]
    for i in range(n):
        xu, yu, hu = x[first + i], y[first + i], hd[first + i]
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
def cpa_sensed(x, y, hd, ko, scale, q, speed, horizon, n_slots, start, out, first):
    """``sensed_frame = "ego_cpa"``, after ``observe``: in ``out`` [B, n, D] (UAVs
    ``first…``, sensing slots from column ``start``) each present slot's (x/L, y/L, v_x, v_y)
    becomes (Δf/r_A, Δl/r_A, t*/H, μ/r_A): ``ego_sensed`` turns it into the heading-frame
    offset p = (Δf, Δl)/r_A and velocity (v_f, v_l), then the closest approach if both fly
    straight on replaces the velocity.  The relative velocity, in r_A per slot, is
    w = q·(v_f − ``speed``, v_l) (``q`` = collector_step / r_A, float32; the observer's own
    straight move is ``speed`` collector steps a slot along its heading, the sensed UAV's
    velocity is its last move); t* = −p·w / |w|² slots, clipped to [0, ``horizon``] (t* = 0
    when |w|² ≤ 1e-12), and μ = ±|p + w·t*|, + when p × w = p_f·w_l − p_l·w_f ≥ 0 (the
    sensed UAV's bearing turns counter-clockwise: a UAV ahead coming head-on passes on the
    left), − otherwise.  |μ| ≤ |p| ≤ 1.  Empty slots stay zero (docs/model.md §4)."""
    ego_sensed(x, y, hd, ko, scale, n_slots, start, out, first)
    B, n, D = out.shape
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
def proximity_penalty(x, y, present, active, term, penalty, margin, r, ret):
    """``proximity_penalty > 0`` (a training shaping, docs/model.md §3), after ``settle``: every
    collector c that flew this slot and did not end in it (``active`` and not ``term``,
    [B, C]) loses ``penalty·(1 − d/margin)`` from its reward ``r`` [B, C] and its episode
    return ``ret`` [C, B] when d, its distance at the slot's end to the nearest other UAV
    present (float64 metres), is below ``margin``."""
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
def connect(px, py, gx, gy, rem, big, out):
    """``out`` [C, n]: ``nearest_gn`` of every collector at ``px, py`` [C, n] (resets)."""
    C, n = px.shape
    for c in range(C):
        for b in range(n):
            out[c, b] = nearest_gn(px[c, b], py[c, b], gx, gy, rem, big, b)
