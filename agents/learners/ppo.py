"""MAPPO and IPPO: TorchRL's multi-agent PPO on the batched core, as learners of this package.

The established multi-agent baseline beside per-agent FOMAML, built from TorchRL's own parts
(its multi-agent PPO tutorial, and the ``MAPPOLoss`` / ``IPPOLoss`` objectives):

- the actor: ``torchrl.modules.MultiAgentMLP`` (decentralised: each collector reads its own
  observation; parameters shared by the collectors, the tutorial's default) with this
  package's net (``[train] hidden``, ReLU), its logits sampled by a ``ProbabilisticActor``
  over a ``Categorical``;
- the critic: a ``MultiAgentMLP`` value net, ``centralized=True`` over every collector's
  observation for 'mappo' (the centralised critic of Yu et al. 2022), ``False`` for 'ippo'
  (de Witt et al. 2020); 256 × 256 tanh units as the tutorial's;
- the objective: ``MAPPOLoss`` / ``IPPOLoss`` (clipped PPO, per-agent GAE), its loss masked
  to the slots in which a collector flew (``loss_mask_key``): a collector that has ended while
  its partners fly on contributes nothing after its last slot; the advantages are
  standardised over those slots once per iteration (``advantages``; the loss's own
  standardisation, and a value normaliser's statistics, would count the other slots too); the
  rewards are divided by 4·|ε| (``agents.critic.VALUE_SCALE``), so that the critic's targets
  are O(1) (a constant factor: the standardised advantages do not change);
- Adam over both nets, the gradient's norm clipped.

One ``step()`` is one PPO iteration: ``ppo_envs`` rows of the core, each playing a training
task drawn uniformly (with replacement), for ``ppo_steps`` slots (a row whose collectors have
all ended starts a new episode of its task at once); then the advantages, and
``ppo_epochs`` passes of minibatches of ``ppo_minibatch`` row-slots.  Episodes still flying
after the last slot are cut there (their value bootstraps the advantage).  ``env_steps``
counts the row-slots played (``ppo_envs × ppo_steps`` per iteration), the budget that a
comparison with the meta-learners matches (``GroupLearners`` reports the same count).

Randomness: the iteration's numpy generator (``LearnerBase.step``) draws the tasks and seeds
the core and, inside ``torch.random.fork_rng``, torch's global generator (the actor's samples
and the minibatches), so a run resumed from ``state_dict()`` continues bit-exactly.

``phi`` is the actor's parameters in this package's layout (``agents.policy``), one φ for
every collector: checkpoints, validation and the Table II protocol (with or without the 20
adaptation updates of eq. 6) play it like any learner's φ.  TorchRL is an optional
dependency (``pip install -e ".[torchrl]"``).
"""

from __future__ import annotations

import copy
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import torch

from uavswarm.config import ConfigError, WorldConfig
from uavswarm.core import CAUSES, Core
from uavswarm.swarm_env import COLLECTOR_GROUP
from uavswarm.tasks import Task

from ..critic import VALUE_SCALE
from ..policy import Params, PolicySpec
from ..rollout import IntruderPolicies
from .base import STATE_FORMAT, LearnerBase, TrainConfig

GROUP = COLLECTOR_GROUP
"""The TensorDict group of the collectors, the env's agent group (TorchRL reserves the root key
``collector``)."""
CRITIC_CELLS = 256
GOAL = CAUSES.index("goal")


def require_torchrl() -> None:
    """Refuse, with the line that says how to install it, when TorchRL or TensorDict does not
    import: what 'mappo' / 'ippo' need (checked before a run writes anything)."""
    try:
        import tensordict  # noqa: F401
        import torchrl  # noqa: F401
    except ImportError:
        raise ConfigError("'mappo' and 'ippo' (TorchRL's multi-agent PPO) need TorchRL and "
                          "TensorDict, optional dependencies: pip install -e \".[torchrl]\"") \
            from None


class MultiAgentPPO(LearnerBase):
    """'mappo' and 'ippo' (module docstring).  Attributes: ``spec``, ``phi`` (the actor's
    parameters in ``agents.policy``'s layout), ``iteration``, ``env_steps``."""

    def __init__(self, cfg: WorldConfig, train_tasks: Sequence[Task], tc: TrainConfig,
                 intruder_policies: IntruderPolicies = None) -> None:
        require_torchrl()
        from tensordict.nn import TensorDictModule
        from torchrl.modules import MultiAgentMLP, ProbabilisticActor
        from torchrl.objectives.multiagent import IPPOLoss, MAPPOLoss

        super().__init__(cfg, train_tasks, tc, intruder_policies)
        if intruder_policies is not None:
            raise ConfigError(f"--algo {tc.algo} trains among random-walk intruders only")
        C = self.cfg.collectors
        self.spec = PolicySpec.for_collector(self.cfg, tc.hidden)
        D, A = self.spec.obs_dim, self.spec.n_actions
        with torch.random.fork_rng():
            torch.manual_seed(tc.seed)
            actor = MultiAgentMLP(D, A, C, centralized=False, share_params=True, depth=2,
                                  num_cells=list(tc.hidden), activation_class=torch.nn.ReLU)
            critic = MultiAgentMLP(D, 1, C, centralized=tc.algo == "mappo", share_params=True,
                                   depth=2, num_cells=CRITIC_CELLS,
                                   activation_class=torch.nn.Tanh)
        self._actor_net = actor
        self.actor = ProbabilisticActor(
            TensorDictModule(actor, in_keys=[(GROUP, "observation")],
                             out_keys=[(GROUP, "logits")]),
            in_keys=[(GROUP, "logits")], out_keys=[(GROUP, "action")],
            distribution_class=torch.distributions.Categorical, return_log_prob=True)
        self.critic = TensorDictModule(critic, in_keys=[(GROUP, "observation")],
                                       out_keys=[(GROUP, "state_value")])
        kind = MAPPOLoss if tc.algo == "mappo" else IPPOLoss
        self.loss = kind(self.actor, self.critic, clip_epsilon=tc.ppo_clip,
                         entropy_coeff=tc.ppo_entropy,
                         normalize_advantage=False)  # standardised over flown slots instead
        self.loss.set_keys(reward=(GROUP, "reward"), action=(GROUP, "action"),
                           value=(GROUP, "state_value"), done=(GROUP, "done"),
                           terminated=(GROUP, "terminated"))
        self.loss.make_value_estimator(gamma=tc.loss.gamma, lmbda=tc.ppo_lambda)
        self.loss.loss_mask_key = (GROUP, "active")
        self.opt = torch.optim.Adam(self.loss.parameters(), lr=tc.ppo_lr)
        self.core = Core(self.cfg, tc.ppo_envs)
        self.scale = VALUE_SCALE * max(abs(self.cfg.data_reward), 1.0)
        self.env_steps = 0

    # ---------------------------------------------------------------- the policy
    @property
    def phi(self) -> Params:
        """The actor's weights as ``agents.policy`` parameters (one copy, K = 1)."""
        p = dict(self._actor_net.params.items(True, True))
        out: Params = {}
        for i, layer in enumerate(("0", "2", "4"), start=1):
            out[f"w{i}"] = p[(layer, "weight")].detach().T.unsqueeze(0).clone()
            out[f"b{i}"] = p[(layer, "bias")].detach().view(1, 1, -1).clone()
        return out

    # ---------------------------------------------------------------- one iteration
    def _step(self, rng: np.random.Generator) -> dict[str, float]:
        tc = self.tc
        with torch.random.fork_rng():
            torch.manual_seed(int(rng.integers(2 ** 62)))
            batch, ends = self._collect(rng)
            self.env_steps += tc.ppo_envs * tc.ppo_steps
            out = self._update(batch)
        out.update(ends)
        out["env_steps"] = float(self.env_steps)
        return out

    def _collect(self, rng: np.random.Generator):
        """``ppo_steps`` slots of ``ppo_envs`` rows: the TensorDict [B, T] of the collectors'
        experience and the metrics of the episodes that ended in it."""
        from tensordict import TensorDict
        from torchrl.envs.utils import ExplorationType, set_exploration_type
        tc, core = self.tc, self.core
        B, T = tc.ppo_envs, tc.ppo_steps
        tasks = [self.tasks[i] for i in rng.integers(len(self.tasks), size=B)]
        res = core.reset(tasks, seed=int(rng.integers(2 ** 62)))
        obs = torch.from_numpy(res.collector_obs)
        keys = ("obs", "next_obs", "action", "logp", "reward", "terminated", "active")
        rec: dict[str, list] = {k: [] for k in keys}
        ended = {"reward": [], "data_collected": [], "success_rate": [],
                 **{f"cause_{c}": [] for c in CAUSES[1:]}}
        with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):  # sample
            for _ in range(T):
                td = self.actor(TensorDict({GROUP: {"observation": obs}}, batch_size=[B]))
                a = td[GROUP, "action"]
                res = core.step(a.numpy())
                term = torch.from_numpy(res.terminated)
                for b, c in zip(*np.nonzero(res.terminated)):  # the episodes that ended
                    cause = int(core.cause[b, c])
                    ended["reward"].append(float(core.episode_return[b, c]))
                    ended["data_collected"].append(float(core.data_collected[b, c]))
                    ended["success_rate"].append(float(cause == GOAL))
                    for i, name in enumerate(CAUSES[1:], start=1):
                        ended[f"cause_{name}"].append(float(cause == i))
                active = torch.from_numpy(res.active)
                nxt = torch.from_numpy(res.collector_obs)
                rec["obs"].append(obs)
                rec["next_obs"].append(nxt)
                rec["action"].append(a)
                rec["logp"].append(td[GROUP, "action_log_prob"])
                rec["reward"].append(torch.from_numpy(res.collector_reward / self.scale).float())
                rec["terminated"].append(term | ~active)  # ended now, or earlier
                rec["active"].append(active)
                obs = nxt
                if res.done.any():  # a new episode of the same task for every finished row
                    obs = torch.from_numpy(core.reset(rows=res.done).collector_obs)
        st = {k: torch.stack(v, 1) for k, v in rec.items()}  # [B, T, C, ...]
        flags = {k: st[k].unsqueeze(-1) for k in ("reward", "terminated", "active")}
        batch = TensorDict({
            GROUP: {"observation": st["obs"], "action": st["action"],
                    "action_log_prob": st["logp"], "active": flags["active"]},
            "next": {GROUP: {"observation": st["next_obs"], "reward": flags["reward"],
                             "terminated": flags["terminated"],
                             "done": flags["terminated"].clone()}},
        }, batch_size=[B, T])
        metrics = {k: float(np.mean(v)) if v else float("nan") for k, v in ended.items()}
        metrics["episodes"] = float(len(ended["reward"]))
        return batch, metrics

    def advantages(self, batch) -> None:
        """The per-agent generalised advantages and value targets of ``batch`` (the loss's
        value estimator), the advantages then standardised over the slots in which a
        collector flew (0 elsewhere), once per iteration: standardising inside the loss would
        mix in the slots of collectors that had ended."""
        with torch.no_grad():
            self.loss.value_estimator(batch, params=self.loss.critic_network_params,
                                      target_params=self.loss.target_critic_network_params)
            adv, flew = batch["advantage"], batch[GROUP, "active"]
            n = flew.sum().clamp(min=1)
            mean = (adv * flew).sum() / n
            sd = (((adv - mean) ** 2) * flew).sum().div(n).sqrt()
            batch["advantage"] = torch.where(flew, (adv - mean) / (sd + 1e-8),
                                             torch.zeros_like(adv))

    def _update(self, batch) -> dict[str, float]:
        """The advantages, then ``ppo_epochs`` passes of minibatches over the row-slots."""
        tc = self.tc
        self.advantages(batch)
        flat = batch.reshape(-1)
        n = flat.batch_size[0]
        sums: dict[str, float] = {}
        steps = 0
        for _ in range(tc.ppo_epochs):
            order = torch.randperm(n)
            for i in range(0, n, tc.ppo_minibatch):
                part = flat[order[i:i + tc.ppo_minibatch]]
                lv = self.loss(part)
                total = lv["loss_objective"] + lv["loss_critic"] + lv["loss_entropy"]
                self.opt.zero_grad(set_to_none=True)
                total.backward()
                torch.nn.utils.clip_grad_norm_(self.loss.parameters(), tc.ppo_max_grad_norm)
                self.opt.step()
                for k in ("loss_objective", "loss_critic", "loss_entropy", "entropy"):
                    if k in lv.keys():
                        sums[k] = sums.get(k, 0.0) + float(lv[k].detach().mean())
                steps += 1
        out = {k: v / max(steps, 1) for k, v in sums.items()}
        if "entropy" not in out:
            out["entropy"] = float("nan")
        return out

    # ---------------------------------------------------------------- state
    def state_dict(self) -> dict:
        return {"format": STATE_FORMAT, "algo": self.tc.algo, "iteration": self.iteration,
                "layout": self.spec.layout, "env_steps": self.env_steps,
                "loss": copy.deepcopy(self.loss.state_dict()),
                "optimizer": copy.deepcopy(self.opt.state_dict())}

    def load_state_dict(self, d: Mapping[str, Any]) -> None:
        if not isinstance(d, Mapping) or d.get("format") != STATE_FORMAT \
                or d.get("algo") != self.tc.algo:
            raise ConfigError(f"not a {self.tc.algo} learner's state")
        if d.get("layout") != self.spec.layout:
            raise ConfigError(f"learner state was trained for observation layout "
                              f"{d.get('layout')!r}, this world has {self.spec.layout!r}")
        self.loss.load_state_dict(copy.deepcopy(d["loss"]))
        self.opt.load_state_dict(copy.deepcopy(d["optimizer"]))
        self.iteration, self.env_steps = int(d["iteration"]), int(d["env_steps"])
