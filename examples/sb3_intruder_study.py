"""An intruder trained outside the project (Stable-Baselines3 PPO) swapped into the study.

    pip install -e ".[sb3]"
    python examples/sb3_intruder_study.py                         # 30k steps, then the study
    python examples/sb3_intruder_study.py --timesteps 256 --tiny  # a smoke run (CI)

1. Train: ``uavswarm.AgentGymEnv(agent="intruder_0", ...)`` is intruder_0's Gymnasium view of
   the ``pursuing_intruders`` world (+50 for hitting the collector), the collector played by the
   scripted ``StraightToGoal``, the other intruders random-walking; SB3's PPO learns on it with
   the paper's network shape (obs → 50 → 20 → actions, ReLU) as its policy net.
2. Play it through the policy protocol (``agents.protocol.Policy``: ``act(obs [B, D], rng) ->
   actions [B]``): :class:`SB3Policy` adapts the model, and ``agents.rollout.rollout`` plays it
   as every intruder against the scripted collector, on the batched core.
3. Swap it into ``uavswarm study``: the CLI reads intruder policies from the project's
   checkpoints, so :func:`export_checkpoint` copies the PPO policy net's weights into one
   (the layers are the same) and checks that it acts as the SB3 model does; ``uavswarm study
   pursuing_intruders --intruder-checkpoint ...`` then plays it in its ``learned`` row.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np
import torch
from stable_baselines3 import PPO

import uavswarm
from agents.baselines import StraightToGoal
from agents.checkpoint import policy_from_checkpoint, save_checkpoint
from agents.policy import PolicySpec
from agents.rollout import rollout
from scenarios.cli import main as uavswarm_cli
from scenarios.scenario import load_scenario

SCENARIO = "pursuing_intruders"
TINY_STUDY = ["--set", "study.tasks=2", "--set", "study.episodes=2", "--set",
              "study.intruders=[4]", "--set", "study.intruder_step=[7.0]", "--set",
              "study.sensing_range=[15.0]", "--set", 'study.collision_check=["swept"]']


class SB3Policy:
    """An SB3 model as a ``Policy``: ``act(obs [B, D], rng) -> [B]`` int64 (deterministic:
    the most probable action; ``rng`` is not drawn from)."""

    def __init__(self, model) -> None:
        self.model = model

    def act(self, obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        actions, _ = self.model.predict(np.asarray(obs, np.float32), deterministic=True)
        return np.asarray(actions, np.int64).reshape(len(obs))


def train(cfg: uavswarm.WorldConfig, timesteps: int, seed: int) -> PPO:
    env = uavswarm.AgentGymEnv(agent="intruder_0", cfg=cfg,
                               policies={"datacollector_0": StraightToGoal(cfg)})
    kw = {"net_arch": {"pi": [50, 20], "vf": [64, 64]}, "activation_fn": torch.nn.ReLU}
    n_steps = max(32, min(1024, timesteps))
    model = PPO("MlpPolicy", env, policy_kwargs=kw, n_steps=n_steps, batch_size=32, seed=seed,
                verbose=0)
    return model.learn(total_timesteps=timesteps)


def export_checkpoint(model: PPO, cfg: uavswarm.WorldConfig, path: Path) -> None:
    """The PPO policy net (Linear-ReLU-Linear-ReLU, then ``action_net``) as the project's
    ``w1 b1 w2 b2 w3 b3`` parameters, saved as an intruder checkpoint; checked to pick the
    same greedy actions as the model."""
    net = model.policy.mlp_extractor.policy_net
    layers = [net[0], net[2], model.policy.action_net]
    params = {}
    for i, layer in enumerate(layers, 1):
        params[f"w{i}"] = layer.weight.detach().T.contiguous()[None].float()
        params[f"b{i}"] = layer.bias.detach()[None, None].float()
    save_checkpoint(path, spec=PolicySpec.for_intruder(cfg), cfg=cfg, params=params,
                    meta={"source": "stable-baselines3 PPO (examples/sb3_intruder_study.py)"})
    obs = np.random.default_rng(0).uniform(0, 1, (256, uavswarm.intruder_obs_dim(cfg)))
    ours = policy_from_checkpoint(path, greedy=True).act(obs.astype(np.float32), None)
    theirs = SB3Policy(model).act(obs, None)
    assert np.array_equal(ours, theirs), "the exported network acts differently"


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--timesteps", type=int, default=30_000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=None, help="folder for the checkpoint and the study")
    ap.add_argument("--tiny", action="store_true", help="a two-task study with one seed")
    args = ap.parse_args(argv)
    cfg = load_scenario(SCENARIO).world
    model = train(cfg, args.timesteps, args.seed)
    tasks = uavswarm.TaskSampler(cfg).sample(4, seed=123)
    collector = StraightToGoal(cfg)
    summary = {}
    for name, intruder_policies in (("random walk", None), ("SB3 PPO", SB3Policy(model))):
        ro = rollout(cfg, tasks, collector, episodes=5, seed=1,
                     intruder_policies=intruder_policies)
        summary[name] = {k: round(float(v), 3) for k, v in ro.summary().items()
                         if k in ("success_rate", "cause_collision", "reward")}
        print(f"collector vs {name} intruders: {summary[name]}")
    out = Path(args.out or tempfile.mkdtemp(prefix="sb3_intruder_"))
    out.mkdir(parents=True, exist_ok=True)
    ckpt = out / "sb3_intruder.pt"
    export_checkpoint(model, cfg, ckpt)
    study = ["study", SCENARIO, "--intruder-checkpoint", str(ckpt), "--out", str(out / "study"),
             "--quiet"] + (["--seed", "0", *TINY_STUDY] if args.tiny else [])
    uavswarm_cli(study)
    table = "\n".join(line for line in (out / "study" / "study.md").read_text().splitlines()
                      if line.startswith("|"))
    print(table)
    return {"rollout": summary, "study": out / "study", "table": table}


if __name__ == "__main__":
    main()
