"""Decentralised multi-agent learning: several REINFORCE learners side by side, one per group of
agents (a collector's, the intruders'), e.g. intruders learning to hit a learning collector.

The code is ``agents.learners.decentralised`` (it sits among the learners so that the
``make_learner`` registry holds 'pursuit' without an import cycle); this module is its public
name, and its docstring describes the step.
"""

from .learners.decentralised import (
    INTRUDER_CHECKPOINT,
    ROLES,
    AgentGroup,
    DecentralisedLearners,
    Pursuit,
    pursuit_groups,
)

__all__ = ["INTRUDER_CHECKPOINT", "ROLES", "AgentGroup", "DecentralisedLearners", "Pursuit",
           "pursuit_groups"]
