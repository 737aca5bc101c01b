"""A centralised critic for training: V_ψ(s_t, o_t, agent), fed by the world's global state.

Centralised training, decentralised execution (CTDE; the value function of MAPPO, Yu et al.
2022, here as the baseline of eq. (6)): while a learner trains, a small net reads

    the global state s_t (``uavswarm.global_state``, the env's ``state()``: every UAV, every
    GN's position and remaining data, t/T), the agent's own observation o_t and a one-hot of
    the agent's index among the collectors

and estimates the agent's reward-to-go from slot t.  The loss (``[train.loss] value_baseline =
"critic"``, ``agents.loss.weights``) subtracts it from the returns (or weights each slot by the
generalised advantage on it, ``gae_lambda`` < 1), so that a collector's credit for a slot no
longer carries what the other collectors or the GN layout made of its episode.

Decisions:

- One critic per learner (per group of ``--algo agents``), shared by every task: the state
  holds the task's GNs, so one net can tell the tasks apart.  It lives in the learner's state
  (saved and resumed with it); no policy file holds it, so adaptation and evaluation, which
  play the policies only, cannot read it, and ``agents.adapt`` records no state (the loss
  refuses ``value_baseline = "critic"`` on a batch without a critic's values).
- Every batch of training episodes is first scored (the values its loss subtracts, before the
  critic saw the batch), then fitted: ``critic_steps`` full-batch Adam(``critic_lr``) steps of
  the mean squared error against the batch's reward-to-go returns (γ of ``[train.loss]``) over
  the flown slots.  Full-batch steps draw no randomness, so a resumed run is bit-exact.
- Two tanh layers of ``critic_hidden`` units; targets divided by ``VALUE_SCALE`` × |ε|
  (the data reward) so that the net's outputs are O(1).
"""

from __future__ import annotations

import copy
from collections.abc import Mapping, Sequence

import torch

from uavswarm.config import ConfigError, WorldConfig
from uavswarm.swarm_env import state_dim

from .loss import flown_rows, returns
from .rollout import Rollout

VALUE_SCALE = 4.0
"""Targets are divided by VALUE_SCALE·|data_reward| (a trained collector's return is a few
units of data times ε)."""


class Critic:
    """V_ψ(s, o, agent) of one learner (module docstring).

    Args:
        cfg: the training world (its state and observation sizes, its collectors).
        obs_dim: the agents' observation size.
        hidden: the width of the two hidden layers.
        lr: the Adam learning rate.
        steps: Adam steps per fitted batch.
        seed: the initial weights' seed.
    """

    def __init__(self, cfg: WorldConfig, obs_dim: int, hidden: int, lr: float, steps: int,
                 seed: int) -> None:
        self.n_agents, self.steps = cfg.collectors, int(steps)
        self.in_dim = state_dim(cfg) + obs_dim + cfg.collectors
        self.scale = VALUE_SCALE * max(abs(cfg.data_reward), 1.0)
        gen = torch.Generator().manual_seed(int(seed))
        self.net = torch.nn.Sequential(torch.nn.Linear(self.in_dim, hidden), torch.nn.Tanh(),
                                       torch.nn.Linear(hidden, hidden), torch.nn.Tanh(),
                                       torch.nn.Linear(hidden, 1))
        with torch.no_grad():
            for layer in self.net[::2]:
                bound = 1.0 / layer.in_features ** 0.5
                layer.weight.uniform_(-bound, bound, generator=gen)
                layer.bias.zero_()
        self.opt = torch.optim.Adam(self.net.parameters(), lr=lr)

    def _inputs(self, batch: Rollout, agents: Sequence[int]) -> tuple[torch.Tensor, ...]:
        """``(features [K, N, F], idx, valid [K, N])`` of the batch's flown slots; row m of
        the batch is agent ``agents[m % len(agents)]`` (episode-major, agent-minor)."""
        if batch.state is None:
            raise ConfigError("the centralised critic needs the global state of the training "
                              "episodes (rollout(..., record_state=True)); this batch has none")
        K, M, T, D = batch.obs.shape
        idx, valid = flown_rows(batch.mask)
        one_hot = torch.zeros(M, self.n_agents)
        one_hot[torch.arange(M), torch.as_tensor([agents[m % len(agents)] for m in range(M)])] = 1
        x = torch.cat([batch.state.to(batch.obs.dtype), batch.obs,
                       one_hot.view(1, M, 1, -1).expand(K, M, T, -1)], -1)
        x = x.reshape(K, M * T, -1).gather(1, idx.unsqueeze(-1).expand(-1, -1, self.in_dim))
        return x, idx, valid

    def values(self, batch: Rollout, agents: Sequence[int]) -> torch.Tensor:
        """V of every slot of ``batch``, ``[K, M, T]`` float32 (0 where the agent did not fly)."""
        x, idx, valid = self._inputs(batch, agents)
        K, M, T = batch.mask.shape
        with torch.no_grad():
            v = self.net(x).squeeze(-1) * self.scale * valid
        out = torch.zeros(K, M * T, dtype=v.dtype)
        out.scatter_add_(1, idx, v)
        return out.view(K, M, T)

    def fit(self, batch: Rollout, agents: Sequence[int], gamma: float) -> float:
        """``steps`` Adam steps of the MSE against the batch's reward-to-go returns over its
        flown slots; returns the last step's loss (in units of the scaled targets)."""
        x, idx, valid = self._inputs(batch, agents)
        K, M, T = batch.mask.shape
        mask = batch.mask.to(batch.rewards.dtype)
        g = returns(batch.rewards, mask, gamma, reward_to_go=True).reshape(K, M * T)
        y = g.gather(1, idx) / self.scale
        w = valid.to(y.dtype)
        n = w.sum().clamp(min=1)
        loss = torch.zeros(())
        for _ in range(self.steps):
            loss = (((self.net(x).squeeze(-1) - y) ** 2) * w).sum() / n
            self.opt.zero_grad(set_to_none=True)
            loss.backward()
            self.opt.step()
        return float(loss.detach())

    def state_dict(self) -> dict:
        return {"in_dim": self.in_dim, "net": {k: v.detach().clone()
                                               for k, v in self.net.state_dict().items()},
                "opt": copy.deepcopy(self.opt.state_dict())}

    def check_state(self, d: Mapping | None) -> None:
        """Refuse (``ConfigError``) a saved critic state that is not one of this critic."""
        if not isinstance(d, Mapping) or d.get("in_dim") != self.in_dim:
            got = d.get("in_dim") if isinstance(d, Mapping) else None
            raise ConfigError(f"learner state holds no centralised critic for {self.in_dim} "
                              f"inputs (got {got!r}): resume with the [train.loss] "
                              "value_baseline and world the run was started with")

    def load_state_dict(self, d: Mapping | None) -> None:
        self.check_state(d)
        self.net.load_state_dict(d["net"])
        self.opt.load_state_dict(copy.deepcopy(d["opt"]))
