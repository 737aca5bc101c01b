"""The tables of a scenario file that are neither the world nor the learner: ``[tasks]``, the
run's keys of ``[train]``, ``[eval]`` and ``[study]``, as frozen dataclasses validated field by
field (``uavswarm.config.setting``) on construction."""

from __future__ import annotations

from dataclasses import dataclass

from uavswarm.config import COLLISION_CHECKS, ConfigError, Settings, setting

TASK_SETS = ("train", "validation", "eval", "figure")
"""Task sets of a scenario, each drawn from its own child stream of ``[tasks] seed``; ``figure``
holds Task I and Task II of Figs. 3–4."""
COLLECTORS = ("straight", "random", "avoider", "oracle")
INTRUDER_POLICIES = ("random_walk", "pursuer", "learned")
ADAPT_LOSSES = ("train", "paper")


@dataclass(frozen=True)
class TasksConfig(Settings):
    """``[tasks]``: how many tasks each set holds, and the seed every set derives from."""

    TABLE = "[tasks]"
    n_train: int = setting(100, ge=1)
    """Training tasks: meta-DRL and joint learning draw each iteration's K tasks from them
    (vanilla DRL trains on Task I alone). §V.A"""
    n_validation: int = setting(50, ge=1)
    """Unseen tasks of the validation curve (Fig. 2). §V.B"""
    n_eval: int = setting(200, ge=1)
    """Newly generated tasks of Table II. §V.B"""
    seed: int = setting(0, ge=0)
    """Seed of every task set (train, validation, eval, Task I/II), independent streams."""


@dataclass(frozen=True)
class RunConfig(Settings):
    """The ``[train]`` keys that belong to the run, not to the learner."""

    TABLE = "[train]"
    iterations: int = setting(1000, ge=1)
    """Meta-iterations (steps of the learner) of every method but vanilla DRL; ``uavswarm train
    --iterations`` overrides it. **Assumed** (Fig. 2 does not state its length)."""
    vanilla_iterations: int = setting(500, ge=1)
    """Updates of vanilla DRL on Task I ("until convergence"). **Assumed**."""
    checkpoint_every: int = setting(50, ge=1)
    """Iterations between checkpoints (one is also written at the end and on Ctrl-C)."""
    validate_every: int = setting(100, ge=1)
    """Iterations between validations (Fig. 2: every 100). Validation also runs at 0 and last."""
    validation_updates: int = setting(20, ge=0)
    """Adaptation updates of φ on each validation task (Fig. 2: 20)."""
    validation_episodes: int = setting(20, ge=1)
    """Episodes per validation update."""
    validation_lr: float = setting(0.02, ge=0)
    """Adaptation learning rate of the validation (α)."""

    def iterations_for(self, algo: str) -> int:
        return self.vanilla_iterations if algo == "vanilla" else self.iterations


@dataclass(frozen=True)
class EvalConfig(Settings):
    """``[eval]``: the Table II protocol (docs/model.md §5).

    Per unseen task, adapt ``updates`` updates of ``episodes`` episodes from the
    initialisation, then measure ``eval_episodes`` fresh ones."""

    TABLE = "[eval]"
    updates: int = setting(20, ge=0)
    """Adaptation updates of φ per unseen task (Table II: 20); the "no update" rows of Table II
    use 0, whatever this says. docs/model.md §5"""
    episodes: int = setting(20, ge=1)
    """Episodes per adaptation update. §V.A"""
    lr: float = setting(0.02, ge=0)
    """α, the adaptation learning rate (Adam)."""
    eval_episodes: int = setting(20, ge=1)
    """Fresh episodes measured per task after adaptation. **Assumed**."""
    greedy: bool = setting(True)
    """Measure with the most probable action (§III.E); false samples from the policy."""
    seed: int = setting(0, ge=0)
    """Seed of the adaptation and measurement episodes."""
    adapt_loss: str = setting("train", choices=ADAPT_LOSSES)
    """The loss of every adaptation (Table II, Figs. 3–4, the Fig. 2 validation): 'train' (the
    ``[train.loss]`` options: γ, reward-to-go, baseline, entropy bonus) or 'paper' (eq. 6 as
    written, γ = 0.9 of Table I, no baseline, no entropy bonus), so that a model trained with a
    regularised loss is still adapted the paper's way."""


@dataclass(frozen=True)
class StudyConfig(Settings):
    """``[study]``: the collision study sweeps one factor at a time around ``[world]``."""

    TABLE = "[study]"
    intruders: tuple[int, ...] = setting((0, 1, 3, 5, 8), ge=0)
    intruder_step: tuple[float, ...] = setting((2.5, 5.0, 10.0), gt=0)
    sensing_range: tuple[float, ...] = setting((5.0, 10.0, 20.0), ge=0)
    collision_check: tuple[str, ...] = setting(COLLISION_CHECKS, choices=COLLISION_CHECKS)
    intruder_policy: tuple[str, ...] = setting(("random_walk", "pursuer"),
                                               choices=INTRUDER_POLICIES)
    seeds: tuple[int, ...] = setting((0, 1, 2), ge=0)
    """The seeds of every cell (at least one)."""
    tasks: int = setting(20, ge=1)
    """Tasks per seed (drawn from the seed, so each seed sees other tasks)."""
    episodes: int = setting(20, ge=1)
    """Episodes per task."""
    collector: str = setting("straight", choices=COLLECTORS)
    """Built-in collector used without ``--checkpoint``: 'straight' (turns towards the final
    area, never avoids anything), 'random' (uniform turns), 'avoider' (straight, but turns
    away from the UAVs it senses) or 'oracle' (privileged: flies to the nearest GN with
    data, then home; avoids nothing)."""
    baselines: tuple[str, ...] = setting((), kind="list", item="str", choices=COLLECTORS)
    """Built-in collectors played in every cell beside the collector, one table row each
    (the collector's own name is not repeated); [] for none."""
    intruder_checkpoint: str = setting("")
    """A learned intruder policy (an ``agents.checkpoint`` file); '' for none."""

    def check(self) -> None:
        if not self.seeds:
            raise ConfigError("seeds must hold at least one seed")
