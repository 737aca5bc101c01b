"""Adversarial intruders: intruder groups meta-learning to hit a population of collectors, with
what makes the rare 1 m hit learnable (``agents.adversary_config.AdversaryConfig``).

:class:`Adversaries` is ``IntruderMeta`` (every task of a meta-iteration a training GN layout
flown by one collector drawn from the pool; each intruder group meta-learns with FOMAML, MAML or
Reptile on its own intruders' rows) plus, in every rollout of the iteration:

- **a shaped pursuit reward** (:func:`pursuit_shaping`) added to each intruder's hit reward,
  computed from the world's global state before and after every slot (:class:`StateRecorder`);
- **a centralised value baseline** (:class:`CentralCritic`): V(s_t, o_t) of the global state
  (``uavswarm.swarm_env.global_state``, the env's ``state()``) and the intruder's own
  observation, whose values the batch carries (``Rollout.values``) for the loss's
  ``value_baseline = "critic"`` and which is then fitted on the batch's shaped returns;
- **a speed curriculum**: the intruders' step moves linearly from ``speed_start`` to the
  world's ``intruder_step`` over the first ``speed_iterations`` iterations (the observation's
  layout does not depend on it);
- **a league** (:class:`Exploiter`): a collector policy that learns against the current
  intruders on the tasks it is drawn for (one REINFORCE step per iteration on its own rows,
  inside the same rollouts), whose greedy snapshot joins the pool every ``league_every``
  iterations, so the intruders meet collectors that have learned to avoid them (fictitious
  play over the exploiter's history; at most ``league_max`` snapshots, the oldest leaves).

Decisions stay decentralised: every intruder acts on its own observation (the critic and the
shaping read the global state, in training only).  :func:`adapt_adversaries` is the meta-test's
inner loop with the same reward and the trained critic (fixed).

Choices (**assumed**, no paper setting): the shaping's two terms and their ranges are those of
:func:`pursuit_shaping`; the critic's targets are the shaped reward-to-go returns divided by
the hit reward's size (so that they are O(1)); the exploiter's loss is reward-to-go γ = 0.9 with
the per-slot baseline and normalised weights.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import torch

from uavswarm.config import ConfigError, WorldConfig
from uavswarm.core import Core
from uavswarm.swarm_env import STATE_UAV, global_state, gn_state, state_dim
from uavswarm.tasks import Task

from ..adversary_config import AdversaryConfig
from ..loss import LossConfig, returns
from ..policy import Params, PolicySpec, leaf, logits, sample_actions
from ..protocol import Policy
from ..rollout import IntruderPolicies, Rollout, rollout
from .base import descend, free_intruder_policies
from .groups import Group
from .intruders import IntruderMeta, MakeCollector, Opponents, adapt_intruders

EXPLOITER = "exploiter"
"""The pool name of the learning exploiter; its snapshots are ``league1``, ``league2``, ..."""
NO_ADVERSARY = AdversaryConfig()
"""The settings that change nothing (the world's hit reward alone, no critic)."""
EXPLOITER_LOSS = LossConfig(gamma=0.9, reward_to_go=True, baseline=True, normalize=True)
"""The exploiter collector's REINFORCE loss (module docstring)."""


# ------------------------------------------------------------------------------ global state
class StateRecorder:
    """A ``rollout(..., recorder=)`` that keeps the global state of every row in every slot:
    after the rollout, ``states`` is ``[B, T+1, D_s]`` float32, row b's
    ``uavswarm.swarm_env.global_state`` at the reset (slot 0) and after each of the T slots
    played (the GN fields of the rows' tasks laid out once per rollout, ``gn_state``)."""

    states: np.ndarray | None = None

    def start(self, core: Core) -> None:
        self._gns = gn_state(core.tasks, core.cfg)
        self._rows = [global_state(core, self._gns)]

    def step(self, core: Core) -> None:
        self._rows.append(global_state(core, self._gns))

    def finish(self, K: int, E: int) -> None:
        self.states = np.stack(self._rows, 1)
        del self._rows


def _uav_fields(states: np.ndarray, cfg: WorldConfig) -> tuple[np.ndarray, ...]:
    """``(pos [..., U, 2] metres, vel [..., U, 2] metres a slot, present [..., U] bool)`` from
    global states ``[..., D_s]``."""
    U, w = cfg.n_uavs, len(STATE_UAV)
    u = np.asarray(states, np.float64)[..., :w * U].reshape(*states.shape[:-1], U, w)
    i = {f: STATE_UAV.index(f) for f in STATE_UAV}
    pos = u[..., [i["x"], i["y"]]] * cfg.area_size
    vel = u[..., [i["vx"], i["vy"]]] * cfg.collector_step
    return pos, vel, u[..., i["present"]] > 0.5


# ------------------------------------------------------------------------------ shaping
def pursuit_shaping(states: np.ndarray, cfg: WorldConfig, close_weight: float,
                    cpa_weight: float, cpa_horizon: float) -> np.ndarray:
    """The shaped pursuit reward ``[B, N, T]`` of every intruder in every slot, from the global
    states ``[B, T+1, D_s]`` before (``s_t``) and after (``s_{t+1}``) slot t.

    With the collectors present at the slot's start (the others do not count; none: 0):

        close_t = (d(s_t) − d(s_{t+1})) / (intruder_step + collector_step)          ∈ [−1, 1]
        cpa_t   = max(0, 1 − m / R)                                                 ∈ [0, 1]
        shaped_t = close_weight · close_t + cpa_weight · cpa_t

    d: the distance (metres) from the intruder to the nearest of those collectors, in each
    state; m: the closest approach within ``cpa_horizon`` slots to the collector nearest after
    the move, if both flew straight on at their last displacement (the intruder's is the
    slot's own move): with Δ = p_i − p_c and w = v_i − v_c after the move,
    τ* = clip(−Δ·w / |w|², 0, H) (0 when w = 0) and m = |Δ + τ*·w|; R = ``sensing_range``
    (``collector_step`` in a blind world).  The closing term pays for approaching, the
    collision-course term for a move after which a straight-flying collector would pass
    close: a dense signal for the 1 m hit, beside the world's hit reward."""
    states = np.asarray(states)
    if states.ndim != 3 or states.shape[-1] != state_dim(cfg) or states.shape[1] < 2:
        raise ConfigError(f"pursuit_shaping needs global states [B, T+1 >= 2, {state_dim(cfg)}]"
                          f", got {list(states.shape)}")
    C = cfg.collectors
    pos, vel, present = _uav_fields(states, cfg)
    alive = present[:, :-1, :C]  # [B, T, C] collectors present at the slot's start
    pi0, pi1 = pos[:, :-1, C:], pos[:, 1:, C:]  # [B, T, N, 2]
    pc0, pc1 = pos[:, :-1, :C], pos[:, 1:, :C]  # [B, T, C, 2]
    far = np.where(alive, 0.0, np.inf)[:, :, None]  # [B, T, 1, C]
    d0 = np.linalg.norm(pi0[:, :, :, None] - pc0[:, :, None], axis=-1) + far  # [B, T, N, C]
    d1 = np.linalg.norm(pi1[:, :, :, None] - pc1[:, :, None], axis=-1) + far
    some = alive.any(-1)[:, :, None]  # [B, T, 1]
    gap = np.where(some, d0.min(-1), 0.0) - np.where(some, d1.min(-1), 0.0)
    close = gap / (cfg.intruder_step + cfg.collector_step)
    j = d1.argmin(-1)  # [B, T, N] the nearest collector after the move
    pcj = np.take_along_axis(pc1, j[..., None], axis=2)  # [B, T, N, 2]
    vcj = np.take_along_axis(vel[:, 1:, :C], j[..., None], axis=2)
    dp, w = pi1 - pcj, vel[:, 1:, C:] - vcj
    ww = (w * w).sum(-1)
    tau = np.where(ww > 0, np.clip(-(dp * w).sum(-1) / np.where(ww > 0, ww, 1.0), 0.0,
                                   cpa_horizon), 0.0)
    miss = np.linalg.norm(dp + tau[..., None] * w, axis=-1)
    R = cfg.sensing_range if cfg.sensing_range > 0 else cfg.collector_step
    cpa = np.where(some, np.maximum(0.0, 1.0 - miss / R), 0.0)
    return (close_weight * close + cpa_weight * cpa).transpose(0, 2, 1)


def intruder_rows(per_row: np.ndarray, K: int, E: int) -> np.ndarray:
    """``[B, N, ...]`` per core row → the intruders' rollout layout ``[K, E·N, ...]``
    (rows b = k·E + e, episode-major, intruder-minor)."""
    B, N = per_row.shape[:2]
    return per_row.reshape(K, E * N, *per_row.shape[2:])


# ------------------------------------------------------------------------------ critic
class CentralCritic:
    """V(s_t, o_t): an MLP (ReLU) on the global state and the intruder's own observation,
    predicting the intruder's shaped reward-to-go return ÷ ``scale``; Adam.

    Args:
        cfg: the world (the input size: ``state_dim`` + the intruder observation's).
        hidden, lr, steps, batch: ``AdversaryConfig``'s ``critic_*``.
        gamma: the returns' discount (the intruders' loss γ).
        scale: targets are divided by it (the hit reward's size), values multiplied back.
        seed: the initial weights.
    """

    def __init__(self, cfg: WorldConfig, obs_dim: int, hidden: Sequence[int], lr: float,
                 steps: int, batch: int, gamma: float, scale: float, seed: int) -> None:
        gen = torch.Generator().manual_seed(int(seed))
        sizes = [state_dim(cfg) + obs_dim, *hidden, 1]
        layers: list[torch.nn.Module] = []
        for a, b in zip(sizes[:-1], sizes[1:]):
            lin = torch.nn.Linear(a, b)
            bound = 1.0 / np.sqrt(a)
            with torch.no_grad():
                lin.weight.copy_((torch.rand(b, a, generator=gen) * 2 - 1) * bound)
                lin.bias.copy_((torch.rand(b, generator=gen) * 2 - 1) * bound)
            layers += [lin, torch.nn.ReLU()]
        self.net = torch.nn.Sequential(*layers[:-1])
        self.opt = torch.optim.Adam(self.net.parameters(), lr=lr)
        self.steps, self.batch, self.gamma, self.scale = int(steps), int(batch), gamma, scale
        self.last_loss = float("nan")

    @staticmethod
    def inputs(states: np.ndarray, obs: torch.Tensor, K: int, E: int, N: int) -> torch.Tensor:
        """``[K, E·N, T, D_s + D_i]``: every intruder row's global state beside its own
        observation (``states`` ``[B, T+1, D_s]``, ``obs`` the intruders' ``[K, E·N, T, D_i]``)."""
        T, D = obs.shape[2], states.shape[-1]
        s = torch.from_numpy(np.ascontiguousarray(states[:, :T])).view(K, E, 1, T, D)
        s = s.expand(K, E, N, T, D).reshape(K, E * N, T, D)
        return torch.cat([s, obs.to(s.dtype)], -1)

    @torch.no_grad()
    def values(self, x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """V ``[K, M, T]`` of the inputs ``x`` ``[K, M, T, F]`` (0 on padding)."""
        return self.net(x).squeeze(-1) * self.scale * mask

    def fit(self, x: torch.Tensor, rewards: torch.Tensor, mask: torch.Tensor,
            gen: torch.Generator) -> float:
        """``steps`` Adam steps of the mean squared error to the reward-to-go returns of
        ``rewards`` ``[K, M, T]`` on the flown slots, minibatches drawn with ``gen``; the last
        step's loss."""
        g = returns(rewards, mask.to(rewards.dtype), self.gamma, reward_to_go=True)
        m = mask.reshape(-1)
        X, y = x.reshape(-1, x.shape[-1])[m], (g.reshape(-1)[m] / self.scale)
        if len(y) == 0:
            return float("nan")
        for _ in range(self.steps):
            idx = torch.randint(len(y), (min(self.batch, len(y)),), generator=gen)
            loss = torch.nn.functional.mse_loss(self.net(X[idx]).squeeze(-1), y[idx])
            self.opt.zero_grad(set_to_none=True)
            loss.backward()
            self.opt.step()
        self.last_loss = float(loss.detach())
        return self.last_loss

    def state_dict(self) -> dict:
        return {"net": copy.deepcopy(self.net.state_dict()),
                "opt": copy.deepcopy(self.opt.state_dict())}

    def load_state_dict(self, d: Mapping[str, Any]) -> None:
        self.net.load_state_dict(d["net"])
        self.opt.load_state_dict(d["opt"])


class Signal:
    """What an intruder's loss learns from in every rollout: the shaped reward added to its hit
    reward and, with a critic, the batch's V(s_t) (``Rollout.values``)."""

    def __init__(self, adv: AdversaryConfig, critic: CentralCritic | None) -> None:
        self.adv, self.critic = adv, critic

    def apply(self, batch: Rollout, rec: StateRecorder, cfg: WorldConfig, K: int, E: int,
              fit: torch.Generator | None = None) -> dict[str, float]:
        """Shape ``batch.intruder_rows``' rewards and give it its values (in place); ``fit``: then
        fit the critic on it (drawing minibatches from ``fit``).  Returns metrics."""
        intr, out = batch.intruder_rows, {}
        mask = intr.mask
        N, T = cfg.intruders, intr.rewards.shape[-1]
        if self.adv.shaped:
            sh = pursuit_shaping(rec.states[:, :T + 1], cfg, self.adv.close_weight,
                                 self.adv.cpa_weight, self.adv.cpa_horizon)
            add = torch.from_numpy(intruder_rows(sh, K, E)).to(intr.rewards.dtype) * mask
            intr.rewards = intr.rewards + add
            out["shaping"] = float(add.sum() / max(int(mask.any(-1).sum()), 1))
        if self.critic is not None:
            x = self.critic.inputs(rec.states, intr.obs, K, E, N)
            intr.values = self.critic.values(x, mask)
            if fit is not None:
                out["critic_loss"] = self.critic.fit(x, intr.rewards, mask, fit)
        return out


# ------------------------------------------------------------------------------ league
class _Sampled:
    """A collector ``Policy`` that samples from live parameters (the exploiter's, updated in
    place between rollouts): one torch generator seeded by one draw of ``rng`` per call."""

    def __init__(self, params: Params) -> None:
        self.params = params

    @torch.no_grad()
    def act(self, obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        x = torch.as_tensor(np.ascontiguousarray(obs), dtype=torch.float32)[None]
        p = {n: v.detach() for n, v in self.params.items()}
        gen = torch.Generator().manual_seed(int(rng.integers(2 ** 62)))
        return sample_actions(logits(p, x)[0], gen).numpy().astype(np.int64)


class _Greedy(_Sampled):
    """A frozen snapshot played greedily (a league member)."""

    @torch.no_grad()
    def act(self, obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        x = torch.as_tensor(np.ascontiguousarray(obs), dtype=torch.float32)[None]
        return logits(self.params, x)[0].argmax(-1).numpy().astype(np.int64)


class Exploiter:
    """The league's learning collector: K = 1 parameters, Adam(``lr``) on ``EXPLOITER_LOSS``
    over the collector rows of the tasks it flew; ``snapshot()`` freezes a copy."""

    def __init__(self, params: Params, spec: PolicySpec, lr: float) -> None:
        self.spec = spec
        self.params = leaf({n: v.detach().clone() for n, v in params.items()})
        self.opt = torch.optim.Adam(list(self.params.values()), lr=lr)
        self.policy = _Sampled(self.params)

    def learn(self, batch: Rollout) -> None:
        descend(self.opt, self.params, batch, EXPLOITER_LOSS)

    def snapshot(self) -> Params:
        return {n: v.detach().clone() for n, v in self.params.items()}

    def state_dict(self) -> dict:
        return {"params": self.snapshot(), "opt": copy.deepcopy(self.opt.state_dict())}

    def load_state_dict(self, d: Mapping[str, Any]) -> None:
        with torch.no_grad():
            for n, v in self.params.items():
                v.copy_(d["params"][n])
        self.opt.load_state_dict(copy.deepcopy(d["opt"]))


# ------------------------------------------------------------------------------ the learner
class Adversaries(IntruderMeta):
    """``IntruderMeta`` with the shaping, critic, speed curriculum and league of ``adversary``
    (module docstring).

    Args:
        cfg, train_tasks, tc, intruder_policies, groups, opponents: as ``IntruderMeta``'s
            (the pool ``{name: MakeCollector}``).
        adversary: the ``[adversary]`` settings.
        exploiter: ``(params, spec)`` the league's exploiter starts from (with a league).

    Attributes (besides ``IntruderMeta``'s): ``adv``, ``critic`` (or None), ``exploiter`` (or
    None), ``league`` (``{name: frozen params}`` of the snapshots in the pool).
    """

    def __init__(self, cfg: WorldConfig, train_tasks: Sequence[Task], tc,
                 intruder_policies: IntruderPolicies = None, *,
                 groups: Sequence[Group | Mapping[str, Any]] = (),
                 opponents: Mapping[str, MakeCollector],
                 adversary: AdversaryConfig = NO_ADVERSARY,
                 exploiter: tuple[Params, PolicySpec] | None = None) -> None:
        if EXPLOITER in opponents or any(n.startswith("league") for n in opponents):
            raise ConfigError(f"opponents {list(opponents)}: the names '{EXPLOITER}' and "
                              "'league<n>' are the league's own")
        wants = tc.loss.value_baseline == "critic"
        if wants != (adversary.critic == "central"):
            raise ConfigError(f"[adversary] critic = {adversary.critic!r} and [train.loss] "
                              f"value_baseline = {tc.loss.value_baseline!r}: the critic's "
                              "values are the loss's baseline, give both or neither")
        if bool(adversary.league_every) != (exploiter is not None):
            raise ConfigError("a league (league_every > 0) needs the exploiter's start "
                              "policy, and only a league takes one")
        super().__init__(cfg, train_tasks, tc, intruder_policies, groups=groups,
                         opponents=opponents)
        self.fixed = list(self.opponents)
        self.adv = adversary
        self.critic = None
        if adversary.critic == "central":
            self.critic = CentralCritic(
                self.cfg, self.spec.obs_dim, adversary.critic_hidden, adversary.critic_lr,
                adversary.critic_steps, adversary.critic_batch, tc.loss.gamma,
                max(1.0, abs(self.cfg.collision_penalty)), seed=tc.seed + 7)
        self.signal = Signal(adversary, self.critic)
        self.exploiter = None
        self.league: dict[str, Params] = {}
        self._league_count = 0
        if exploiter is not None:
            params, spec = exploiter
            self.exploiter = Exploiter(params, spec, adversary.exploiter_lr)
            self._make[EXPLOITER] = lambda c, core: self.exploiter.policy
            self.opponents.append(EXPLOITER)
        self._worlds: dict[float, WorldConfig] = {}
        self._cores_by: dict[tuple[float, int], Core] = {}
        self._built_by: dict[int, dict[str, Policy]] = {}

    # ---------------------------------------------------------------- curriculum
    def speed_at(self, iteration: int) -> float:
        """The intruders' step at ``iteration`` (the curriculum's, else the world's)."""
        a, n, end = self.adv.speed_start, self.adv.speed_iterations, self.cfg.intruder_step
        if n <= 0 or iteration >= n:
            return end
        return float(a + (end - a) * iteration / n)

    def world_at(self, iteration: int) -> WorldConfig:
        step = self.speed_at(iteration)
        if step == self.cfg.intruder_step:
            return self.cfg
        if step not in self._worlds:
            self._worlds[step] = self.cfg.replace(intruder_step=step)
        return self._worlds[step]

    # ---------------------------------------------------------------- one iteration
    def collectors_play(self, chosen: Mapping[int, Params], core: Core) -> Opponents:
        """Task k's collectors play pool member ``self.chosen[k]`` (built once per core)."""
        built = self._built_by.setdefault(id(core), {})
        for n in self.opponents:
            if n not in built:
                built[n] = self._make[n](core.cfg, core)
        return Opponents([built[n] for n in self.opponents], self.chosen, self.tc.episodes,
                         self.cfg.collectors)

    def _play(self, tasks: list[Task], reqs: list, rng: np.random.Generator) -> list[Rollout]:
        """One batched rollout of every group's request in the iteration's world, with the
        state recorded; the intruders' rewards shaped and their values set (the critic fitted
        on it); each group's own rows."""
        intr = self.chosen_params(tasks, reqs)["intruder"]
        cfg = self.world_at(self.iteration)
        K, E = len(tasks), self.tc.episodes
        key = (cfg.intruder_step, K * E)
        if key not in self._cores_by:
            self._cores_by[key] = Core(cfg, K * E)
        core = self._cores_by[key]
        rec = StateRecorder()
        self._last = rollout(cfg, tasks, self.collectors_play({}, core), E, rng,
                             intruder_policies=free_intruder_policies(
                                 self.intruder_policies, intr, cfg.intruders),
                             intruder_params=intr, record_intruders=True, core=core,
                             recorder=rec)
        gen = torch.Generator().manual_seed(int(rng.integers(2 ** 62)))
        self._signal_metrics = self.signal.apply(self._last, rec, cfg, K, E,
                                                 fit=gen if self.critic is not None else None)
        return [self.experience(self._last, g) for g in self.groups]

    def _step(self, rng: np.random.Generator) -> dict[str, float]:
        it = self.iteration
        out = super()._step(rng)
        out.update(self._signal_metrics)
        out["intruder_step"] = self.speed_at(it)
        if self.exploiter is not None:
            mine = np.flatnonzero(self.chosen == self.opponents.index(EXPLOITER))
            if mine.size:
                self.exploiter.learn(self._last.subset(tasks=mine))
            if (it + 1) % self.adv.league_every == 0:
                self._add_snapshot(self.exploiter.snapshot())
        return out

    def _add_snapshot(self, params: Params, name: str | None = None) -> None:
        """``params`` join the pool as ``name`` (default: the next ``league<n>``), before the
        exploiter; beyond ``league_max`` snapshots the oldest leaves."""
        if name is None:
            self._league_count += 1
            name = f"league{self._league_count}"
        self.league[name] = params
        self._make[name] = lambda c, core, p=params: _Greedy(p)
        self.opponents.insert(len(self.opponents) - 1, name)  # before the exploiter
        while len(self.league) > self.adv.league_max:
            old = next(iter(self.league))
            del self.league[old], self._make[old]
            self.opponents.remove(old)
            for built in self._built_by.values():
                built.pop(old, None)

    # ---------------------------------------------------------------- state
    def state_dict(self) -> dict:
        d = super().state_dict()
        d["opponents"] = list(self.fixed)
        d["adversary"] = {
            "critic": None if self.critic is None else self.critic.state_dict(),
            "exploiter": None if self.exploiter is None else self.exploiter.state_dict(),
            "league": {n: {k: v.clone() for k, v in p.items()} for n, p in self.league.items()},
            "league_count": self._league_count}
        return d

    def load_state_dict(self, d: Mapping[str, Any]) -> None:
        """Restore the groups, the critic and the league; refused (nothing changed) for another
        pool, group layout, critic or league setting."""
        a = d.get("adversary") if isinstance(d, Mapping) else None
        if not isinstance(a, Mapping):
            raise ConfigError("not an adversaries' state (no 'adversary' entry)")
        if (a["critic"] is None) != (self.critic is None) or \
                (a["exploiter"] is None) != (self.exploiter is None):
            raise ConfigError("state was trained with another critic or league setting")
        playing = list(self.opponents)
        self.opponents = list(self.fixed)  # what IntruderMeta's state names
        try:
            super().load_state_dict(d)
        finally:
            self.opponents = playing
        if self.critic is not None:
            self.critic.load_state_dict(a["critic"])
        if self.exploiter is not None:
            self.exploiter.load_state_dict(a["exploiter"])
        for n in self.league:
            del self._make[n]
        self.league = {}
        self.opponents = list(self.fixed) + ([EXPLOITER] if self.exploiter else [])
        self._built_by.clear()
        for n, p in a["league"].items():
            self._add_snapshot({k: v.clone() for k, v in p.items()}, n)
        self._league_count = int(a["league_count"])


# ------------------------------------------------------------------------------ meta-test
def adapt_adversaries(cfg: WorldConfig, tasks: Sequence[Task], phi: Mapping[int, Params],
                      opponent: MakeCollector, *, updates: int, episodes: int, lr: float,
                      seed: int | np.random.Generator, loss_cfg: LossConfig,
                      adversary: AdversaryConfig = NO_ADVERSARY,
                      critic: CentralCritic | None = None
                      ) -> tuple[dict[int, Params], np.ndarray]:
    """``agents.learners.intruders.adapt_intruders`` with the adversaries' training signal:
    every update's episodes have their intruder rewards shaped (``adversary``) and, with
    ``critic`` (fixed here), their values set for the loss.

    Returns ``{intruder index: its group's adapted K copies}`` and ``[updates, K]`` the
    collectors' collision fraction during each update's episodes."""
    if (loss_cfg.value_baseline == "critic") != (critic is not None):
        raise ConfigError("value_baseline = 'critic' and a critic go together")
    signal = Signal(adversary, critic)
    K = len(tasks)
    return adapt_intruders(cfg, tasks, phi, opponent, updates=updates, episodes=episodes, lr=lr,
                           seed=seed, loss_cfg=loss_cfg, recorder=StateRecorder,
                           shape=lambda batch, rec: signal.apply(batch, rec, cfg, K, episodes))


__all__ = ["Adversaries", "CentralCritic", "EXPLOITER", "EXPLOITER_LOSS", "Exploiter",
           "Signal", "StateRecorder", "adapt_adversaries", "intruder_rows", "pursuit_shaping"]
