"""Vanilla DRL (the paper's benchmark, Algorithm 3 as its sampler): REINFORCE on one task.

    θ = θ_0, one Adam(vanilla_lr) for the whole run
    every iteration: E fresh episodes of Task I with θ; one Adam step on L_TaskI(θ) (eq. 6)

It trains on Task I alone: ``task_set``/``n_tasks`` keep the first task of the scenario's
figure set (Figs. 3–4), or of the tasks it is given.

Known failure mode: REINFORCE can collapse early (entropy → 0 within ~150 iterations) into a
deterministic "collect the data, then fly out of the area" policy (reward ≈ 50·data − 51,
success 0; visible in the metrics as ``entropy`` and ``cause_lost``).  In short runs an entropy
bonus on the returns' scale (``entropy_coef`` ≈ 0.2–1; the returns are O(100)) or a lower
learning rate (0.002–0.005) avoided it on one task but not on another
(``docs/results/learners.md``); the defaults stay the paper's.
"""

from __future__ import annotations

import numpy as np
import torch

from uavswarm.tasks import Task

from .base import Learner, Plan, batch_metrics, descend


class Vanilla(Learner):
    task_set = "figure"
    n_tasks = 1

    def _setup(self) -> torch.optim.Optimizer:
        self.opt = self._optimise_phi(torch.optim.Adam, self.tc.vanilla_lr)
        return self.opt

    def draw_tasks(self, rng: np.random.Generator) -> list[Task]:
        """Its own task every iteration (nothing drawn)."""
        return self.tasks

    def _plan(self, tasks: list[Task]) -> Plan:
        batch = yield tasks, self.phi
        entropy = descend(self.opt, self.phi, batch, self.loss_cfg)
        self._remember(batch=batch)
        return batch_metrics(batch, entropy)
