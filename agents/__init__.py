"""Policies and learners for uavswarm: the policy protocol, the random-walk intruder, the paper's
MLP with per-task parameters stacked on a leading axis, rollout on the batched core, the eq. (6)
loss, and one short module per learner (FOMAML, joint learning, vanilla DRL, MAML, Reptile)."""

from .protocol import Policy, RandomWalkPolicy

__all__ = ["Policy", "RandomWalkPolicy"]
