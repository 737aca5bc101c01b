"""The learning settings: the eq. (6) loss options, the training configuration and the list of
learners, as frozen, validated dataclasses (``uavswarm.config.Settings``).

This module imports no torch, so that reading a scenario (``scenarios.scenario``) stays light;
``agents.loss`` and ``agents.learners`` re-export what they use of it.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

from uavswarm.config import (
    FLOAT32_MAX,
    MAX_BATCH_TASKS,
    MAX_EPISODES,
    MAX_INTRUDERS,
    SEED_BOUNDS,
    WHY_FLOAT32,
    WHY_MEMORY,
    ConfigError,
    Settings,
    WorldConfig,
    check_value,
    setting,
)

ALGOS = ("fomaml", "joint", "joint-center", "vanilla", "maml", "reptile", "pursuit", "agents",
         "mappo", "ippo")
"""What ``TrainConfig.algo`` (and ``uavswarm train --algo``) accepts: the learners of
``agents.learners``, 'pursuit' (a collector and the intruders learning side by side,
``agents.learners.decentralised``), 'agents' (per-agent learners, one per group of the
scenario's ``[agents]`` table, ``agents.learners.groups``) and 'mappo' / 'ippo' (TorchRL's
multi-agent PPO with a centralised or a local critic, ``agents.learners.ppo``)."""
PPO_ALGOS = ("mappo", "ippo")
"""The learners of TorchRL's multi-agent PPO (``agents.learners.ppo``)."""
GROUP_ALGOS = ("fomaml", "maml", "reptile", "joint", "joint-center", "vanilla")
"""The learners that can drive a group of agents (``[agents]`` table, algo 'agents')."""
META_ALGOS = ("fomaml", "maml", "reptile")
"""The learners of intruders that meta-learn against a pool of collector policies (``[agents]
opponents``, ``agents.learners.intruders``): an initialisation adapted per opponent."""
OPTIMIZERS = ("sgd", "adam")
COLLISION_LABELS = ("collision", "collision_or_lost")
"""What the collision head may learn to predict (``LossConfig.collision_label``)."""
VALUE_BASELINES = ("none", "linear", "critic")
"""``LossConfig.value_baseline``'s choices."""
CRITIC_ALGOS = ("fomaml", "joint", "joint-center", "vanilla", "maml", "reptile", "agents")
"""The learners that train a centralised critic (``value_baseline = "critic"``): those whose
rollouts record the global state (not 'pursuit', whose learners are the world's agents)."""
MAX_WIDTH = 1024
"""Widest hidden layer: evaluation adapts one copy of the net per task, all at once (200 tasks
× 1024² weights, with their gradients and Adam's two moments, take about 3 GB; 4096 would take
50 GB)."""


@dataclass(frozen=True)
class LossConfig(Settings):
    """Options of the eq. (6) loss (``agents.loss``); ``LossConfig()`` is eq. (6) as the paper
    writes it."""

    TABLE = "loss"
    gamma: float = setting(0.9, ge=0, le=1)
    """Discount γ. Table I."""
    reward_to_go: bool = setting(False)
    """Discount γ^(i−t) from the current slot instead of the paper's γ^i from the start
    (docs/model.md §5)."""
    baseline: bool = setting(False)
    """Subtract the per-slot mean return over the task's episodes (variance reduction)."""
    normalize: bool = setting(False)
    """Standardise each task's weights over its flying slots (zero mean, unit deviation:
    advantage normalisation)."""
    entropy_coef: float = setting(0.0, ge=0, le=FLOAT32_MAX, why=WHY_FLOAT32)
    """Weight of the entropy bonus (0: the paper's loss, at most the largest float32); counters
    REINFORCE's early collapse."""
    value_baseline: str = setting("none", choices=VALUE_BASELINES)
    """'linear': subtract a per-task state-value estimate V(s_t), fitted on the batch itself by
    ridge regression of the reward-to-go returns on (s, s², t/T, (t/T)², (t/T)³, 1) (the
    linear feature baseline of MAML's and ProMP's code); 'critic': subtract V(s_t, o_t) of a
    centralised critic, a small net fed by the world's global state (the env's ``state()``)
    and the agent's own observation, trained beside the policy on the training rollouts
    (``agents.critic``; centralised training, decentralised execution: the critic exists in
    training only, and adaptation and evaluation never read it or the state); both need
    ``reward_to_go`` and exclude ``baseline``. 'none': the paper's (no state-dependent
    baseline).  The critic is whoever sets the batch's ``Rollout.values``: the collectors'
    centralised critic (``agents.critic``) or the intruder team's
    (``agents.learners.adversary``)."""
    gae_lambda: float = setting(1.0, ge=0, le=1)
    """λ of generalised advantage estimation on V (linear or critic): the weight of slot t is
    Σ_l (γλ)^l δ_{t+l}, δ_t = r_t + γV(s_{t+1}) − V(s_t) (V = 0 after the last slot: every
    ending is a termination). 1: the reward-to-go minus V; below 1 needs a
    ``value_baseline``."""
    collision_coef: float = setting(0.0, ge=0, le=FLOAT32_MAX, why=WHY_FLOAT32)
    """Weight of the collision head's supervised term, ``collision_coef ×`` the binary
    cross-entropy of the taken action's collision logit against "this slot ended the episode
    in a collision", over the flown slots (``agents.loss.collision_loss``, docs/model.md §5).
    0: no such term (the paper's loss); above 0 needs ``[train] collision_hidden`` > 0.
    The head's only training signal; REINFORCE never reaches the head.  Its scale matters for
    SGD steps only (Adam's steps are scale-free, and the head gets no other gradient)."""
    collision_slots: str = setting("flown", choices=("flown", "encounter"))
    """The slots the collision head's term averages over: 'flown' (every flown slot: the head
    also learns that an empty sky is safe) or 'encounter' (only those whose observation shows
    another UAV)."""
    collision_label: str = setting("collision", choices=COLLISION_LABELS)
    """What the collision head learns to predict per action (``agents.loss.collision_labels``):
    'collision' (the slot ends the episode in a collision) or 'collision_or_lost' (in a
    collision or by leaving the area: both end the episode with a −50 penalty, so the safety
    layer, and its hard mask, never trade a collision for a flight out of the area)."""

    def check(self) -> None:
        if self.value_baseline != "none" and not self.reward_to_go:
            raise ConfigError(f"value_baseline = {self.value_baseline!r} needs reward_to_go = "
                              f"true (a state value is a return from the current slot)")
        if self.value_baseline != "none" and self.baseline:
            raise ConfigError(f"value_baseline = {self.value_baseline!r} replaces the per-slot "
                              f"baseline: set baseline = false")
        if self.gae_lambda < 1 and self.value_baseline == "none":
            raise ConfigError(f"gae_lambda = {self.gae_lambda!r} needs a value estimate: set "
                              f"value_baseline = \"linear\" (or \"critic\")")


@dataclass(frozen=True)
class TrainConfig(Settings):
    """Learning settings (paper Table I, docs/model.md §5).

    ``TrainConfig()`` is the paper's FOMAML."""

    TABLE = "train"
    RENAMED = {"train_intruders": "train_intruder_count"}
    algo: str = setting("fomaml", choices=ALGOS)
    """One of ``ALGOS``: 'fomaml' (Algorithm 1), 'joint' (Algorithm 2), 'joint-center' (joint
    learning in a world whose observation holds the cluster centre), 'vanilla' (REINFORCE on
    Task I), 'maml' (exact second-order MAML, SGD inner steps), 'reptile', 'pursuit', 'agents'."""
    meta_batch: int = setting(20, ge=1, le=MAX_BATCH_TASKS, why=WHY_MEMORY)
    """K, tasks per meta-iteration (drawn without replacement from the training set, with
    replacement when the set is smaller than K), at most ``MAX_BATCH_TASKS`` (10 000).
    Table I."""
    inner_updates: int = setting(20, ge=1)
    """I: the first I−1 inner updates give θ_i, the I-th gradient is the task's meta-gradient
    (Reptile: I updates give θ′_i). Table I."""
    episodes: int = setting(20, ge=1, le=MAX_EPISODES, why=WHY_MEMORY)
    """Episodes averaged per gradient (every inner, joint, vanilla and adaptation update), at
    most ``MAX_EPISODES`` (1000). §V.A."""
    inner_lr: float = setting(0.02, ge=0, le=FLOAT32_MAX, why=WHY_FLOAT32)
    """α, the inner (adaptation) learning rate: Adam for FOMAML and Reptile, SGD for MAML.
    Every learning rate is at most the largest float32 (3.4e38)."""
    meta_lr: float = setting(0.03, ge=0, le=FLOAT32_MAX, why=WHY_FLOAT32)
    """β, the meta learning rate (FOMAML, MAML). Table I."""
    meta_optimizer: str = setting("sgd", choices=OPTIMIZERS)
    """'sgd': the paper's φ ← φ − β·mean g; 'adam': Adam(β) on the mean meta-gradient."""
    meta_gradient: str = setting("last", choices=("last", "all", "first+last"))
    """FOMAML's task gradient: 'last' (the paper's g_i = ∇L(θ_i) on D′ after the I − 1 inner
    steps) or 'all' (the first-order multi-step loss of MAML++, Antoniou et al. 2019: the mean
    of the I gradients taken along the inner loop, at φ = θ_i^0, θ_i^1, …, θ_i^(I−1)) or
    'first+last' (g_i + the gradient at φ on the first inner batch: L(φ) + L(θ_i), first order).
    With ``inner_updates`` = 1 there is no inner batch (θ_i = φ): all three are then 'last'."""
    meta_steps: str = setting("mean", choices=("mean", "per_task"))
    """FOMAML's meta-step: 'mean' (one step on the mean of the K task gradients, Algorithm 1) or
    'per_task' (K successive steps of the meta-optimiser, one per task gradient)."""
    joint_lr: float = setting(1e-5, ge=0, le=FLOAT32_MAX, why=WHY_FLOAT32)
    """α2, joint learning's learning rate. Table I."""
    joint_optimizer: str = setting("adam", choices=OPTIMIZERS)
    """Joint learning's optimiser: 'adam' (default: measured to learn faster than SGD at
    α2 = 1e-5, see ``agents.learners.joint``) or 'sgd' (Algorithm 2 literally)."""
    joint_mode: str = setting("batched", choices=("batched", "sequential"))
    """'batched': one rollout of all K tasks with the current φ, then the K per-task updates in
    turn (measured 8× faster, learning alike); 'sequential': Algorithm 2 literally, a fresh
    rollout of each task with the φ of the moment (see ``agents.learners.joint``)."""
    vanilla_lr: float = setting(0.02, ge=0, le=FLOAT32_MAX, why=WHY_FLOAT32)
    """Vanilla DRL's Adam learning rate. **Assumed** (the paper's α)."""
    reptile_lr: float = setting(0.1, ge=0, le=FLOAT32_MAX, why=WHY_FLOAT32)
    """ε, Reptile's step φ ← φ + ε·mean(θ′_i − φ). **Assumed**."""
    loss: LossConfig = setting(LossConfig())
    """The eq. (6) loss of every update of training (``[train.loss]`` in a scenario)."""
    hidden: tuple[int, ...] = setting((50, 20), ge=1, le=MAX_WIDTH, why=WHY_MEMORY)
    """Hidden layer sizes of the policy, two of them (the paper's net), each at most
    ``MAX_WIDTH`` (1024). §V.A."""
    seed: int = setting(0, **SEED_BOUNDS)
    """Seeds φ_0 and every iteration's randomness; at most ``uavswarm.config.MAX_SEED``
    (2^63 − 1)."""
    train_intruder_count: int = setting(-1, ge=-1, le=MAX_INTRUDERS, why=WHY_MEMORY)
    """How many intruders the *training world* holds (−1: the scenario's ``[world]
    intruders``).  The training world is the world the learner trains in, changed by the
    ``train_*`` keys only (this one, ``train_intruder_step``, ``train_collision_scale``,
    ``train_proximity_penalty``); validation, adaptation and evaluation always play the
    scenario's world.  More intruders there is a curriculum of denser traffic, so that
    collisions, and what avoids them, come up more often in training.  Not for 'pursuit' and
    'agents' (their agents are the world's)."""
    train_collision_scale: float = setting(1.0, ge=0, le=1000)
    """Factor on ``[world] collision_penalty`` in the world the learner trains in (1: the
    scenario's; validation, adaptation and evaluation always play the scenario's world): a
    louder collision signal in training only."""
    train_intruder_step: float = setting(0.0, ge=0, le=1e9)
    """``[world] intruder_step`` (metres per slot) in the world the learner trains in (0: the
    scenario's; validation, adaptation and evaluation always play the scenario's world): faster
    traffic in training, so that the collector meets closing speeds beyond the evaluation's.
    At most the area's side (checked with the world)."""
    train_proximity_penalty: float = setting(0.0, ge=0, le=1e6)
    """``[world] proximity_penalty`` in the world the learner trains in (0: the scenario's):
    a dense penalty for flying within ``[world] proximity_margin`` of another UAV, in training
    only (validation, adaptation and evaluation keep the scenario's reward)."""
    collision_hidden: int = setting(0, ge=0, le=MAX_WIDTH, why=WHY_MEMORY)
    """Hidden units of the collector policy's collision head (0: none, the paper's net): a
    learned safety layer, ``obs → collision_hidden → n_actions`` collision logits c that
    lower the action logits to ``h − collision_beta·softplus(c)`` (``agents.policy``,
    docs/model.md §5), trained by ``[train.loss] collision_coef`` only (with 'agents': every
    collector group's policy has its own head).  Not for 'pursuit'."""
    train_team_reward: float = setting(0.0, ge=0, le=1)
    """``[world] team_reward`` w in the world the learner trains in (0: the scenario's): each
    collector is also rewarded for w times the other collectors' data (a team reward,
    docs/model.md §3), in training only (validation, adaptation and evaluation keep each
    collector's own reward).  Needs a world of two collectors or more."""
    critic_hidden: int = setting(64, ge=1, le=MAX_WIDTH, why=WHY_MEMORY)
    """Width of the two hidden layers of the centralised critic (``[train.loss]
    value_baseline = "critic"``, ``agents.critic``); read only with that baseline."""
    critic_lr: float = setting(1e-3, gt=0, le=FLOAT32_MAX, why=WHY_FLOAT32)
    """Adam learning rate of the centralised critic."""
    critic_steps: int = setting(4, ge=1, le=1000)
    """Adam steps of the centralised critic on every batch of training episodes (after its
    values for that batch were taken: the policy's baseline never saw the batch)."""
    ppo_envs: int = setting(200, ge=1, le=MAX_BATCH_TASKS, why=WHY_MEMORY)
    """'mappo' / 'ippo': rows of the core played per PPO iteration (each a training task drawn
    uniformly), at most 10 000."""
    ppo_steps: int = setting(50, ge=1, le=10_000)
    """'mappo' / 'ippo': slots played per row and iteration (a row whose collectors have all
    ended starts a new episode of its task); ``ppo_envs × ppo_steps`` row-slots per iteration."""
    ppo_epochs: int = setting(10, ge=1, le=1000)
    """'mappo' / 'ippo': passes over an iteration's experience."""
    ppo_minibatch: int = setting(1000, ge=1, le=10_000_000)
    """'mappo' / 'ippo': row-slots per minibatch."""
    ppo_lr: float = setting(3e-4, gt=0, le=FLOAT32_MAX, why=WHY_FLOAT32)
    """'mappo' / 'ippo': Adam's learning rate (TorchRL's multi-agent PPO tutorial's)."""
    ppo_clip: float = setting(0.2, gt=0, le=10)
    """'mappo' / 'ippo': the PPO ratio clip ε."""
    ppo_lambda: float = setting(0.9, ge=0, le=1)
    """'mappo' / 'ippo': λ of the generalised advantages (γ is ``[train.loss] gamma``)."""
    ppo_entropy: float = setting(1e-4, ge=0, le=FLOAT32_MAX, why=WHY_FLOAT32)
    """'mappo' / 'ippo': the entropy bonus's weight."""
    ppo_max_grad_norm: float = setting(1.0, gt=0, le=FLOAT32_MAX, why=WHY_FLOAT32)
    """'mappo' / 'ippo': the gradient's norm is clipped to this."""
    init_checkpoint: str = setting("")
    """A ``checkpoint.pt`` whose collector φ every collector policy of the learner starts from
    instead of a fresh initialisation (empty: a fresh one): a curriculum, e.g. every collector
    of a team starting from a one-collector run's φ.  Its observation layout and net must be
    this learner's (a one-collector world and a two-collector one share the collector's
    layout); a path is read as given (relative to the working folder)."""
    collision_beta: float = setting(1.0, ge=0, le=1e6)
    """β of the collision head: how far an action predicted to collide is pushed down
    (β·softplus(c) = −β·log(1 − P(collision)) off its logit).  Read only with
    ``collision_hidden`` > 0; kept in the policy's spec and checkpoint."""

    def check(self) -> None:
        if self.train_intruder_count >= 0 and self.algo in ("pursuit", "agents"):
            raise ConfigError(f"train_intruder_count = {self.train_intruder_count} is not for algo "
                              f"{self.algo!r}: its agents are the world's (use -1)")
        self._check_collision_head()
        if self.algo in PPO_ALGOS and (self.collision_hidden or self.init_checkpoint):
            raise ConfigError(f"algo {self.algo!r} trains TorchRL's actor from scratch: no "
                              f"collision_hidden, no init_checkpoint")
        if self.loss.value_baseline == "critic" and self.algo not in CRITIC_ALGOS:
            raise ConfigError(f"value_baseline = 'critic' is not for algo {self.algo!r}: its "
                              f"rollouts record no global state (state()) to feed the critic; "
                              f"use one of {', '.join(CRITIC_ALGOS)}")
        if len(self.hidden) != 2:
            raise ConfigError(f"hidden must be two positive integers (the paper's net), "
                              f"got {self.hidden!r}")

    def check_world(self, cfg: WorldConfig) -> None:
        """Refuse settings that cannot work in world ``cfg``: a faster training traffic than
        the area holds (``train_intruder_step`` > ``area_size``) and a collision head that
        could never see a collision (no intruders in the training world while the head
        learns collisions only), each naming the value."""
        if self.train_intruder_step > cfg.area_size:
            raise ConfigError(f"train_intruder_step must be <= area_size ({cfg.area_size}), "
                              f"got {self.train_intruder_step!r}")
        n = cfg.intruders if self.train_intruder_count < 0 else self.train_intruder_count
        if self.collision_hidden and n == 0 and self.loss.collision_label == "collision":
            raise ConfigError(f"collision_hidden = {self.collision_hidden} needs intruders in "
                              f"the training world (intruders = {cfg.intruders}, "
                              f"train_intruder_count = {self.train_intruder_count}: none to "
                              f"collide with)")

    def _check_collision_head(self) -> None:
        coef = self.loss.collision_coef
        if self.collision_hidden and self.algo == "pursuit":
            raise ConfigError(f"collision_hidden = {self.collision_hidden} is not for algo "
                              f"{self.algo!r} (a head of the single collector policy)")
        if coef > 0 and not self.collision_hidden:
            raise ConfigError(f"loss.collision_coef = {coef!r} needs a collision head: set "
                              f"collision_hidden > 0")
        if self.collision_hidden and coef == 0:
            raise ConfigError(f"collision_hidden = {self.collision_hidden} needs "
                              f"loss.collision_coef > 0 (the head's only training signal)")


THREADS_ENV = "UAVSWARM_THREADS"
"""The environment variable that sets ``ThreadsConfig.threads`` where ``--threads`` is not given."""
MAX_THREADS = 1024


@dataclass(frozen=True)
class ThreadsConfig(Settings):
    """How many threads torch uses in a ``uavswarm`` command (training, adaptation,
    evaluation): ``uavswarm ... --threads N``, else the environment variable
    ``UAVSWARM_THREADS``, else 0: torch's own default (one thread per core).

    The thread count is part of a run: torch splits its sums per thread, so one and two
    threads train to different last bits, and at the paper's sizes the difference grows over
    the iterations.  A training run records its count in its checkpoint and ``--resume``
    continues on it (``scenarios.train``); a resume asked for on another count is refused.
    The core's compiled kernels are single-threaded (``uavswarm._kernels``), so torch's is
    the only thread count."""

    TABLE = "threads"
    threads: int = setting(0, ge=0, le=MAX_THREADS, why="more threads than any machine has")
    """torch's intra-op threads (``torch.set_num_threads``); 0 leaves torch's count as it is."""


def check_training_world(cfg: WorldConfig, tc: TrainConfig) -> WorldConfig:
    """The world a learner of ``tc`` trains in: ``cfg`` with ``tc``'s training-only changes
    (``train_intruder_count``, ``train_collision_scale``, ``train_proximity_penalty``,
    ``train_team_reward``, ``train_intruder_step``), validated like any world (a
    ``ConfigError`` names the value, e.g. a team reward in a one-collector world; and
    ``TrainConfig.check_world``'s refusals)."""
    tc.check_world(cfg)
    changes: dict = {}
    if tc.train_proximity_penalty > 0:
        changes["proximity_penalty"] = tc.train_proximity_penalty
    if tc.train_intruder_count >= 0:
        changes["intruders"] = tc.train_intruder_count
    if tc.train_intruder_step > 0:
        changes["intruder_step"] = tc.train_intruder_step
    if tc.train_collision_scale != 1:
        changes["collision_penalty"] = cfg.collision_penalty * tc.train_collision_scale
    if tc.train_team_reward > 0:
        if cfg.collectors < 2:
            raise ConfigError(f"train_team_reward = {tc.train_team_reward!r} rewards a "
                              f"collector for the other collectors' data, and [world] "
                              f"collectors = {cfg.collectors}: give the world two or more, or "
                              f"train_team_reward = 0")
        changes["team_reward"] = tc.train_team_reward
    return cfg.replace(**changes) if changes else cfg


def requested_threads(option: int | None) -> tuple[str, int] | None:
    """The thread count asked for, and where: ``("--threads", n)`` from ``option``, else
    ``(THREADS_ENV, n)`` from the environment variable; None when neither asks (or asks 0:
    torch's own count).  A bad value is a ``ConfigError`` naming the option or the variable."""
    name, value = "--threads", option
    if value is None and os.environ.get(THREADS_ENV, "").strip():
        name, value = THREADS_ENV, os.environ[THREADS_ENV].strip()
        try:
            value = int(value)
        except ValueError:
            raise ConfigError(f"{THREADS_ENV} must be an integer, got {value!r}") from None
    if value is None:
        return None
    n = check_value(name, value, ThreadsConfig.rules("threads"))
    return (name, n) if n else None


@contextmanager
def torch_threads(n: int) -> Iterator[None]:
    """torch on ``n`` threads inside, its previous count restored after."""
    import torch
    before = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def known_train_keys() -> tuple[str, ...]:
    """The ``TrainConfig`` fields (the keys of ``TrainConfig.from_dict``)."""
    return TrainConfig.known_keys()


__all__ = ["ALGOS", "COLLISION_LABELS", "CRITIC_ALGOS", "GROUP_ALGOS", "META_ALGOS", "MAX_THREADS",
           "MAX_WIDTH", "PPO_ALGOS", "THREADS_ENV", "VALUE_BASELINES", "LossConfig",
           "ThreadsConfig", "TrainConfig", "check_training_world", "known_train_keys",
           "requested_threads", "torch_threads"]

