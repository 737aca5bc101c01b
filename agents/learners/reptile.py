"""Reptile (Nichol et al., 2018; beyond the paper): move φ towards the adapted parameters.

    every meta-iteration: draw K tasks; θ_i = φ; I Adam(α) updates of each θ_i on E fresh
    episodes each (stacked, one batched rollout per update); φ ← φ + ε·(1/K)·Σ_i (θ′_i − φ)

``meta_optimizer="adam"`` feeds −mean(θ′_i − φ) to Adam(ε) as the gradient instead.
"""

from __future__ import annotations

import torch

from uavswarm.tasks import Task

from .base import MetaLearner, Plan, batch_metrics, descend


class Reptile(MetaLearner):
    def meta_lr(self) -> float:
        """ε (``reptile_lr``)."""
        return self.tc.reptile_lr

    def _plan(self, tasks: list[Task]) -> Plan:
        theta, inner = self._inner_loop_start(tasks)
        before = None
        for _ in range(self.tc.inner_updates):
            batch = yield tasks, theta
            entropy = descend(inner, theta, batch, self.loss_cfg)
            before = before or batch_metrics(batch, entropy, "before_")
        with torch.no_grad():
            step = {n: (self.phi[n] - theta[n]).mean(0, keepdim=True) for n in self.phi}
        self.meta(step)
        self._remember(tasks=tasks, theta=theta)
        out = batch_metrics(batch, entropy)  # the last update's data, with θ after I − 1 steps
        out.update(before)
        return out
