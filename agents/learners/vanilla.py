"""Vanilla DRL (the paper's benchmark, Algorithm 3 as its sampler): REINFORCE on one task.

    θ = θ_0, one Adam(vanilla_lr) for the whole run
    every iteration: E fresh episodes of Task I with θ; one Adam step on L_TaskI(θ) (eq. 6)

``make_learner`` gives it ``train_tasks[0]`` (Task I) alone.

Known failure mode: REINFORCE can collapse early (entropy → 0 within ~150 iterations) into a
deterministic "collect the data, then fly out of the area" policy (reward ≈ 50·data − 51,
success 0; visible in the metrics as ``entropy`` and ``cause_lost``).  Measured (300 iterations,
E = 20, γ = 0.9, seed = task index; greedy evaluation over 100 episodes; tasks 0, 1 of
``TaskSampler().sample(100, 0)``: GNs on the bottom edge, in the top-left corner):

======================  ==============================  ==============================
variant                 task 0: reward, data, success   task 1: reward, data, success
======================  ==============================  ==============================
paper (Adam 0.02)       188, 4.91, 0.00 (lost)          80, 2.77, 0.00 (lost)
entropy_coef 0.05       188, 4.91, 0.00 (lost)          −5, 0.09, 0.92 (no data)
entropy_coef 0.2        339, 3.89, 0.83                 −5, 0.09, 0.92 (no data)
entropy_coef 1          496, 5.80, 0.78                 140, 4.08, 0.00 (lost)
entropy_coef 5          235, 5.83, 0.03 (too random)    116, 3.24, 0.07
vanilla_lr 0.002        334, 3.89, 0.81                 −5, 0.09, 0.92 (no data)
lr 0.005 + entropy 1    394, 4.27, 0.91                 109, 3.39, 0.00 (lost)
baseline                160, 1.80, 0.92                 80, 2.77, 0.00 (lost)
lr 0.002 + baseline     349, 3.89, 0.87                 −5, 0.09, 0.92 (no data)
γ 0.99 + entropy 1      188, 4.91, 0.00 (lost)          80, 2.77, 0.00 (lost)
======================  ==============================  ==============================

An entropy bonus on the returns' scale (``entropy_coef`` ≈ 0.2–1; the returns are O(100)) or a
lower learning rate (0.002–0.005) avoid the collapse on task 0; nothing tried fixed task 1 in
300 iterations (it ends in one of two local optima).  The defaults stay the paper's.
"""

from __future__ import annotations

import numpy as np
import torch

from .base import Learner, batch_metrics, descend


class Vanilla(Learner):
    task_set = "figure"
    n_tasks = 1
    """Task I, the first of the scenario's figure set (Figs. 3-4), or of the tasks given."""

    def _setup(self) -> torch.optim.Optimizer:
        self.opt = self._optimise_phi(torch.optim.Adam, self.tc.vanilla_lr)
        return self.opt

    def _step(self, rng: np.random.Generator) -> dict[str, float]:
        batch = self.collect(self.tasks, self.phi, rng)
        entropy = descend(self.opt, self.phi, batch, self.loss_cfg)
        self._remember(batch=batch)
        return batch_metrics(batch, entropy)
