"""Adaptation to unseen tasks and the Table II evaluation protocol (docs/model.md §5).

``adapt`` starts K task-specific copies θ_k = φ and gives each a few Adam updates on its own
task's fresh episodes, all tasks at once (stacked copies, one batched rollout per update, one
Adam over the stacked tensors with the per-task losses summed: exactly K independent Adams).

Decentralised adaptation: φ may also be per-agent, ``{collector index: params}`` (collectors
given the same object form one group sharing it, e.g. ``GroupLearners.collector_params()``).
Every group then adapts its own θ from its own collectors' rows of the shared rollout only
(its own observations, actions and rewards: each group's loss touches its own parameters
alone, so no gradient passes between agents); one φ for every collector is the one-group case.
With several collectors, ``evaluate`` also reports every collector's own rows
(``EvalResult.per_agent``: collector c's episodes, with the same 95 % intervals).

``evaluate`` is the Table II protocol: per unseen task, adapt ``updates`` updates ×
``episodes`` episodes from φ (``updates=0``: "no update", φ itself), then measure over
``eval_episodes`` fresh episodes — greedy by default (the most probable action, §III.E),
sampling as an option, on episodes drawn from their own stream of the seed (so that all
initialisations evaluated with one seed meet the same episodes) — the data collected, success
rate and reward, per task and as a mean
over tasks with a 95 % confidence interval: ``t_{0.975, n−1} · sd / √n`` (Student's t with
n − 1 degrees of freedom, sd with ddof = 1, n the number of tasks).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import torch

from uavswarm.config import ConfigError, WorldConfig, plain
from uavswarm.core import CAUSES, Core
from uavswarm.tasks import Task

from .loss import LossConfig, reinforce_loss
from .policy import Params, leaf, n_copies, repeat_params
from .rollout import IntruderPolicies, Rollout, collector_groups, rollout

AgentParams = Params | Mapping[int, Params]
"""One φ for every collector, or ``{collector index: φ}`` (per-agent groups)."""

METRICS = ("data_collected", "success_rate", "reward")
SPLIT = ("collision_collector", "collision_intruder")
"""The collision causes counted apart with several collectors (``collision_split``)."""


@dataclass
class AdaptResult:
    """What ``adapt`` returns.

    Attributes:
        params: the adapted parameters, K copies (copy k for task k), after ``updates`` updates
            (per-agent φ: ``{collector index: its group's}``, a group's collectors sharing it).
        curve: [updates + 1, K] mean episode reward of each update's rollout (row j: the
            episodes of update j, played with the parameters after j updates; the last row is
            an extra rollout with the final parameters).
        success_curve, data_curve, entropy_curve: the same for success rate, data collected
            and policy entropy.
    """

    params: Params
    curve: np.ndarray
    success_curve: np.ndarray
    data_curve: np.ndarray
    entropy_curve: np.ndarray


def _check_count(name: str, v, lo: int) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
        raise ConfigError(f"{name} must be an integer >= {lo}, got {v!r}")
    return int(v)


def adapt(cfg: WorldConfig, tasks: Sequence[Task], phi: AgentParams, updates: int = 20,
          episodes: int = 20, lr: float = 0.02, seed: int | np.random.Generator = 0,
          loss_cfg: LossConfig | None = None, intruder_policies: IntruderPolicies = None, *,
          final_rollout: bool = True) -> AdaptResult:
    """Adapt φ (one copy, or K copies: one per task) to every task at once with Adam(lr).

    ``final_rollout=False`` skips the extra rollout after the last update (then the curves
    have ``updates`` rows)."""
    tasks = list(tasks)
    K = len(tasks)
    if K == 0:
        raise ConfigError("adapt needs at least one task")
    updates = _check_count("updates", updates, 0)
    episodes = _check_count("episodes", episodes, 1)
    if not (isinstance(lr, (int, float)) and math.isfinite(lr) and lr >= 0):
        raise ConfigError(f"lr must be a finite number >= 0, got {lr!r}")
    loss_cfg = loss_cfg or LossConfig()
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    groups = _agent_groups(phi, cfg.collectors, K)
    play = groups[0][0] if len(groups) == 1 else {c: p for p, idx in groups for c in idx}
    leaves = [v for p, _ in groups for v in p.values()]
    opt = torch.optim.Adam(leaves, lr=lr, foreach=True) if updates else None  # same numbers
    rows: list[tuple] = []
    core = Core(cfg, K * episodes)

    def record(batch: Rollout, entropy: torch.Tensor) -> None:
        m = batch.per_task()
        rows.append((m["reward"], m["success_rate"], m["data_collected"],
                     entropy.detach().numpy()))

    for _ in range(updates):
        batch = rollout(cfg, tasks, play, episodes, rng, intruder_policies=intruder_policies,
                        core=core)
        loss, entropy = _group_losses(groups, batch, cfg.collectors, loss_cfg)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        record(batch, entropy)
    if final_rollout:
        batch = rollout(cfg, tasks, play, episodes, rng, intruder_policies=intruder_policies,
                        core=core)
        with torch.no_grad():
            _, entropy = _group_losses(groups, batch, cfg.collectors, loss_cfg)
        record(batch, entropy)
    curves = [np.array([r[i] for r in rows]).reshape(len(rows), K) for i in range(4)]
    done = [{n: v.detach() for n, v in p.items()} for p, _ in groups]
    params = done[0] if len(groups) == 1 else {c: d for d, (_, idx) in zip(done, groups)
                                                for c in idx}
    return AdaptResult(params, *curves)


def _agent_groups(phi: AgentParams, C: int, K: int) -> list[tuple[Params, list[int] | None]]:
    """The adaptation's groups: ``(θ leaves [K, ...], collector indices)``; one φ is one group
    of every collector (indices ``None``: the whole batch)."""
    if "w1" in phi:
        kp = n_copies(phi)
        if kp not in (1, K):
            raise ConfigError(f"phi holds {kp} copies for {K} tasks")
        return [(leaf(repeat_params(phi, K) if kp == 1 else phi), None)]
    return [(leaf(p), idx) for p, idx in collector_groups(phi, C, K)]


def _group_losses(groups: list[tuple[Params, list[int] | None]], batch: Rollout, C: int,
                  loss_cfg: LossConfig) -> tuple[torch.Tensor, torch.Tensor]:
    """Σ over groups of each group's eq. (6) loss (summed over tasks) on its own collectors'
    rows, and the entropy [K] (mean over groups)."""
    total, entropies = 0, []
    for theta, idx in groups:
        mine = batch if idx is None else batch.subset(
            rows=[e * C + c for e in range(batch.obs.shape[1] // C) for c in idx])
        loss, info = reinforce_loss(theta, mine, loss_cfg)
        total = total + loss.sum()
        entropies.append(info["entropy"])
    return total, entropies[0] if len(entropies) == 1 else torch.stack(entropies).mean(0)


def t_quantile(p: float, dof: int) -> float:
    """Student's t quantile: ``scipy.stats.t.ppf(p, dof)`` (NaN for ``dof < 1``).  scipy is
    imported on the first call, so that importing ``agents`` does not load it."""
    if dof < 1:
        return math.nan
    from scipy.stats import t

    return float(t.ppf(p, dof))


def ci95(values: np.ndarray) -> float:
    """Half-width of the 95 % confidence interval of the mean (Student's t); NaN for n < 2."""
    v = np.asarray(values, dtype=np.float64)
    n = v.size
    if n < 2:
        return math.nan
    return t_quantile(0.975, n - 1) * float(v.std(ddof=1)) / math.sqrt(n)


@dataclass
class EvalResult:
    """The Table II numbers of one initialisation on a set of tasks.

    Attributes:
        per_task: ``{metric: [K] array}``: ``data_collected``, ``success_rate`` (a fraction),
            ``reward`` (means over the task's evaluation episodes) and ``cause_goal``,
            ``cause_collision``, ``cause_lost``, ``cause_deadline`` (episode counts).
        settings: the protocol's settings (updates, episodes, lr, eval_episodes, greedy, seed).
        adaptation: the adaptation curves (``None`` for ``updates=0``).
        per_agent: with several collectors, ``{"datacollector_<c>": per_task-like metrics of
            collector c's own episodes}`` (empty with one collector).
    """

    per_task: dict[str, np.ndarray]
    settings: dict = field(default_factory=dict)
    adaptation: AdaptResult | None = None
    per_agent: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)

    @property
    def n_tasks(self) -> int:
        return int(len(self.per_task["reward"]))

    def summary(self) -> dict[str, float]:
        """Means over tasks with 95 % CI half-widths (``*_ci``, Student's t), and the total
        count of episodes ending in each way (``cause_*``); the same for every agent of
        ``per_agent``, prefixed ``datacollector_<c>_``."""
        out: dict[str, float] = {"n_tasks": self.n_tasks}
        for prefix, rows in {"": self.per_task, **self.per_agent}.items():
            prefix = prefix and prefix + "_"
            for m in METRICS:
                out[prefix + m] = float(np.mean(rows[m]))
                out[prefix + m + "_ci"] = ci95(rows[m])
            for c in (*CAUSES[1:], *SPLIT, "collision_unsensed"):
                if f"cause_{c}" in rows:
                    out[f"{prefix}cause_{c}"] = int(rows[f"cause_{c}"].sum())
        out["ci"] = "student-t 95%"
        return out

    def to_json(self) -> str:
        doc = {"summary": self.summary(), "settings": self.settings,
               "per_task": {k: [float(x) for x in v] for k, v in self.per_task.items()}}
        if self.per_agent:
            doc["per_agent"] = {a: {k: [float(x) for x in v] for k, v in rows.items()}
                                for a, rows in self.per_agent.items()}
        return json.dumps(plain(doc, json=True), indent=2)

    def to_csv_rows(self) -> list[dict]:
        """One dict per task (``task`` index first), for ``csv.DictWriter``."""
        keys = list(self.per_task)
        return [{"task": i, **{k: self.per_task[k][i].item() for k in keys}}
                for i in range(self.n_tasks)]


def protocol_streams(seed: int) -> tuple[np.random.Generator, np.random.Generator]:
    """The Table II protocol's two generators from one seed (docs/model.md §5 step 4): the
    adaptation's and the measurement's, two child streams of ``SeedSequence(seed)``, so that
    the measured episodes never replay an adaptation episode's intruders.  ``evaluate`` and
    the figures' adapted episodes (Figs. 3-4) draw from them alike."""
    adapt_ss, measure_ss = np.random.SeedSequence(seed).spawn(2)
    return np.random.default_rng(adapt_ss), np.random.default_rng(measure_ss)


def evaluate(cfg: WorldConfig, tasks: Sequence[Task], phi: AgentParams, updates: int = 20,
             episodes: int = 20, lr: float = 0.02, eval_episodes: int = 20, seed: int = 0,
             greedy: bool = True, intruder_policies: IntruderPolicies = None,
             loss_cfg: LossConfig | None = None,
             collision_mask: float | None = None,
             adapt_intruder_paths: str | None = None) -> EvalResult:
    """The Table II protocol (see the module docstring) on ``tasks`` from initialisation φ.

    ``collision_mask``: the collision head's hard mask in the measured episodes only
    (``agents.policy.risky_actions``; ``None``: none), never in the adaptation's.
    ``adapt_intruder_paths``: the adaptation's episodes play ``cfg`` with this
    ``intruder_paths`` (``None``: ``cfg``'s own); the measured episodes play ``cfg``."""
    eval_episodes = _check_count("eval_episodes", eval_episodes, 1)
    # adaptation and measurement draw from two child streams of the seed, so every
    # initialisation evaluated with one seed is measured on the same episodes (the same
    # intruder starts and walks): the comparisons between Table II rows are paired
    adapt_rng, measure_rng = protocol_streams(seed)
    adapted = None
    params = phi
    if _check_count("updates", updates, 0):
        acfg = cfg if adapt_intruder_paths is None else cfg.replace(
            intruder_paths=adapt_intruder_paths)
        adapted = adapt(acfg, tasks, phi, updates, episodes, lr, adapt_rng,
                        loss_cfg, intruder_policies, final_rollout=False)
        params = adapted.params
    ev = rollout(cfg, tasks, params, eval_episodes, measure_rng,
                 greedy=greedy, intruder_policies=intruder_policies,
                 collision_mask=collision_mask)
    C = cfg.collectors
    per_agent = {f"datacollector_{c}": _table_ii(ev.subset(rows=slice(c, None, C)), True)
                 for c in range(C)} if C > 1 else {}
    settings = {"updates": updates, "episodes": episodes, "lr": lr,
                "eval_episodes": eval_episodes, "greedy": greedy, "seed": seed}
    if collision_mask is not None:
        settings["collision_mask"] = collision_mask
    if adapt_intruder_paths is not None:
        settings["adapt_intruder_paths"] = adapt_intruder_paths
    return EvalResult(_table_ii(ev, C > 1), settings, adapted, per_agent)


def _table_ii(ev: Rollout, split: bool = False) -> dict[str, np.ndarray]:
    """The per-task metrics of ``EvalResult.per_task`` from the measured episodes; ``split``
    (several collectors) adds the collisions with another collector (``cause_collision_
    collector``) and with intruders only (``cause_collision_intruder``), per task."""
    means = ev.per_task()
    per_task = {m: means[m] for m in METRICS}
    per_task.update({f"cause_{c}": n for c, n in ev.cause_counts(per_task=True).items()})
    if ev.sensed is not None:
        per_task["cause_collision_unsensed"] = unsensed_collisions(ev)
    if split:
        per_task.update(collision_split(ev))
    return per_task


def unsensed_collisions(ev: Rollout) -> np.ndarray:
    """[K] counts of the episodes that ended in a collision in a slot whose observation (the
    one the collector acted on) showed no other UAV: a UAV beyond the sensing range at the
    slot's start that reached the collector within the slot, which no policy reading its
    observation can see coming."""
    last = (ev.mask.sum(-1) - 1).clamp(min=0)
    seen = ev.sensed.gather(-1, last.unsqueeze(-1)).squeeze(-1).numpy()
    return ((ev.cause == CAUSES.index("collision")) & ~seen).sum(1)


def collision_split(ev: Rollout) -> dict[str, np.ndarray]:
    """``{"cause_collision_collector", "cause_collision_intruder"}``: [K] counts of the
    episodes ending in a collision with another collector among the partners, and with
    intruders only (they sum to ``cause_collision``)."""
    hit = ev.cause == CAUSES.index("collision")
    cc = hit & (ev.collector_collision if ev.collector_collision is not None
                 else np.zeros_like(hit))
    return {"cause_collision_collector": cc.sum(1), "cause_collision_intruder": (hit & ~cc).sum(1)}
