"""Any intruder policy from the command line: ``--intruder-policy SPEC`` of ``uavswarm study``,
``evaluate`` and ``train`` (and the columns of ``uavswarm matrix``).

``SPEC`` is one of

- a scripted name: ``random_walk`` (the paper's: the world's own walk) or ``pursuer``
  (``agents.baselines.Pursuer``: heads for the nearest UAV it senses);
- a checkpoint, a path ending in ``.pt``: an intruder policy this package saved (the
  ``intruders.pt`` of ``uavswarm train --algo pursuit``, of ``uavswarm reproduce
  pursuing_intruders_meta`` or ``pursuing_adversary``, or one exported from another library),
  played sampling its actions.  A collector's checkpoint is refused, and so is one made for
  another intruder observation layout;
- an import path ``package.module:factory`` of the user's own code, importable from the
  working folder or the environment: ``factory(cfg)`` is called with the world
  (``uavswarm.WorldConfig``) and returns a policy, an object with ``act(obs, rng)`` mapping
  the intruders' observations ``[n, D]`` float32 to ``[n]`` heading actions (the
  ``agents.protocol.Policy`` protocol; ``examples/custom_intruder.py`` is one).

Before it plays, every policy is checked against the intruders' spaces of the world it plays
in: an object that declares ``observation_space`` / ``action_space`` (Gymnasium spaces, e.g. a
Stable-Baselines3 model) must declare the intruders' (``Box`` of D values, ``Discrete`` of
``intruder_headings``), and ``act`` is called once on real intruder observations (a reset of
the world), whose answer must be n integers in ``[0, intruder_headings)``.  Every refusal is
one line naming the spec: a name that is none of the three, a missing module or factory, a
factory that fails or returns no policy, actions of the wrong shape or range, a collector's
checkpoint.
"""

from __future__ import annotations

import importlib
import os
import re
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from uavswarm.config import ConfigError, WorldConfig

SCRIPTED = ("random_walk", "pursuer")
IMPORT_PATH = re.compile(r"[A-Za-z_][\w.]*:[A-Za-z_]\w*")


@dataclass(frozen=True)
class IntruderChoice:
    """A loaded ``--intruder-policy``: its ``spec`` as given, a short ``label`` (the scripted
    name, the checkpoint's two parent folders and stem, the import path) and the ``policy``
    (``None`` for ``random_walk``: the world's own walk, drawn by the core)."""

    spec: str
    label: str
    policy: Any


def kind_of(spec: str) -> str:
    """'scripted', 'checkpoint' or 'import' for a spec; anything else is a one-line error."""
    if spec in SCRIPTED:
        return "scripted"
    if spec.endswith(".pt"):
        return "checkpoint"
    if IMPORT_PATH.fullmatch(spec):
        return "import"
    raise ConfigError(f"intruder policy {spec!r} is none of: a scripted name "
                      f"({', '.join(SCRIPTED)}), a checkpoint path ending in .pt, an import "
                      "path package.module:factory")


def label_of(spec: str) -> str:
    if kind_of(spec) != "checkpoint":
        return spec
    p = Path(spec)
    return "/".join((*p.parts[-3:-1], p.stem)) if len(p.parts) > 2 else p.stem


def load_intruder_policy(spec: str, world: WorldConfig) -> IntruderChoice:
    """The intruder policy of ``spec`` for ``world``, checked (module docstring)."""
    spec = str(spec)
    kind = kind_of(spec)
    if world.intruders == 0:
        raise ConfigError(f"intruder policy {spec!r}: the world has no intruders "
                          "([world] intruders = 0)")
    if kind == "scripted":
        if spec == "random_walk":
            return IntruderChoice(spec, spec, None)
        from agents.baselines import Pursuer
        return IntruderChoice(spec, spec, Pursuer(world))
    policy = _from_checkpoint(spec, world) if kind == "checkpoint" else _imported(spec, world)
    check_fits(policy, world, spec)
    return IntruderChoice(spec, label_of(spec), policy)


def _from_checkpoint(spec: str, world: WorldConfig) -> Any:
    from agents.checkpoint import CheckpointError, load_checkpoint, policy_from_checkpoint
    from agents.policy import PolicySpec
    ck = load_checkpoint(spec)  # a missing or corrupt file keeps its own one-line error
    if ck.spec.layout.startswith("collector/") or ck.meta.get("role") == "collector":
        raise ConfigError(f"intruder policy {spec!r} is a collector's checkpoint (observation "
                          f"layout {ck.spec.layout!r}), not an intruder policy: give an "
                          "intruders.pt (e.g. of uavswarm reproduce pursuing_adversary)")
    try:
        return policy_from_checkpoint(spec, greedy=False,
                                      expect_layout=PolicySpec.for_intruder(world))
    except CheckpointError as e:
        raise ConfigError(f"intruder policy {spec!r} does not fit this world's intruders: "
                          f"{e}") from None


def _imported(spec: str, world: WorldConfig) -> Any:
    """``factory(world)`` of the import path ``spec``; the working folder is searched first,
    as ``python -m`` does."""
    module, name = spec.split(":")
    cwd = os.getcwd()
    added = cwd not in sys.path
    if added:
        sys.path.insert(0, cwd)
    try:
        mod = importlib.import_module(module)
    except ImportError as e:
        raise ConfigError(f"intruder policy {spec!r}: cannot import module {module!r} "
                          f"({type(e).__name__}: {e})") from None
    finally:
        if added:
            sys.path.remove(cwd)
    factory = getattr(mod, name, None)
    if not callable(factory):
        raise ConfigError(f"intruder policy {spec!r}: module {module!r} has no callable "
                          f"{name!r}")
    try:
        policy = factory(world)
    except Exception as e:  # the user's code: any failure is reported, in one line
        raise ConfigError(f"intruder policy {spec!r}: {name}(cfg) failed: "
                          f"{type(e).__name__}: {e}") from None
    if not callable(getattr(policy, "act", None)):
        raise ConfigError(f"intruder policy {spec!r}: {name}(cfg) returned "
                          f"{type(policy).__name__}, which has no act(obs, rng) method")
    return policy


def check_fits(policy: Any, world: WorldConfig, spec: str) -> None:
    """Refuse ``policy`` unless it fits ``world``'s intruders' spaces (module docstring)."""
    from uavswarm.core import Core, intruder_obs_dim
    from uavswarm.tasks import TaskSampler
    D, A = intruder_obs_dim(world), world.intruder_headings
    obs_space, act_space = (getattr(policy, a, None) for a in ("observation_space",
                                                                "action_space"))
    if obs_space is not None and tuple(getattr(obs_space, "shape", ()) or ()) != (D,):
        raise ConfigError(f"intruder policy {spec!r} declares the observation space "
                          f"{obs_space}; the intruders observe Box of shape ({D},)")
    if act_space is not None and getattr(act_space, "n", None) != A:
        raise ConfigError(f"intruder policy {spec!r} declares the action space {act_space}; "
                          f"the intruders act in Discrete({A})")
    core = Core(world, 2)
    obs = core.reset(TaskSampler(world).sample(1, seed=0)[0], seed=0).intruder_obs
    obs = obs.reshape(-1, D)
    try:
        got = np.asarray(policy.act(obs, np.random.default_rng(0)))
    except Exception as e:  # the user's code
        raise ConfigError(f"intruder policy {spec!r}: act(obs [{len(obs)}, {D}], rng) failed: "
                          f"{type(e).__name__}: {e}") from None
    ok = got.shape == (len(obs),) and got.dtype.kind in "iu" or (
        got.shape == (len(obs),) and got.dtype.kind == "f" and np.all(got == np.round(got)))
    if not ok or (got.size and (got.min() < 0 or got.max() >= A)):
        raise ConfigError(f"intruder policy {spec!r}: act(obs [{len(obs)}, {D}], rng) returned "
                          f"shape {list(got.shape)} dtype {got.dtype}"
                          + (f" values in [{got.min()}, {got.max()}]" if got.size
                             and got.dtype.kind in "iuf" else "")
                          + f"; the intruders need [{len(obs)}] integers in [0, {A})")


__all__ = ["IntruderChoice", "SCRIPTED", "check_fits", "kind_of", "label_of",
           "load_intruder_policy"]
