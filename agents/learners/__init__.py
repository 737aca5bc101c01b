"""The learners: one short module per algorithm, sharing ``agents.rollout`` and ``agents.loss``.

=============  ==============================================================================
algo           what ``step()`` does
=============  ==============================================================================
fomaml         meta-DRL, the paper's Algorithm 1 (first-order MAML, sign fixed)
joint          joint learning, Algorithm 2: one global model over the tasks
joint-center   joint learning in a world whose observation holds the cluster centre
vanilla        REINFORCE on Task I alone
maml           exact second-order MAML through I − 1 inner SGD steps
reptile        Reptile: φ moves towards the adapted parameters
pursuit        the collector and the intruders learn side by side (``decentralised``)
agents         per-agent learners: any of the above but pursuit drives each group of agents
               (``groups``; a scenario's ``[agents]`` table), all in one batched rollout
mappo, ippo    TorchRL's multi-agent PPO (centralised / local critic, ``ppo``): the
               established baseline beside per-agent FOMAML
=============  ==============================================================================

Intruder groups that meta-learn against a pool of fixed collector policies (``[agents]
opponents``) are ``intruders.IntruderMeta``, an 'agents' learner without collector groups, run by
``uavswarm reproduce pursuing_intruders_meta`` (``scenarios.reproduce_intruder_meta``).

``make_learner(cfg, train_tasks, TrainConfig(algo=...))`` builds one; each has ``.phi`` (K = 1
parameters: the collector's), ``.spec``, ``.cfg``, ``.iteration``, ``.step() -> metrics`` and
``state_dict`` / ``load_state_dict`` for bit-exact resumption.  What a learner trains on and
saves is its class's business (``task_set``, ``n_tasks``, ``extra_policies``, see
``base.LearnerBase``), so callers treat every algo alike.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from uavswarm.config import ConfigError, WorldConfig
from uavswarm.tasks import Task

from ..rollout import IntruderPolicies
from .base import (
    ALGOS,
    Learner,
    LearnerBase,
    MetaLearner,
    MetaStep,
    TrainConfig,
    known_train_keys,
    task_gradients,
)
from .decentralised import Pursuit
from .fomaml import FOMAML
from .groups import Group, GroupLearners
from .intruders import IntruderMeta
from .joint import Joint, JointCenter
from .maml import MAML, inner_sgd
from .ppo import MultiAgentPPO
from .reptile import Reptile
from .vanilla import Vanilla

LEARNERS: dict[str, type[LearnerBase]] = {
    "fomaml": FOMAML, "joint": Joint, "joint-center": JointCenter, "vanilla": Vanilla,
    "maml": MAML, "reptile": Reptile, "pursuit": Pursuit, "agents": GroupLearners,
    "mappo": MultiAgentPPO, "ippo": MultiAgentPPO}
"""The learner class of every algo in ``ALGOS``."""


def make_learner(cfg: WorldConfig, train_tasks: list[Task] | Sequence[Task], tc: TrainConfig,
                 intruder_policies: IntruderPolicies = None, *,
                 groups: Sequence[Group | Mapping[str, Any]] | None = None) -> LearnerBase:
    """The learner of ``tc.algo`` on ``cfg``'s world and ``train_tasks`` (of which it keeps
    what its class says: vanilla DRL the first, Task I); 'agents' needs ``groups`` (the
    scenario's ``[agents]`` table, ``scenarios.sections.parse_agents``), no other algo takes
    them."""
    if tc.algo == "agents":
        if not groups:
            raise ConfigError("--algo agents needs the agent groups: give the scenario an "
                              "[agents] table (e.g. datacollector_0 = \"fomaml\")")
        return GroupLearners(cfg, train_tasks, tc, intruder_policies, groups=groups)
    if groups:
        raise ConfigError(f"agent groups are for --algo agents, not {tc.algo!r}")
    return LEARNERS[tc.algo](cfg, train_tasks, tc, intruder_policies)


__all__ = ["ALGOS", "FOMAML", "Group", "GroupLearners", "IntruderMeta", "LEARNERS", "Joint",
           "JointCenter", "Learner", "LearnerBase",
           "MAML", "MetaLearner", "MetaStep", "MultiAgentPPO", "Pursuit", "Reptile",
           "TrainConfig", "Vanilla",
           "inner_sgd", "known_train_keys", "make_learner", "task_gradients"]
