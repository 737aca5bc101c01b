"""Checkpoints: a policy's parameters with everything needed to use or resume it.

A checkpoint is one ``torch.save`` file of plain containers (loaded back with
``weights_only=True``, so loading never runs code)::

    {"format": "uavswarm-checkpoint/1", "spec": PolicySpec.to_dict(), "world":
     WorldConfig.to_dict(), "params": {name: tensor [K, ...]}, "learner_state": dict | None,
     "scenario": dict | None, "meta": dict}

Identical contents are written as identical bytes (strings interned, containers and tensors
copied fresh before ``torch.save``), so a checkpoint can be verified by its hash.  It is
written atomically (a temp file ``<name>.<pid>.<random>.tmp`` beside the target, then
``os.replace``), so a crash mid-write never leaves a half-written checkpoint under the final
name; the pid in the temp name lets ``scenarios.runfolder`` remove the temp files of writers
that were killed.  Parameters holding NaN or infinity (a diverged training) are refused both
ways: never saved, and never loaded to be played.  Loading checks the format tag and, when
asked, the observation layout the policy was trained for.
"""

from __future__ import annotations

import os
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

from uavswarm.config import ConfigError, WorldConfig

from .policy import Params, PolicySpec, TorchPolicy, check_params, n_copies, select

CHECKPOINT_FORMAT = "uavswarm-checkpoint/1"
_UMASK = os.umask(0o022)
os.umask(_UMASK)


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


def _canonical(x: Any) -> Any:
    """``x`` rebuilt so that equal contents pickle to equal bytes, whatever objects they were
    made of (pickle writes an object it has seen once as a reference to it, so a string or a
    tensor shared by two fields, or not, changes the bytes): every string interned, every
    container and tensor a fresh copy (tensors detached, on the CPU)."""
    if isinstance(x, str):
        return sys.intern(str(x))
    if isinstance(x, torch.Tensor):
        return x.detach().cpu().clone()
    if isinstance(x, dict):
        return {_canonical(k): _canonical(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return type(x)(_canonical(v) for v in x) if type(x) in (list, tuple) else \
            [_canonical(v) for v in x]
    return x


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
    doc = _canonical({
        "format": CHECKPOINT_FORMAT, "spec": spec.to_dict(), "world": cfg.to_dict(),
        "params": params, "learner_state": learner_state, "scenario": scenario,
        "meta": dict(meta or {})})
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent if str(path.parent) else ".",
                               prefix=f"{path.name}.{os.getpid()}.", suffix=".tmp")
    try:
        os.fchmod(fd, 0o666 & ~_UMASK)  # mkstemp's 0600 would hide it from other users
        with os.fdopen(fd, "wb") as fh:
            torch.save(doc, fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except OSError as e:  # a full disk or a file-size limit names no file: name the checkpoint
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise OSError(e.errno, e.strerror, str(path)) from e
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _load_failure(e: Exception) -> str:
    """Why ``torch.load(weights_only=True)`` refused a file, in a few words and without torch's
    advice to load it with ``weights_only=False`` (which would run whatever code it holds)."""
    text = str(e)
    if "weights_only" in text or "Weights only load failed" in text:
        return ("it holds Python objects that a checkpoint never holds (not loaded: loading "
                "them could run code)")
    first = text.strip().splitlines()[0] if text.strip() else ""
    return f"{type(e).__name__}: {first}" if first else type(e).__name__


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
                              f"not a torch file): {_load_failure(e)}") from None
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
    a learned intruder for ``rollout(..., intruder_policies=...)``."""
    ck = load_checkpoint(path, expect_layout)
    k = n_copies(ck.params)
    if not 0 <= copy < k:
        raise CheckpointError(f"{path}: copy {copy} requested, the checkpoint holds {k}")
    return TorchPolicy(select(ck.params, copy) if k > 1 else ck.params, ck.spec, greedy=greedy)
