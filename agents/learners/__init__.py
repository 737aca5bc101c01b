"""The learners: one short module per algorithm, sharing ``agents.rollout`` and ``agents.loss``.

=============  ==============================================================================
algo           what ``step()`` does
=============  ==============================================================================
fomaml         meta-DRL, the paper's Algorithm 1 (first-order MAML, sign fixed)
joint          joint learning, Algorithm 2: one global model over the tasks
joint-center   joint learning in a world whose observation holds the cluster centre
vanilla        REINFORCE on Task I (``train_tasks[0]``) alone
maml           exact second-order MAML through I − 1 inner SGD steps
reptile        Reptile: φ moves towards the adapted parameters
=============  ==============================================================================

``make_learner(cfg, train_tasks, TrainConfig(algo=...))`` builds one; each has ``.phi`` (K = 1
parameters), ``.spec``, ``.cfg``, ``.iteration``, ``.step() -> metrics`` and ``state_dict`` /
``load_state_dict`` for bit-exact resumption.
"""

from __future__ import annotations

from collections.abc import Sequence

from uavswarm.config import WorldConfig
from uavswarm.tasks import Task

from ..rollout import IntruderPolicies
from .base import ALGOS, Learner, MetaStep, TrainConfig, known_train_keys, task_gradients
from .fomaml import FOMAML
from .joint import Joint
from .maml import MAML, inner_sgd
from .reptile import Reptile
from .vanilla import Vanilla

LEARNERS: dict[str, type[Learner]] = {"fomaml": FOMAML, "joint": Joint, "joint-center": Joint,
                                      "vanilla": Vanilla, "maml": MAML, "reptile": Reptile}


def make_learner(cfg: WorldConfig, train_tasks: list[Task] | Sequence[Task], tc: TrainConfig,
                 intruders: IntruderPolicies = None) -> Learner:
    """The learner of ``tc.algo``.  'joint-center' plays ``cfg.replace(knows_center=True)``;
    'vanilla' trains on ``train_tasks[0]`` (Task I) only."""
    tasks = list(train_tasks)
    if tc.algo == "joint-center":
        cfg = cfg.replace(knows_center=True)
    if tc.algo == "vanilla":
        tasks = tasks[:1]
    return LEARNERS[tc.algo](cfg, tasks, tc, intruders)


__all__ = ["ALGOS", "FOMAML", "LEARNERS", "Joint", "Learner", "MAML", "MetaStep", "Reptile",
           "TrainConfig", "Vanilla", "inner_sgd", "known_train_keys", "make_learner",
           "task_gradients"]
