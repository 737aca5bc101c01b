"""Meta-DRL with first-order MAML: the paper's Algorithm 1, with docs/model.md §5's sign fix.

    1: φ = φ_0
    2: every meta-iteration:
    3:   draw K tasks T_i from the training set
    4:   θ_i = φ for every i, and a fresh Adam(α) over the stacked θ
    5-6: I − 1 times: E fresh episodes of every task with θ_i (one batched rollout of K×E),
         one Adam step on Σ_i L_Ti(θ_i)  (stacked, so each θ_i takes its own task's step)
    7-8: D′: E fresh episodes of every task with θ_i; g_i = ∇_θi L_Ti(θ_i) on D′
    10:  φ ← φ − β·(1/K)·Σ_i g_i

Sign fix: Algorithm 1 line 10 writes the step as φ − (β/K)Σ(θ′_i − θ_i); taken literally that
moves φ *up* the loss (θ′ − θ is minus a descent step).  FOMAML, as eq. (13) derives it, is
φ ← φ − β·mean_i ∇L_Ti(θ_i): that is what is implemented.  ``meta_optimizer="adam"`` applies
Adam(β) to the same mean gradient instead.

``meta_gradient="all"`` replaces g_i by the mean of the I gradients of the inner loop (the ones
lines 5–6 step on, the first of them at φ itself, and g_i): the first-order form of MAML++'s
multi-step loss (Antoniou et al., "How to train your MAML", 2019); it costs nothing extra
(those gradients are computed anyway).  ``meta_gradient="first+last"`` is g_i + ∇L(φ; D_i⁰),
the gradient of L(φ) + L(θ_i(φ)) to first order: the initialisation is asked to fly well itself
(joint learning's objective, on the first inner batch, sampled with φ) and to adapt well.

``meta_steps="per_task"`` makes the K task gradients K successive steps of the meta-optimiser
(as joint learning makes K steps per iteration) instead of one step on their mean (the paper's
``"mean"``); with SGD that is one step of K·β on the mean.

Why the options exist: with the paper's 'last' and 'mean' (and with 'all', or 'per_task'
alone) short runs collapsed φ onto the straight flight, which adapts no further; 'first+last'
kept φ stochastic, most with 'per_task', the pair the ``paper_adapt`` scenario uses.  The
measurements and their commands are in ``docs/results/learners.md``.
"""

from __future__ import annotations

import torch

from uavswarm.tasks import Task

from .base import MetaLearner, Plan, batch_metrics, descend, task_gradients


class FOMAML(MetaLearner):
    def _plan(self, tasks: list[Task]) -> Plan:
        tc = self.tc
        theta, inner = self._inner_loop_start(tasks)  # lines 3-4
        before = None
        mode = tc.meta_gradient
        acc = {n: torch.zeros_like(v) for n, v in theta.items()} if mode != "last" else None
        for j in range(tc.inner_updates - 1):  # lines 5-6
            batch = yield tasks, theta
            keep = mode == "all" or (mode == "first+last" and j == 0)
            entropy = descend(inner, theta, batch, self.loss_cfg,
                              grads_into=acc if keep else None)
            before = before or batch_metrics(batch, entropy, "before_")
        batch = yield tasks, theta  # line 7: D′ with θ_i
        grads, entropy = task_gradients(theta, batch, self.loss_cfg)  # line 8: g_i
        if mode == "all":
            grads = {n: (acc[n] + g) / tc.inner_updates for n, g in grads.items()}
        elif mode == "first+last":
            grads = {n: acc[n] + g for n, g in grads.items()}
        meta_grad = {n: g.mean(0, keepdim=True) for n, g in grads.items()}
        if tc.meta_steps == "per_task":  # one step of the meta-optimiser per task, in turn
            for k in range(len(tasks)):
                self.meta({n: g[k:k + 1] for n, g in grads.items()})
        else:
            self.meta(meta_grad)  # line 10, sign fixed
        self._remember(tasks=tasks, theta=theta, batch=batch, grads=grads)
        out = batch_metrics(batch, entropy)
        out.update(before or {})
        out["meta_grad_norm"] = float(torch.sqrt(sum((g ** 2).sum() for g in meta_grad.values())))
        return out
