"""The learners' compiled kernels (numba), each one pass over its rows in place of several
small torch or numpy calls, with the same values bit for bit.

- The rollout's action choice from logits: ``argmax(lg − u)`` per row (``sample_actions``'
  Gumbel-max, ``u = log(−log U)`` drawn by ``agents.policy.GumbelNoise``) and the greedy
  ``argmax(lg)``, as torch computes them: the float32 subtraction is IEEE's, and the argmax
  takes the first maximum, a NaN counting as the largest value (the first NaN wins), as
  ``torch.argmax`` does on the CPU.
- The policy's hidden layers on the rows of the agents still flying (:func:`hidden`; the
  ``agents.policy.Actor`` uses it only where it gives torch's bits).
- A slot's experience written into the rollout's buffers (:func:`record`).
- The loss's reward-to-go (:func:`reward_to_go`), the positions of the flown slots
  (:func:`flown_index`, the order of a stable sort) and their observations
  (:func:`gather_rows`).

Each is called once per slot (or per loss) on arrays of a few hundred rows, where one torch
or numpy call costs a dispatch and a temporary, as much as its arithmetic at these sizes.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numba.extending import intrinsic

_opts = {"cache": True, "nogil": True, "error_model": "numpy"}


@njit(**_opts)
def gumbel_argmax(lg, u, out):
    """``out[r] = argmax_a(lg[r, a] − u[r, a])`` for ``lg``, ``u`` [R, A] float32, ``out`` [R]."""
    R, A = lg.shape
    for r in range(R):
        best = lg[r, 0] - u[r, 0]
        arg = 0
        for a in range(1, A):
            v = lg[r, a] - u[r, a]
            if v > best or (v != v and best == best):
                best, arg = v, a
        out[r] = arg


@njit(**_opts)
def argmax(lg, out):
    """``out[r] = argmax_a lg[r, a]`` for ``lg`` [R, A] float32, ``out`` [R] (greedy)."""
    R, A = lg.shape
    for r in range(R):
        best = lg[r, 0]
        arg = 0
        for a in range(1, A):
            v = lg[r, a]
            if v > best or (v != v and best == best):
                best, arg = v, a
        out[r] = arg


@intrinsic
def _fma(typingctx, a, b, c):
    """``a·b + c`` rounded once (LLVM's ``fma``), as a gemm's inner step."""
    sig = a(a, b, c)

    def codegen(context, builder, signature, args):
        return builder.fma(*args)
    return sig, codegen


@njit(**_opts)
def hidden(obs, live, w1, b1, w2, b2, h2):
    """The policy's two hidden layers, ``relu(relu(x·W1 + b1)·W2 + b2)`` for ``obs`` [K, M, D]
    into ``h2`` [K, M, H2], on the rows ``live`` [K, M] only (the others get 0): each output
    is the products' sum in input order with one rounding per step (a fused multiply-add
    chain from 0), then the bias added (``W``, ``b``: [K or 1, ·, ·])."""
    K, M, D = obs.shape
    H1, H2 = w1.shape[2], w2.shape[2]
    a1 = np.empty(H1, np.float32)
    a2 = np.empty(H2, np.float32)
    zero = np.float32(0)
    for k in range(K):
        kw = k if w1.shape[0] > 1 else 0
        W1, B1, W2, B2 = w1[kw], b1[kw, 0], w2[kw], b2[kw, 0]
        for m in range(M):
            out = h2[k, m]
            if not live[k, m]:
                out[:] = zero
                continue
            x = obs[k, m]
            a1[:] = zero
            for d in range(D):
                xd, wd = x[d], W1[d]
                for h in range(H1):
                    a1[h] = _fma(xd, wd[h], a1[h])
            for h in range(H1):
                v = a1[h] + B1[h]
                a1[h] = zero if v <= zero else v  # ReLU (a NaN stays NaN, as torch's)
            a2[:] = zero
            for d in range(H1):
                xd, wd = a1[d], W2[d]
                for h in range(H2):
                    a2[h] = _fma(xd, wd[h], a2[h])
            for h in range(H2):
                v = a2[h] + B2[h]
                out[h] = zero if v <= zero else v


@njit(**_opts)
def reward_to_go(r, gamma, acc, g):
    """``g[i, t] = r[i, t] + γ·g[i, t+1]`` backwards over the slots of ``r`` [R, T]
    (Σ_{j≥t} γ^(j−t) r_j), ``acc`` [R] the zeros to start from, every operation in ``r``'s
    dtype and rounded once: numpy's loop over the slots, row by row."""
    R, T = r.shape
    for i in range(R):
        a = acc[i]
        for t in range(T - 1, -1, -1):
            a = r[i, t] + gamma * a
            g[i, t] = a


@njit(**_opts)
def flown_index(flat, idx):
    """``idx[k]``: the positions of ``flat[k]``'s True entries in increasing order, then 0
    (``flat`` [K, L] bool, ``idx`` [K, N] int64 with N ≥ every row's count)."""
    K, L = flat.shape
    N = idx.shape[1]
    for k in range(K):
        j = 0
        for i in range(L):
            if flat[k, i]:
                idx[k, j] = i
                j += 1
        for jj in range(j, N):
            idx[k, jj] = 0


@njit(**_opts)
def record(t, obs, actions, rewards, mask, o_buf, a_buf, r_buf, m_buf):
    """Slot ``t`` of a rollout's experience: row i's observation ``obs[i]``, action, reward
    (cast to ``r_buf``'s dtype as numpy casts) and flying flag into ``*_buf[i, t]``."""
    n, D = obs.shape
    for i in range(n):
        for d in range(D):
            o_buf[i, t, d] = obs[i, d]
        a_buf[i, t] = actions[i]
        r_buf[i, t] = rewards[i]
        m_buf[i, t] = mask[i]


@njit(**_opts)
def gather_rows(src, idx, out):
    """``out[k, j] = src[k, idx[k, j]]`` for ``src`` [K, L, D], ``idx`` [K, N]: rows copied,
    element by element (a row assigned as an array would compile numba's shape check and its
    error message, seconds of the first call's compilation)."""
    K, N = idx.shape
    D = src.shape[2]
    for k in range(K):
        for j in range(N):
            i = idx[k, j]
            for d in range(D):
                out[k, j, d] = src[k, i, d]
