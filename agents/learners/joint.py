"""Joint learning (the paper's Algorithm 2): one global model φ for every task.

    1: φ = φ_0
    2: every iteration:
    3:   draw K tasks T_i from the training set
    4-6: for each T_i in turn: E episodes of T_i with φ, then φ ← φ − α2·∇L_Ti(φ)

Batching (``joint_mode``): 'batched' (default) plays the K tasks' episodes in one rollout with
the φ of the iteration's start, then makes the K updates in turn, each gradient taken at the
current φ on its task's episodes.  The data of update i was sampled with a φ that is i − 1
small steps old (Adam moves each weight by at most about α2 = 1e-5 per step), so it is
off-policy by a negligible amount, and the rollout is one batched call instead of K.
'sequential' is Algorithm 2 literally (a fresh rollout of each task with the φ of the moment).

Optimiser (``joint_optimizer``): 'adam' (default) or 'sgd' (the box's φ − α2·∇L).

The defaults are the measured ones (``docs/results/learners.md``): 'batched' learned like
'sequential' at a fraction of the time, and Adam learned faster than SGD at α2 = 1e-5; Adam's
step also does not grow with the returns, which rise from ≈ −50 to several hundred as the
policy learns.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch

from uavswarm.config import WorldConfig
from uavswarm.tasks import Task

from ..rollout import IntruderPolicies
from .base import Learner, Plan, TrainConfig, batch_metrics, descend


class Joint(Learner):
    def _setup(self) -> torch.optim.Optimizer:
        cls = torch.optim.Adam if self.tc.joint_optimizer == "adam" else torch.optim.SGD
        self.opt = self._optimise_phi(cls, self.tc.joint_lr)
        return self.opt

    def _plan(self, tasks: list[Task]) -> Plan:  # line 3: the tasks drawn
        if self.tc.joint_mode == "batched":
            batch = yield tasks, self.phi  # line 5, all tasks at once
            entropy = torch.stack([descend(self.opt, self.phi, batch.subset(tasks=i),
                                           self.loss_cfg) for i in range(len(tasks))])
            return batch_metrics(batch, entropy)
        metrics, entropy = [], []
        for task in tasks:  # lines 4-6 literally
            batch = yield [task], self.phi
            entropy.append(descend(self.opt, self.phi, batch, self.loss_cfg))
            metrics.append(batch.summary())
        out = {k: float(np.mean([m[k] for m in metrics])) for k in metrics[0]}
        out["entropy"] = float(torch.cat(entropy).mean())
        return out


class JointCenter(Joint):
    """'joint-center': joint learning in a world whose observation also holds the task's cluster
    centre (``knows_center``), the paper's "joint learning knowing the cluster centre"."""

    def __init__(self, cfg: WorldConfig, train_tasks: Sequence[Task], tc: TrainConfig,
                 intruder_policies: IntruderPolicies = None, **group: Any) -> None:
        super().__init__(cfg.replace(knows_center=True), train_tasks, tc, intruder_policies,
                         **group)
