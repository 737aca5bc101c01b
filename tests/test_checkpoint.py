"""Checkpoints: round trip, atomic writes (temp names carrying the writer's pid), non-finite
parameters refused both ways, and a clear error for a missing, truncated, garbage, foreign or
code-carrying file and for an observation-layout mismatch; learned policies loaded from a
checkpoint play in the rollout (as intruders too)."""

import os
import pickle

import numpy as np
import pytest
import torch

from agents.checkpoint import (
    CheckpointError,
    load_checkpoint,
    policy_from_checkpoint,
    save_checkpoint,
)
from agents.learners import TrainConfig, make_learner
from agents.policy import PolicySpec, init_params, logits
from agents.rollout import rollout
from uavswarm import ConfigError, TaskSampler, WorldConfig

CFG = WorldConfig(horizon=10)
SPEC = PolicySpec.for_collector(CFG)


@pytest.fixture
def ckpt(tmp_path):
    learner = make_learner(CFG, TaskSampler(CFG).sample(2, 0),
                           TrainConfig(meta_batch=2, inner_updates=2, episodes=2,
                                       meta_optimizer="adam"))
    learner.step()
    path = tmp_path / "run" / "checkpoint.pt"
    path.parent.mkdir()
    save_checkpoint(path, spec=learner.spec, cfg=learner.cfg, params=learner.phi,
                    learner_state=learner.state_dict(), scenario={"name": "paper"},
                    meta={"iteration": 1})
    return path, learner


def test_round_trip(ckpt):
    path, learner = ckpt
    ck = load_checkpoint(path, expect_layout=learner.spec)
    assert ck.spec == learner.spec and ck.cfg == learner.cfg
    assert all(torch.equal(ck.params[n], learner.phi[n]) for n in learner.phi)
    assert ck.learner_state["iteration"] == 1 and ck.learner_state["optimizer"]["state"]
    assert ck.scenario == {"name": "paper"} and ck.meta == {"iteration": 1}
    assert os.listdir(path.parent) == ["checkpoint.pt"]  # no temp file left behind
    save_checkpoint(path, spec=SPEC, cfg=CFG, params=init_params(SPEC, 1, seed=9))  # overwrite
    assert torch.equal(load_checkpoint(path).params["w1"], init_params(SPEC, 1, seed=9)["w1"])
    assert load_checkpoint(path).learner_state is None


def test_temp_name_carries_the_pid(tmp_path, monkeypatch):
    """``<name>.<pid>.<random>.tmp``: how ``scenarios.runfolder`` tells a dead writer's."""
    seen = []
    real = os.replace
    monkeypatch.setattr(os, "replace", lambda src, dst: (seen.append(src), real(src, dst)))
    save_checkpoint(tmp_path / "c.pt", spec=SPEC, cfg=CFG, params=init_params(SPEC, 1))
    (src,) = seen
    name = os.path.basename(src)
    assert name.startswith(f"c.pt.{os.getpid()}.") and name.endswith(".tmp")


def test_non_finite_parameters_are_refused(tmp_path):
    """A diverged φ is never saved; a file holding one (older versions saved them) is never
    loaded to be played."""
    params = init_params(SPEC, 1, seed=0)
    params["w3"][..., 0] = float("nan")
    with pytest.raises(CheckpointError, match=r"refusing to save .*c\.pt: parameters w3 hold "
                                              "NaN or infinite values"):
        save_checkpoint(tmp_path / "c.pt", spec=SPEC, cfg=CFG, params=params)
    assert os.listdir(tmp_path) == []
    save_checkpoint(tmp_path / "c.pt", spec=SPEC, cfg=CFG, params=init_params(SPEC, 1))
    doc = torch.load(tmp_path / "c.pt", weights_only=True)
    doc["params"]["b2"][..., 1] = -float("inf")
    torch.save(doc, tmp_path / "c.pt")
    with pytest.raises(CheckpointError, match=r"non-finite parameters \(b2\)"):
        load_checkpoint(tmp_path / "c.pt")
    with pytest.raises(CheckpointError, match="non-finite"):
        policy_from_checkpoint(tmp_path / "c.pt")


def test_missing_file(tmp_path):
    with pytest.raises(CheckpointError, match="no checkpoint file at"):
        load_checkpoint(tmp_path / "nope.pt")
    assert issubclass(CheckpointError, ConfigError)


@pytest.mark.parametrize("damage", ["truncate", "garbage", "empty"])
def test_corrupt_file(ckpt, damage):
    path, _ = ckpt
    data = path.read_bytes()
    path.write_bytes({"truncate": data[: len(data) // 2], "garbage": os.urandom(300),
                      "empty": b""}[damage])
    with pytest.raises(CheckpointError, match="not a readable checkpoint"):
        load_checkpoint(path)


def test_foreign_files(tmp_path):
    p = tmp_path / "other.pt"
    torch.save({"state_dict": {"w": torch.zeros(2)}}, p)
    with pytest.raises(CheckpointError, match="not a uavswarm checkpoint"):
        load_checkpoint(p)
    torch.save({"format": "uavswarm-checkpoint/99"}, p)
    with pytest.raises(CheckpointError, match="uavswarm-checkpoint/99"):
        load_checkpoint(p)
    # a pickle that would run code on loading
    p.write_bytes(pickle.dumps(np.random.default_rng(0), protocol=2))
    with pytest.raises(CheckpointError, match="not a readable checkpoint"):
        load_checkpoint(p)


def test_layout_mismatch(ckpt):
    path, learner = ckpt
    other = PolicySpec.for_collector(CFG.replace(knows_center=True))
    with pytest.raises(CheckpointError, match="checkpoint was trained for observation layout "
                                              r"'collector/v1.*center=0', this world has "
                                              r"'collector/v1.*center=1'"):
        load_checkpoint(path, expect_layout=other)
    with pytest.raises(CheckpointError, match="observation layout"):
        policy_from_checkpoint(path, expect_layout=PolicySpec.for_intruder(CFG))


def test_policy_from_checkpoint_plays(ckpt):
    path, learner = ckpt
    pol = policy_from_checkpoint(path)
    obs = np.random.default_rng(0).random((6, SPEC.obs_dim), dtype=np.float32)
    want = logits(learner.phi, torch.from_numpy(obs)[None])[0].argmax(-1).numpy()
    np.testing.assert_array_equal(pol.act(obs, np.random.default_rng(0)), want)


def test_learned_intruder_from_checkpoint(tmp_path):
    """An intruder policy saved to a checkpoint plays every intruder of a rollout."""
    ispec = PolicySpec.for_intruder(CFG)
    p = {n: torch.zeros_like(v) for n, v in init_params(ispec, 1).items()}
    p["b3"][..., 2] = 10.0  # always heading 2 (north)
    save_checkpoint(tmp_path / "intruder.pt", spec=ispec, cfg=CFG, params=p)
    pol = policy_from_checkpoint(tmp_path / "intruder.pt", expect_layout=ispec)
    r = rollout(CFG, TaskSampler(CFG).sample(2, 0), init_params(SPEC, 1), 3, seed=0,
                intruder_policies=pol, record_intruders=True)
    it = r.intruder_rows
    assert (it.actions[it.mask] == 2).all()
