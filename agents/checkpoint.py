"""Checkpoints: a policy's parameters with everything needed to use or resume it.

A checkpoint is one ``torch.save`` file of plain containers (loaded back with
``weights_only=True``, so loading never runs code)::

    {"format": "uavswarm-checkpoint/1", "spec": PolicySpec.to_dict(), "world":
     WorldConfig.to_dict(), "params": {name: tensor [K, ...]}, "learner_state": dict | None,
     "scenario": dict | None, "meta": dict}

It is written atomically (a temp file ``<name>.<pid>.<random>.tmp`` beside the target, then
``os.replace``), so a crash mid-write never leaves a half-written checkpoint under the final
name; the pid in the temp name lets ``scenarios.runfolder`` remove the temp files of writers
that were killed.  Parameters holding NaN or infinity (a diverged training) are refused both
ways: never saved, and never loaded to be played.  Loading checks the format tag and, when
asked, the observation layout the policy was trained for.
"""

from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

from uavswarm.config import ConfigError, WorldConfig

from .policy import Params, PolicySpec, TorchPolicy, check_params, n_copies, select

CHECKPOINT_FORMAT = "uavswarm-checkpoint/1"


class CheckpointError(ConfigError):
    """A checkpoint file is missing, unreadable, foreign or does not fit."""


@dataclass
class Checkpoint:
    spec: PolicySpec
    cfg: WorldConfig
    params: Params
    learner_state: dict | None = None
    scenario: dict | None = None
    meta: dict = field(default_factory=dict)


def non_finite(params: Params) -> list[str]:
    """The names of the tensors of ``params`` holding a NaN or an infinity."""
    return [n for n, v in params.items() if not bool(torch.isfinite(v).all())]


def save_checkpoint(path: str | Path, *, spec: PolicySpec, cfg: WorldConfig, params: Params,
                    learner_state: dict | None = None, scenario: dict | None = None,
                    meta: dict | None = None) -> None:
    """Write a checkpoint atomically (see the module docstring); non-finite parameters are a
    ``CheckpointError`` and write nothing."""
    check_params(params, spec)
    bad = non_finite(params)
    if bad:
        raise CheckpointError(f"refusing to save {path}: parameters {', '.join(bad)} hold NaN "
                              "or infinite values")
    doc: dict[str, Any] = {
        "format": CHECKPOINT_FORMAT, "spec": spec.to_dict(), "world": cfg.to_dict(),
        "params": {n: v.detach().cpu().clone() for n, v in params.items()},
        "learner_state": learner_state, "scenario": scenario, "meta": dict(meta or {})}
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent if str(path.parent) else ".",
                               prefix=f"{path.name}.{os.getpid()}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            torch.save(doc, fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def load_checkpoint(path: str | Path, expect_layout: str | PolicySpec | None = None
                    ) -> Checkpoint:
    """Read a checkpoint; a missing, corrupt or foreign file, one whose parameters are not all
    finite, or (with ``expect_layout``) one made for another observation layout, is a
    ``CheckpointError`` saying which."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"no checkpoint file at {path}")
    try:
        doc = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # truncated zip, garbage bytes, a pickle with code in it, ...
        raise CheckpointError(f"{path} is not a readable checkpoint (corrupt, truncated or "
                              f"not a torch file): {type(e).__name__}: {e}") from None
    if not isinstance(doc, dict) or "format" not in doc:
        raise CheckpointError(f"{path} is not a uavswarm checkpoint (no format tag; "
                              f"{CHECKPOINT_FORMAT!r} expected)")
    if doc["format"] != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{path} has format {doc['format']!r}; this version reads "
                              f"{CHECKPOINT_FORMAT!r}")
    try:
        spec = PolicySpec.from_dict(doc["spec"])
        cfg = WorldConfig.from_dict(doc["world"])
        params = dict(doc["params"])
        check_params(params, spec)
    except (KeyError, TypeError, ValueError) as e:
        raise CheckpointError(f"{path}: malformed checkpoint: {e}") from None
    bad = non_finite(params)
    if bad:
        raise CheckpointError(f"{path} holds non-finite parameters ({', '.join(bad)}): the "
                              "training that wrote it diverged")
    if expect_layout is not None:
        want = expect_layout.layout if isinstance(expect_layout, PolicySpec) else expect_layout
        if spec.layout != want:
            raise CheckpointError(f"{path}: checkpoint was trained for observation layout "
                                  f"{spec.layout!r}, this world has {want!r}")
    return Checkpoint(spec, cfg, params, doc.get("learner_state"), doc.get("scenario"),
                      dict(doc.get("meta") or {}))


def policy_from_checkpoint(path: str | Path, greedy: bool = True,
                           expect_layout: str | PolicySpec | None = None, copy: int = 0
                           ) -> TorchPolicy:
    """A ``Policy`` playing the checkpoint's parameters (copy ``copy`` of a stacked set), e.g.
    a learned intruder for ``rollout(..., intruders=...)``."""
    ck = load_checkpoint(path, expect_layout)
    k = n_copies(ck.params)
    if not 0 <= copy < k:
        raise CheckpointError(f"{path}: copy {copy} requested, the checkpoint holds {k}")
    return TorchPolicy(select(ck.params, copy) if k > 1 else ck.params, ck.spec, greedy=greedy)
