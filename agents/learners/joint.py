"""Joint learning (the paper's Algorithm 2): one global model φ for every task.

    1: φ = φ_0
    2: every iteration:
    3:   draw K tasks T_i from the training set
    4-6: for each T_i in turn: E episodes of T_i with φ, then φ ← φ − α2·∇L_Ti(φ)

Batching (``joint_mode``): 'batched' (default) plays the K tasks' episodes in one rollout with
the φ of the iteration's start, then makes the K updates in turn, each gradient taken at the
current φ on its task's episodes.  The data of update i was sampled with a φ that is i − 1
small steps old (each at most α2 per weight with Adam) — off-policy by a negligible amount —
and the rollout is one batched call instead of K.  'sequential' is Algorithm 2 literally
(a fresh rollout of each task with the φ of the moment).  Measurements (2 CPU cores, K = 20,
E = 20, paper world): see ``README``/the learners' report; the two modes learn alike while
'batched' is several times faster per iteration.

Optimiser (``joint_optimizer``): 'adam' (default) or 'sgd' (the box's φ − α2·∇L).  With the
paper's α2 = 1e-5, plain SGD moves φ by ~1e-5·|∇L| per update, which measured too small to
change the policy in hundreds of iterations; Adam(α2) moves each weight by up to α2 per update
whatever the gradient's scale.  One Adam state persists across iterations.
"""

from __future__ import annotations

import numpy as np
import torch

from .base import Learner, batch_metrics, descend


class Joint(Learner):
    algo = "joint"

    def _setup(self) -> None:
        for v in self.phi.values():
            v.requires_grad_(True)
        cls = torch.optim.Adam if self.tc.joint_optimizer == "adam" else torch.optim.SGD
        self.opt = cls(list(self.phi.values()), lr=self.tc.joint_lr)

    def _step(self, rng: np.random.Generator) -> dict[str, float]:
        tasks = self.sample_tasks(rng)  # line 3
        if self.tc.joint_mode == "batched":
            batch = self.collect(tasks, self.phi, rng)  # line 5, all tasks at once
            entropy = torch.stack([descend(self.opt, self.phi, batch.subset(tasks=i),
                                           self.loss_cfg) for i in range(len(tasks))])
            return batch_metrics(batch, entropy)
        metrics, entropy = [], []
        for task in tasks:  # lines 4-6 literally
            batch = self.collect([task], self.phi, rng)
            entropy.append(descend(self.opt, self.phi, batch, self.loss_cfg))
            metrics.append(batch.summary())
        out = {k: float(np.mean([m[k] for m in metrics])) for k in metrics[0]}
        out["entropy"] = float(torch.cat(entropy).mean())
        return out

    def _optim_state(self):
        return self.opt.state_dict()

    def _load_optim_state(self, state) -> None:
        self.opt.load_state_dict(state)
