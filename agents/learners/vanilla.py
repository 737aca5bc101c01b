"""Vanilla DRL (the paper's benchmark, Algorithm 3 as its sampler): REINFORCE on one task.

    θ = θ_0, one Adam(vanilla_lr) for the whole run
    every iteration: E fresh episodes of Task I with θ; one Adam step on L_TaskI(θ) (eq. 6)

``make_learner`` gives it ``train_tasks[0]`` (Task I) alone.
"""

from __future__ import annotations

import numpy as np
import torch

from .base import Learner, batch_metrics, descend


class Vanilla(Learner):
    algo = "vanilla"

    def _setup(self) -> None:
        for v in self.phi.values():
            v.requires_grad_(True)
        self.opt = torch.optim.Adam(list(self.phi.values()), lr=self.tc.vanilla_lr)

    def _step(self, rng: np.random.Generator) -> dict[str, float]:
        batch = self.collect(self.tasks[:1], self.phi, rng)
        entropy = descend(self.opt, self.phi, batch, self.loss_cfg)
        self._remember(batch=batch)
        return batch_metrics(batch, entropy)

    def _optim_state(self):
        return self.opt.state_dict()

    def _load_optim_state(self, state) -> None:
        self.opt.load_state_dict(state)
