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
from collections.abc import Callable, Generator, Mapping, Sequence
from typing import Any, Protocol

import numpy as np
import torch

from uavswarm.config import ConfigError, WorldConfig
from uavswarm.core import Core
from uavswarm.tasks import Task

from ..config import ALGOS as ALGOS  # re-exported: the settings live in agents.config
from ..config import TrainConfig, check_training_world
from ..config import known_train_keys as known_train_keys
from ..critic import Critic
from ..loss import LossConfig, reinforce_loss
from ..policy import (
    Params,
    PolicySpec,
    check_params,
    init_params,
    leaf,
    n_copies,
    repeat_params,
)
from ..rollout import IntruderPolicies, Rollout, rollout

STATE_FORMAT = "uavswarm-learner/1"
CRITIC_STREAM = 0x43524954
"""The child stream of a learner's seed that draws its centralised critic's initial weights."""

Request = tuple[list[Task], Params]
"""What a plan asks to play next: the tasks and the stacked parameters (K copies or one)."""
Plan = Generator[Request, Rollout, dict[str, float]]
"""One iteration of a learner as a generator: it yields a ``Request`` for every batch of
experience it needs, is sent that batch (its own agents' experience only) and returns the
iteration's metrics.  The plan never draws randomness itself: the one who plays it does
(``drive``), so one plan or several side by side consume a generator alike."""


def _advance(plan: Plan, batch: Rollout | None) -> tuple[Request | None, dict | None]:
    """The plan's next request, or ``(None, its metrics)`` when it has ended."""
    try:
        return (next(plan) if batch is None else plan.send(batch)), None
    except StopIteration as stop:
        return None, stop.value


def drive(plans: Sequence[Plan], play: Callable[[list[Request | None]], list[Rollout | None]]
          ) -> list[dict[str, float]]:
    """Run ``plans`` in lockstep and return their metrics: every round, ``play`` gets every
    plan's request (``None`` for a plan that has ended) and returns each plan's experience
    (one rollout for all of them: the several-group learners play every group's request in
    the same batched pass).  One plan alone is one learner's iteration."""
    state = [_advance(p, None) for p in plans]
    while any(req is not None for req, _ in state):
        batches = play([req for req, _ in state])
        state = [(_advance(p, b) if req is not None else (None, done))
                 for p, b, (req, done) in zip(plans, batches, state)]
    return [done for _, done in state]


def training_world(cfg: WorldConfig, tc: TrainConfig) -> WorldConfig:
    """The world a learner trains in: ``cfg`` with ``tc``'s curriculum applied (denser traffic,
    ``train_intruder_count``; faster traffic, ``train_intruder_step``; a louder collision
    penalty, ``train_collision_scale``; a dense proximity penalty, ``train_proximity_penalty``;
    a team reward, ``train_team_reward``): ``agents.config.check_training_world``."""
    return check_training_world(cfg, tc)


def free_intruder_policies(intruder_policies: IntruderPolicies,
                           learned: Mapping[int, Any], n: int) -> IntruderPolicies:
    """The given intruder policies (one ``Policy`` for every intruder, or ``{index: Policy}``)
    restricted to the ``n`` intruders that no group learns (``learned``'s indices), so that
    a learner's groups and its fixed intruder policies never name one intruder twice."""
    if intruder_policies is None or not learned:
        return intruder_policies
    if not isinstance(intruder_policies, Mapping):
        intruder_policies = {i: intruder_policies for i in range(n)}
    return {i: p for i, p in intruder_policies.items() if i not in learned} or None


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


class Optimiser(Protocol):
    """What a learner's persistent optimiser offers: a ``torch.optim.Optimizer`` or a
    ``MetaStep``.  Its state is saved with the learner's and restored on resumption."""

    def state_dict(self) -> dict | None: ...

    def load_state_dict(self, state: dict | None) -> None: ...


class LearnerBase:
    """What every learner shares, single-policy or several side by side: the training tasks,
    the iteration count and each iteration's randomness (module docstring), task sampling and
    the frame of ``step()``.

    Class attributes a learner sets to say what it trains on (read by ``scenarios.train``):

    - ``task_set``: the scenario's task set (``scenarios.scenario.TASK_SETS``) it is given;
    - ``n_tasks``: how many of the given tasks it keeps (``None``: all of them).

    Attributes:
        cfg: the world it plays.
        tc: its ``TrainConfig``; ``loss_cfg`` its eq. (6) options.
        tasks: the training tasks kept.
        intruder_policies: the intruders' fixed policies (``rollout``'s ``intruder_policies``;
            ``None``: the random walk).
        iteration: completed steps.
        record: keep the last step's intermediate results in ``self.last`` (tests, debugging).
    """

    task_set = "train"
    n_tasks: int | None = None

    def __init__(self, cfg: WorldConfig, train_tasks: Sequence[Task], tc: TrainConfig,
                 intruder_policies: IntruderPolicies = None) -> None:
        cfg = training_world(cfg, tc)
        self.cfg, self.tc, self.intruder_policies = cfg, tc, intruder_policies
        self.tasks = list(train_tasks)[:self.n_tasks]
        if not self.tasks:
            raise ConfigError("a learner needs at least one training task")
        for t in self.tasks:
            t.check_fits(cfg)
        self.loss_cfg = tc.loss
        self.iteration = 0
        self.record = False
        self.last: dict[str, Any] = {}

    def _step(self, rng: np.random.Generator) -> dict[str, float]:
        """One iteration's work, every random draw from ``rng``; returns its metrics."""
        raise NotImplementedError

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
        """K = ``meta_batch`` tasks, without replacement unless there are fewer than K."""
        n, k = len(self.tasks), self.tc.meta_batch
        return [self.tasks[i] for i in rng.choice(n, size=k, replace=k > n)]

    def _remember(self, **items: Any) -> None:
        if self.record:
            self.last = items

    def extra_policies(self) -> dict[str, tuple[PolicySpec, Params, dict]]:
        """Policies other than ``phi`` that a run saves beside its checkpoint:
        ``{file name: (spec, params, meta entries)}`` (none by default)."""
        return {}

    def state_dict(self) -> dict:
        raise NotImplementedError

    def load_state_dict(self, d: Mapping[str, Any]) -> None:
        raise NotImplementedError

    def __repr__(self) -> str:
        return (f"{type(self).__name__}(algo={self.tc.algo!r}, iteration={self.iteration}, "
                f"tasks={len(self.tasks)})")


class Learner(LearnerBase):
    """Base of the single-policy learners: one ``step()`` is one meta-iteration (or one
    iteration) that updates ``phi``.

    A subclass implements ``_step`` and creates its persistent optimiser in ``_setup``; the
    optimiser it returns there is saved and restored with the learner's state.

    Attributes (besides ``LearnerBase``'s):
        cfg: the world it plays (``knows_center`` set for joint-center).
        spec: the policy's ``PolicySpec``.
        phi: K = 1 parameters: the initialisation (FOMAML, MAML, Reptile), the global model
            (joint learning) or the task model (vanilla DRL).
        optimiser: what ``_setup`` returned (``None``: no state to keep).
    """

    def __init__(self, cfg: WorldConfig, train_tasks: Sequence[Task], tc: TrainConfig,
                 intruder_policies: IntruderPolicies = None, *,
                 spec: PolicySpec | None = None, init_seed: int | None = None,
                 critic: bool = True) -> None:
        super().__init__(cfg, train_tasks, tc, intruder_policies)
        self.spec = spec or PolicySpec.for_collector(self.cfg, tc.hidden, tc.collision_hidden,
                                                     tc.collision_beta)
        self.phi: Params = init_params(self.spec, 1,
                                       seed=tc.seed if init_seed is None else init_seed)
        if tc.init_checkpoint:  # a curriculum: start from a trained collector φ
            self.phi = starting_phi(tc.init_checkpoint, self.spec)
        self._cores: dict[int, Core] = {}
        self.optimiser = self._setup()
        self.critic = None if not critic or tc.loss.value_baseline != "critic" else Critic(
            self.cfg, self.spec.obs_dim, tc.critic_hidden, tc.critic_lr, tc.critic_steps,
            seed=np.random.SeedSequence([tc.seed if init_seed is None else init_seed,
                                         CRITIC_STREAM]).generate_state(1)[0])

    def with_values(self, batch: Rollout, agents: Sequence[int] | None = None) -> Rollout:
        """``batch`` with its centralised critic's values (``Rollout.values``), the critic then
        fitted on it (``agents.critic``); unchanged without a critic.  ``agents``: the world's
        collector index of each row's agent, agent-minor (default: every collector)."""
        if self.critic is None:
            return batch
        agents = list(range(self.cfg.collectors)) if agents is None else list(agents)
        batch.values = self.critic.values(batch, agents)
        self.critic.fit(batch, agents, self.loss_cfg.gamma)
        return batch

    def draw_tasks(self, rng: np.random.Generator) -> list[Task]:
        """The iteration's tasks, drawn before its first rollout: K sampled ones (vanilla DRL:
        its own task)."""
        return self.sample_tasks(rng)

    def _plan(self, tasks: list[Task]) -> Plan:
        """One iteration on ``tasks`` as a ``Plan`` (the algorithm's own module docstring)."""
        raise NotImplementedError

    def _step(self, rng: np.random.Generator) -> dict[str, float]:
        tasks = self.draw_tasks(rng)
        (metrics,) = drive([self._plan(tasks)], lambda reqs: [self.collect(*reqs[0], rng)])
        return metrics

    def _setup(self) -> Optimiser | None:
        """Create the persistent optimiser (called once, after ``phi`` exists) and return it."""
        return None

    def _optimise_phi(self, cls: type[torch.optim.Optimizer], lr: float
                      ) -> torch.optim.Optimizer:
        """``cls(lr)`` over φ itself, made to require gradients: the persistent optimiser of the
        learners that descend on φ directly (joint learning, vanilla DRL)."""
        for v in self.phi.values():
            v.requires_grad_(True)
        return cls(list(self.phi.values()), lr=lr)

    def collect(self, tasks: Sequence[Task], params: Params, rng: np.random.Generator
                ) -> Rollout:
        """E fresh episodes of each task, policy copy k on task k, actions sampled."""
        B = len(tasks) * self.tc.episodes
        if B not in self._cores:  # one core per batch size, reused (same results, less work)
            self._cores[B] = Core(self.cfg, B)
        return self.with_values(rollout(self.cfg, tasks, params, self.tc.episodes, rng,
                                        intruder_policies=self.intruder_policies,
                                        core=self._cores[B],
                                        record_state=self.critic is not None))

    # ---------------------------------------------------------------- state
    def state_dict(self) -> dict:
        """Everything needed to resume bit-exactly (plain containers and tensors)."""
        optim = None if self.optimiser is None else self.optimiser.state_dict()
        d = {"format": STATE_FORMAT, "algo": self.tc.algo, "iteration": self.iteration,
             "layout": self.spec.layout, "train_config": self.tc.to_dict(),
             "phi": {n: v.detach().clone() for n, v in self.phi.items()},
             "optimizer": copy.deepcopy(optim)}  # no aliasing of live state
        if self.critic is not None:
            d["critic"] = self.critic.state_dict()
        return d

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
        if self.critic is not None:
            self.critic.check_state(d.get("critic"))
        iteration = int(d["iteration"])
        # the optimiser state first: it is the part that can still be refused (e.g. an SGD
        # run's state for an Adam meta-step), and a refused state must leave φ as it was
        if self.optimiser is not None:
            self.optimiser.load_state_dict(copy.deepcopy(d.get("optimizer")))
        if self.critic is not None:
            self.critic.load_state_dict(d.get("critic"))
        with torch.no_grad():  # in place: persistent optimisers keep their references
            for n, v in self.phi.items():
                v.copy_(d["phi"][n])
        self.iteration = iteration


def starting_phi(path: str, spec: PolicySpec) -> Params:
    """The φ (one copy) of the collector checkpoint ``path`` (``[train] init_checkpoint``),
    refused (``CheckpointError``, one line) unless its policy is one of ``spec`` (the same
    observation layout, net and collision head)."""
    from ..checkpoint import CheckpointError, load_checkpoint
    ck = load_checkpoint(path, spec.layout)
    if ck.spec != spec:
        raise CheckpointError(f"init_checkpoint {path} holds a policy {ck.spec.to_dict()}; "
                              f"this learner's is {spec.to_dict()}")
    p = ck.params if n_copies(ck.params) == 1 else {n: v[:1] for n, v in ck.params.items()}
    return {n: v.detach().clone() for n, v in p.items()}


class MetaStep:
    """The outer update of FOMAML, MAML and Reptile: φ ← φ − lr·g ('sgd', the paper's) or
    Adam(lr) on g ('adam'), where g is the mean meta-gradient (Reptile: −mean(θ′ − φ))."""

    def __init__(self, phi: Params, kind: str, lr: float) -> None:
        self.phi, self.kind, self.lr = phi, kind, lr
        # foreach: the same arithmetic on the six tensors per call (the same values as the
        # per-tensor loop, tested), fewer dispatches: ``meta_steps = "per_task"`` steps K
        # times per meta-iteration
        self.adam = torch.optim.Adam(list(phi.values()), lr=lr, foreach=True) \
            if kind == "adam" else None

    @torch.no_grad()
    def __call__(self, grad: Params) -> None:
        if self.adam is None:
            for n, v in self.phi.items():
                v.sub_(self.lr * grad[n])
            return
        for n, v in self.phi.items():
            v.grad = grad[n].detach()  # Adam only reads it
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
            for group in self.adam.param_groups:  # a state saved without it says foreach=None
                group["foreach"] = True


class MetaLearner(Learner):
    """Base of FOMAML, MAML and Reptile: a ``MetaStep`` of ``meta_optimizer`` at ``meta_lr()``
    (``self.meta``) is the outer update of φ."""

    def meta_lr(self) -> float:
        """The meta-step's learning rate: β (``meta_lr``)."""
        return self.tc.meta_lr

    def _setup(self) -> MetaStep:
        self.meta = MetaStep(self.phi, self.tc.meta_optimizer, self.meta_lr())
        return self.meta

    def _inner_loop_start(self, tasks: list[Task]) -> tuple[Params, torch.optim.Adam]:
        """The start of a first-order meta-iteration on the K drawn tasks: θ_i = φ for every
        task (stacked leaves [K, ...]) and a fresh Adam(α = ``inner_lr``) over them (its
        ``foreach`` form: the same arithmetic on all six tensors per call, fewer dispatches;
        never saved, so no state format changes)."""
        theta = leaf(repeat_params(self.phi, len(tasks)))
        return theta, torch.optim.Adam(list(theta.values()), lr=self.tc.inner_lr, foreach=True)
