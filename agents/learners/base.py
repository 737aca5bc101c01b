"""What every learner shares: the per-iteration randomness, task sampling, experience
collection, per-task gradients and the meta-update (the training configuration itself is
``agents.config.TrainConfig``, re-exported here).

Randomness: iteration n of a learner draws everything (tasks, intruder starts and walks, action
samples) from ``numpy.random.default_rng([seed, n])``, so a learner restored from
``state_dict()`` after n iterations continues exactly as the uninterrupted run would (bit-exact
on the same machine and torch thread count: CPU matmul results can depend on the number of
threads).
"""

from __future__ import annotations

import copy
import time
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import torch

from uavswarm.config import ConfigError, WorldConfig
from uavswarm.core import Core
from uavswarm.tasks import Task

from ..config import ALGOS as ALGOS  # re-exported: the settings live in agents.config
from ..config import TrainConfig
from ..config import known_train_keys as known_train_keys
from ..loss import LossConfig, reinforce_loss
from ..policy import Params, PolicySpec, check_params, init_params
from ..rollout import IntruderPolicies, Rollout, rollout

STATE_FORMAT = "uavswarm-learner/1"


def task_gradients(theta: Params, batch: Rollout, loss_cfg: LossConfig
                   ) -> tuple[dict[str, torch.Tensor], torch.Tensor]:
    """∇_θk L_Tk(θ_k) for every stacked copy k, ``{name: [K, ...]}``, and the entropy [K].

    The per-task losses are summed, so copy k's gradient is its own task's alone."""
    leaves = {n: v.detach().requires_grad_(True) for n, v in theta.items()}
    loss, info = reinforce_loss(leaves, batch, loss_cfg)
    grads = torch.autograd.grad(loss.sum(), list(leaves.values()))
    return dict(zip(leaves, grads)), info["entropy"]


def descend(opt: torch.optim.Optimizer, theta: Params, batch: Rollout, loss_cfg: LossConfig,
            grads_into: Params | None = None) -> torch.Tensor:
    """One optimiser step on the summed per-task losses (stacked copies stay independent:
    Adam and SGD are elementwise).  Returns the entropy [K].  ``grads_into``: a dict like
    ``theta`` to which the step's gradients (before the step) are added."""
    loss, info = reinforce_loss(theta, batch, loss_cfg)
    opt.zero_grad(set_to_none=True)
    loss.sum().backward()
    if grads_into is not None:
        with torch.no_grad():
            for n, v in theta.items():
                grads_into[n] += v.grad
    opt.step()
    return info["entropy"]


def batch_metrics(batch: Rollout, entropy: torch.Tensor, prefix: str = "") -> dict[str, float]:
    """Means over the batch's episodes (``Rollout.summary``) and the mean policy entropy."""
    out = batch.summary()
    out["entropy"] = float(entropy.mean())
    return {prefix + k: v for k, v in out.items()}


class Learner:
    """Base of every learner: one ``step()`` is one meta-iteration (or one iteration).

    Attributes:
        cfg: the world it plays (``knows_center`` set for joint-center).
        spec: the policy's ``PolicySpec``.
        phi: K = 1 parameters: the initialisation (FOMAML, MAML, Reptile), the global model
            (joint learning) or the task model (vanilla DRL).
        iteration: completed steps.
        tasks: the training tasks.
        record: keep the last step's intermediate results in ``self.last`` (tests, debugging).
    """

    algo = ""

    def __init__(self, cfg: WorldConfig, train_tasks: Sequence[Task], tc: TrainConfig,
                 intruders: IntruderPolicies = None) -> None:
        self.cfg, self.tc, self.intruders = cfg, tc, intruders
        self.tasks = list(train_tasks)
        if not self.tasks:
            raise ConfigError("a learner needs at least one training task")
        for t in self.tasks:
            t.check_fits(cfg)
        self.spec = PolicySpec.for_collector(cfg, tc.hidden)
        self.loss_cfg = tc.loss
        self.phi: Params = init_params(self.spec, 1, seed=tc.seed)
        self.iteration = 0
        self.record = False
        self.last: dict[str, Any] = {}
        self._cores: dict[int, Core] = {}
        self._setup()

    # ---------------------------------------------------------------- for subclasses
    def _setup(self) -> None:
        """Create persistent optimisers (called once, after ``phi`` exists)."""

    def _step(self, rng: np.random.Generator) -> dict[str, float]:
        raise NotImplementedError

    def _optim_state(self) -> dict | None:
        return None

    def _load_optim_state(self, state: dict | None) -> None:
        pass

    # ---------------------------------------------------------------- shared pieces
    def step(self) -> dict[str, float]:
        """One (meta-)iteration; returns its metrics (reward, data_collected, success_rate,
        entropy, cause fractions, seconds, ...)."""
        t0 = time.perf_counter()
        rng = np.random.default_rng([self.tc.seed, self.iteration])
        metrics = self._step(rng)
        self.iteration += 1
        metrics["iteration"] = float(self.iteration)
        metrics["seconds"] = time.perf_counter() - t0
        return metrics

    def sample_tasks(self, rng: np.random.Generator) -> list[Task]:
        n, k = len(self.tasks), self.tc.meta_batch
        return [self.tasks[i] for i in rng.choice(n, size=k, replace=k > n)]

    def collect(self, tasks: Sequence[Task], params: Params, rng: np.random.Generator
                ) -> Rollout:
        """E fresh episodes of each task, policy copy k on task k, actions sampled."""
        B = len(tasks) * self.tc.episodes
        if B not in self._cores:  # one core per batch size, reused (same results, less work)
            self._cores[B] = Core(self.cfg, B)
        return rollout(self.cfg, tasks, params, self.tc.episodes, rng, intruders=self.intruders,
                       core=self._cores[B])

    def _remember(self, **items: Any) -> None:
        if self.record:
            self.last = items

    # ---------------------------------------------------------------- state
    def state_dict(self) -> dict:
        """Everything needed to resume bit-exactly (plain containers and tensors)."""
        return {"format": STATE_FORMAT, "algo": self.tc.algo, "iteration": self.iteration,
                "layout": self.spec.layout, "train_config": self.tc.to_dict(),
                "phi": {n: v.detach().clone() for n, v in self.phi.items()},
                "optimizer": copy.deepcopy(self._optim_state())}  # no aliasing of live state

    def load_state_dict(self, d: Mapping[str, Any]) -> None:
        if not isinstance(d, Mapping) or d.get("format") != STATE_FORMAT:
            raise ConfigError(f"not a learner state (format {STATE_FORMAT!r} expected)")
        if d["algo"] != self.tc.algo:
            raise ConfigError(f"learner state is for algo {d['algo']!r}, this learner is "
                              f"{self.tc.algo!r}")
        if d["layout"] != self.spec.layout:
            raise ConfigError(f"learner state was trained for observation layout "
                              f"{d['layout']!r}, this world has {self.spec.layout!r}")
        check_params(d["phi"], self.spec)
        iteration = int(d["iteration"])
        # the optimiser state first: it is the part that can still be refused (e.g. an SGD
        # run's state for an Adam meta-step), and a refused state must leave φ as it was
        self._load_optim_state(copy.deepcopy(d.get("optimizer")))
        with torch.no_grad():  # in place: persistent optimisers keep their references
            for n, v in self.phi.items():
                v.copy_(d["phi"][n])
        self.iteration = iteration

    def __repr__(self) -> str:
        return (f"{type(self).__name__}(algo={self.tc.algo!r}, iteration={self.iteration}, "
                f"tasks={len(self.tasks)})")


class MetaStep:
    """The outer update of FOMAML, MAML and Reptile: φ ← φ − lr·g ('sgd', the paper's) or
    Adam(lr) on g ('adam'), where g is the mean meta-gradient (Reptile: −mean(θ′ − φ))."""

    def __init__(self, phi: Params, kind: str, lr: float) -> None:
        self.phi, self.kind, self.lr = phi, kind, lr
        self.adam = torch.optim.Adam(list(phi.values()), lr=lr) if kind == "adam" else None

    @torch.no_grad()
    def __call__(self, grad: Params) -> None:
        if self.adam is None:
            for n, v in self.phi.items():
                v.sub_(self.lr * grad[n])
            return
        for n, v in self.phi.items():
            v.grad = grad[n].detach().clone()
        self.adam.step()
        for v in self.phi.values():
            v.grad = None

    def state_dict(self) -> dict | None:
        return None if self.adam is None else self.adam.state_dict()

    def load_state_dict(self, state: dict | None) -> None:
        if self.adam is not None:
            if state is None:
                raise ConfigError("learner state lacks the meta optimiser's (Adam) state")
            self.adam.load_state_dict(state)
