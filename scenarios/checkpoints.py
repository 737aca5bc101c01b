"""A trained checkpoint on a scenario: what ``evaluate``, ``adapt``, ``render``, ``study`` and
the reproductions play.

A checkpoint remembers the world it was trained in; it is played in the *scenario's* world
(so a policy trained on ``paper`` can be tried on ``dense_traffic``), keeping the checkpoint's
observation options (``knows_center``), and refused with a clear error when its observation
layout does not fit that world.  A per-agent run (``--algo agents``) is read with every
collector group's file beside it (:func:`group_file`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from agents.checkpoint import load_checkpoint
from agents.policy import PolicySpec, n_copies, select
from uavswarm.config import ConfigError, WorldConfig
from uavswarm.tasks import Task, TaskSampler

from .scenario import (
    Scenario,
    ScenarioError,
    apply_override,
    load_scenario,
    parse_override,
    upgrade_stored,
)


@dataclass
class Loaded:
    """A checkpoint ready to play on a scenario's world.

    ``phi`` is the checkpoint's own policy (a per-agent run's first collector group);
    ``agents`` is ``{collector index: its group's φ}`` for a per-agent run (``--algo agents``)
    with several collector groups, read from the ``agent_<group>.pt`` files beside the
    checkpoint, else ``None``; ``groups`` are those collector groups (``{"name", "algo",
    "role", "indices"}``).  ``play`` is what to adapt and evaluate: ``agents`` or ``phi``."""

    path: Path
    cfg: WorldConfig
    spec: Any
    phi: dict
    meta: dict
    agents: dict | None = None
    groups: tuple = ()

    @property
    def label(self) -> str:
        algo = self.meta.get("algo", "?")
        return f"{algo} @ {self.meta.get('iteration', '?')} it"

    @property
    def play(self) -> Any:
        return self.agents if self.agents is not None else self.phi


def load_for(path: str | Path, scn: Scenario) -> Loaded:
    """Load a checkpoint and the world to play it in (the scenario's, with the checkpoint's
    ``knows_center``)."""
    ck = load_checkpoint(path)
    cfg = scn.world.replace(knows_center=ck.cfg.knows_center)
    want = PolicySpec.for_collector(cfg, ck.spec.hidden)
    if ck.spec.layout != want.layout or ck.spec.obs_dim != want.obs_dim \
            or ck.spec.n_actions != want.n_actions:
        raise ConfigError(f"{path} holds a policy for observation layout {ck.spec.layout!r} "
                          f"({ck.spec.obs_dim} inputs, {ck.spec.n_actions} actions); scenario "
                          f"{scn.name!r} gives {want.layout!r} ({want.obs_dim} inputs, "
                          f"{want.n_actions} actions)")
    phi = ck.params if n_copies(ck.params) == 1 else select(ck.params, 0)
    groups = _collector_groups(ck, path, cfg)
    agents = _group_params(path, groups, phi, ck) if len(groups) > 1 else None
    return Loaded(Path(path), cfg, ck.spec, phi, dict(ck.meta or {}), agents, groups)


def _collector_groups(ck: Any, path: str | Path, cfg: WorldConfig) -> tuple[dict, ...]:
    """A per-agent checkpoint's collector groups (``()`` for any other), checked against the
    world it is to be played in: every collector in one group."""
    state = ck.learner_state or {}
    if state.get("algo") == "agents":
        stored = state.get("groups", ())
    else:  # an adapted per-agent file (``scenarios.adapt``) keeps its groups in the meta
        stored = (ck.meta or {}).get("groups", ())
    groups = tuple(dict(g) for g in stored if g.get("role") == "collector")
    if not groups:
        return ()
    named = sorted(int(i) for g in groups for i in g["indices"])
    if named != list(range(cfg.collectors)):
        raise ConfigError(f"{path} holds per-agent groups for collectors {named}; the "
                          f"scenario's world has {cfg.collectors} collector(s)")
    return groups


def group_file(path: str | Path, group: str) -> Path:
    """The file of collector group ``group`` beside a per-agent checkpoint: ``agent_<group>.pt``
    beside ``checkpoint.pt``, ``<stem>_agent_<group>.pt`` beside any other (``adapted.pt``)."""
    path = Path(path)
    prefix = "" if path.stem == "checkpoint" else f"{path.stem}_"
    return path.with_name(f"{prefix}agent_{group}.pt")


def _group_params(path: str | Path, groups: Sequence[dict], lead: dict, lead_ck: Any
                  ) -> dict[int, dict]:
    """``{collector index: φ}``: the first group's is the checkpoint's own, every other
    group's is its ``group_file`` (its layout checked like the checkpoint's, and its
    iteration: a run killed between the two saves leaves files of two iterations)."""
    out: dict[int, dict] = {}
    want = (lead_ck.meta or {}).get("iteration")
    for j, g in enumerate(groups):
        if j == 0:
            p = lead
        else:
            f = group_file(path, g["name"])
            ck = load_checkpoint(f, lead_ck.spec.layout)
            got = (ck.meta or {}).get("iteration")
            if got != want:
                raise ConfigError(f"{f} is of iteration {got}, {path} of iteration {want}: "
                                  "resume the run (or adapt again) so that they match")
            p = ck.params if n_copies(ck.params) == 1 else select(ck.params, 0)
        out.update({int(i): p for i in g["indices"]})
    return out


def checkpoint_scenario(checkpoint: Path, ref: str | None, overrides: Sequence[str],
                        preset: str | None) -> Scenario:
    """The scenario a checkpoint is played on: ``ref`` (``--scenario``) if given, else the one
    stored in the checkpoint, with ``overrides`` (``--set``) applied.  The checkpoint is read
    either way: a missing or bad one is refused before the output folder is made."""
    ck = load_checkpoint(checkpoint)
    if ref is not None:
        return load_scenario(ref, overrides, preset)
    if not ck.scenario:
        raise ScenarioError(f"{checkpoint} stores no scenario; pass --scenario")
    if preset is not None:
        raise ScenarioError("--preset needs --scenario (the checkpoint's scenario has its "
                            "preset applied already)")
    raw = upgrade_stored(ck.scenario)
    for o in overrides:
        parts, value = parse_override(o)
        apply_override(raw, parts, value)
    try:
        return Scenario.from_dict(raw, source=f"{checkpoint} (stored scenario)")
    except ConfigError as e:
        raise ScenarioError(f"stored scenario of {checkpoint}: {e}") from None


def choose_tasks(scn: Scenario, n: int | None = None, task_seed: int | None = None,
                 task_set: str = "eval", world: WorldConfig | None = None) -> list[Task]:
    """``n`` tasks of a scenario's set, or ``n`` (default 1) tasks drawn from ``task_seed``."""
    if n is not None and n < 1:
        raise ConfigError(f"--tasks must be >= 1, got {n}")
    if task_seed is not None:
        if task_seed < 0:
            raise ConfigError(f"--task-seed must be >= 0, got {task_seed}")
        return TaskSampler(world or scn.world).sample(n or 1, task_seed)
    tasks = scn.task_set(task_set, n if task_set != "figure" else None, world=world)
    return tasks[:n] if n is not None else tasks


def collision_mask(scn: Scenario, play: Any) -> float | None:
    """``[eval] collision_mask`` for a policy that has a collision head (``c1`` in its
    parameters, or in every group's), else ``None`` (a policy without a head plays
    unmasked)."""
    groups = [play] if "w1" in play else list(play.values())
    has_head = all("c1" in p for p in groups)
    return scn.eval.collision_mask if scn.eval.collision_mask and has_head else None
