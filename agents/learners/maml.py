"""Exact second-order MAML through I − 1 inner SGD steps (beyond the paper, for small I).

    θ_i^0 = φ;  θ_i^{j+1} = θ_i^j − α·∇L_Ti(θ_i^j; D_i^j)      j = 0..I−2  (differentiable)
    meta-loss  (1/K)·Σ_i L_Ti(θ_i^{I−1}; D′_i)
    φ ← φ − β·∇_φ meta-loss   (or Adam(β))

The gradient runs back through every inner step (``create_graph=True``), so it holds the
Hessian terms of eq. (12) that FOMAML drops.  As in the original MAML-RL, the sampled
episodes D_i^j, D′_i are treated as fixed data: the dependence of the sampling distribution on
φ is not differentiated.  Inner steps are plain SGD (an Adam inner loop would be
differentiable too, but its normalisation makes second-order terms costly and ill-scaled).
Memory and time grow linearly with I; keep I small.
"""

from __future__ import annotations

import torch

from uavswarm.tasks import Task

from ..loss import LossConfig, reinforce_loss
from ..policy import Params
from ..rollout import Rollout
from .base import MetaLearner, Plan, batch_metrics


def inner_sgd(theta: Params, batch: Rollout, lr: float, loss_cfg: LossConfig,
              create_graph: bool = True) -> tuple[Params, torch.Tensor]:
    """θ − α·∇_θ Σ_k L_Tk(θ_k), differentiable in θ when ``create_graph``; and the entropy."""
    loss, info = reinforce_loss(theta, batch, loss_cfg)
    grads = torch.autograd.grad(loss.sum(), list(theta.values()), create_graph=create_graph)
    return {n: v - lr * g for (n, v), g in zip(theta.items(), grads)}, info["entropy"]


class MAML(MetaLearner):
    def _plan(self, tasks: list[Task]) -> Plan:
        tc = self.tc
        K = len(tasks)
        phi = {n: v.detach().clone().requires_grad_(True) for n, v in self.phi.items()}
        theta = {n: v.expand(K, *v.shape[1:]) for n, v in phi.items()}
        inner_batches = []
        for _ in range(tc.inner_updates - 1):
            batch = yield tasks, theta  # sampled with θ, treated as fixed data
            theta, _ = inner_sgd(theta, batch, tc.inner_lr, self.loss_cfg)
            inner_batches.append(batch)
        batch = yield tasks, theta
        loss, info = reinforce_loss(theta, batch, self.loss_cfg)
        grad = dict(zip(phi, torch.autograd.grad(loss.mean(), list(phi.values()))))
        self.meta(grad)
        self._remember(tasks=tasks, inner_batches=inner_batches, batch=batch, grad=grad)
        out = batch_metrics(batch, info["entropy"])
        out["meta_grad_norm"] = float(torch.sqrt(sum((g ** 2).sum() for g in grad.values())))
        return out
