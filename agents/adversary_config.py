"""The settings of adversarial intruder training (a scenario's ``[adversary]`` table), torch-free
so that reading a scenario stays light; ``agents.learners.adversary`` holds what they drive.

The adversaries are the intruder groups of ``[agents]`` (one of ``agents.config.META_ALGOS``
each) meta-learning against a pool of collector policies (``[agents] opponents``), as
``agents.learners.intruders.IntruderMeta`` does; this table adds what makes the rare 1 m hit
learnable and the pool broader:

- a shaped pursuit reward beside the hit (``close_weight``, ``cpa_weight``, ``cpa_horizon``:
  :func:`agents.learners.adversary.pursuit_shaping` gives the formula);
- a centralised value baseline (``critic = "central"``): V(s_t, o_t) on the world's global
  state (``uavswarm.swarm_env.global_state``, what ``state()`` returns) and the intruder's own
  observation, fitted on every batch (CTDE: the critic is a training tool, every intruder still
  acts on its own observation);
- a curriculum over the intruders' speed (``speed_start``, ``speed_iterations``);
- a league (``league_every``): an exploiter collector trained against the current intruders
  inside the same rollouts, whose greedy snapshot joins the pool every ``league_every``
  iterations (fictitious play over the exploiter's history).
"""

from __future__ import annotations

from dataclasses import dataclass

from uavswarm.config import FLOAT32_MAX, WHY_FLOAT32, ConfigError, Settings, setting

CRITICS = ("none", "central")


@dataclass(frozen=True)
class AdversaryConfig(Settings):
    """``[adversary]``: shaping, critic, speed curriculum and league of adversarial intruder
    training (module docstring).  ``AdversaryConfig()`` changes nothing: the intruders learn
    from the world's hit reward alone, as ``IntruderMeta`` does."""

    TABLE = "[adversary]"
    close_weight: float = setting(0.0, ge=0, le=FLOAT32_MAX, why=WHY_FLOAT32)
    """Weight of the closing term: the slot's decrease of the distance to the nearest collector
    ÷ (intruder_step + collector_step), in [−1, 1]. **Assumed** (no paper setting)."""
    cpa_weight: float = setting(0.0, ge=0, le=FLOAT32_MAX, why=WHY_FLOAT32)
    """Weight of the collision-course term: max(0, 1 − m/r_A) after the slot's move, m the
    closest approach to the nearest collector within ``cpa_horizon`` slots if both fly
    straight on (their last displacements). **Assumed**."""
    cpa_horizon: float = setting(2.0, gt=0, le=1000)
    """Slots ahead over which the collision-course term looks for the closest approach."""
    critic: str = setting("none", choices=CRITICS)
    """'central': a value network on (global state, own observation) whose V(s_t) is the
    intruders' baseline; needs ``[train.loss] value_baseline = "critic"``. 'none': the loss's
    own baseline."""
    critic_hidden: tuple[int, ...] = setting((64, 64), ge=1, le=1024)
    """Hidden layer sizes of the critic (ReLU)."""
    critic_lr: float = setting(1e-3, gt=0, le=1.0)
    """Adam learning rate of the critic."""
    critic_steps: int = setting(8, ge=1, le=1000)
    """Adam steps of the critic on every batch (minibatches of ``critic_batch`` rows)."""
    critic_batch: int = setting(4096, ge=1, le=10 ** 7)
    """Rows (intruder-slots) per critic step."""
    speed_start: float = setting(-1.0, ge=-1, le=1000)
    """The intruders' step (metres per slot) at iteration 0 of a speed curriculum, moving
    linearly to ``[world] intruder_step`` over ``speed_iterations``; −1: no curriculum."""
    speed_iterations: int = setting(0, ge=0)
    """Iterations of the speed curriculum (0: none)."""
    league_every: int = setting(0, ge=0)
    """Iterations between two snapshots of the exploiter joining the pool (0: no league)."""
    league_max: int = setting(8, ge=1, le=1000)
    """Most snapshots kept in the pool (the oldest leaves first)."""
    exploiter: str = setting("")
    """The pool entry (a collector checkpoint of ``[agents] opponents``) whose φ the exploiter
    starts from; required with a league."""
    exploiter_lr: float = setting(0.005, gt=0, le=1.0)
    """Adam learning rate of the exploiter's REINFORCE step, one per iteration on the
    collector rows of its tasks."""
    seeds: tuple[int, ...] = setting((), kind="list", item="int", ge=0)
    """Learner seeds that ``uavswarm reproduce`` trains one after the other, each into
    ``OUT/seed<S>/``, then summarises across them (empty: one run with ``[train] seed`` or
    ``--seed``, into ``OUT``)."""

    def check(self) -> None:
        if (self.speed_start >= 0) != (self.speed_iterations > 0):
            raise ConfigError(f"speed_start = {self.speed_start} and speed_iterations = "
                              f"{self.speed_iterations}: a speed curriculum needs both (or "
                              "neither: speed_start = -1, speed_iterations = 0)")
        if self.speed_start == 0:
            raise ConfigError("speed_start must be > 0 m per slot (or -1: no curriculum)")
        if self.league_every and not self.exploiter:
            raise ConfigError(f"league_every = {self.league_every} needs exploiter: the pool "
                              "checkpoint the exploiter starts from")
        if len(self.critic_hidden) < 1:
            raise ConfigError("critic_hidden needs at least one layer")
        if len(set(self.seeds)) != len(self.seeds):
            raise ConfigError(f"seeds = {list(self.seeds)}: each seed once")

    @property
    def shaped(self) -> bool:
        """The intruders' reward has a shaping term."""
        return self.close_weight > 0 or self.cpa_weight > 0


__all__ = ["AdversaryConfig", "CRITICS"]
