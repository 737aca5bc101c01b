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

Measured (300 iterations, K = 20, E = 20, α2 = 1e-5, paper world, 100 training tasks, seed 0,
2 shared CPU cores; reward = mean episode return of the training batches, first → last 10
iterations, and on 50 unseen tasks with sampled actions after the run):

==================  ========  ==============  ===============  ==============
mode, optimiser     s / it    max |φ − φ_0|   training reward  unseen reward
==================  ========  ==============  ===============  ==============
batched, SGD        0.062     0.31            −28.5 → −22.8    −21.9
batched, Adam       0.053     0.069           −28.6 → −22.1    −19.7
sequential, Adam    0.434     0.070           −28.0 → −20.8    −19.9
==================  ========  ==============  ===============  ==============

Batched and sequential learn alike; batched is 8× faster, hence the default.  Over 1000
iterations (batched, same settings) Adam learns faster: mean training reward of the last 50
iterations −23.7 / −9.4 / 6.5 / 87.8 at iterations 250 / 500 / 750 / 1000 with Adam against
−23.1 / −15.4 / −5.8 / 8.8 with SGD (entropy at 1000: 0.14 against 0.76); greedily, both play
the same "diagonal" policy on 50 unseen tasks from iteration 500 on (reward 118.3, success 0.90,
data 1.36; Adam already at 250: 98.6, 0.78).  Hence Adam by default; its step also does not grow
with the returns, which rise from ≈ −50 to several hundred as the policy learns.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from uavswarm.config import WorldConfig
from uavswarm.tasks import Task

from ..rollout import IntruderPolicies
from .base import Learner, TrainConfig, batch_metrics, descend


class Joint(Learner):
    def _setup(self) -> torch.optim.Optimizer:
        cls = torch.optim.Adam if self.tc.joint_optimizer == "adam" else torch.optim.SGD
        self.opt = self._optimise_phi(cls, self.tc.joint_lr)
        return self.opt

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


class JointCenter(Joint):
    """'joint-center': joint learning in a world whose observation also holds the task's cluster
    centre (``knows_center``), the paper's "joint learning knowing the cluster centre"."""

    def __init__(self, cfg: WorldConfig, train_tasks: Sequence[Task], tc: TrainConfig,
                 intruders: IntruderPolicies = None) -> None:
        super().__init__(cfg.replace(knows_center=True), train_tasks, tc, intruders)
