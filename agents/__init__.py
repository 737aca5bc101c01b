"""Policies and learners for uavswarm: the policy protocol, the random-walk intruder, the paper's
MLP with per-task parameters stacked on a leading axis, rollout on the batched core, the eq. (6)
loss, and one short module per learner (FOMAML, joint learning, vanilla DRL, MAML, Reptile).

Importing ``agents`` (or ``agents.config``, the learning settings) loads no torch and no policy
code: ``Policy`` and ``RandomWalkPolicy`` are imported from ``agents.protocol`` on first use."""

from __future__ import annotations

from typing import Any

__all__ = ["Policy", "RandomWalkPolicy"]


def __getattr__(name: str) -> Any:
    if name in __all__:
        from . import protocol
        return getattr(protocol, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
