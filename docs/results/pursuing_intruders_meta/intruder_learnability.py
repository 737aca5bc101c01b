"""Can intruders learn to hit a fixed collector in pursuing_intruders' world at all?

From a random initialisation, ``UPDATES`` Adam updates (``agents.learners.intruders.
adapt_intruders``: the meta-test's inner loop, here run long) of one intruder policy shared by
the 4 intruders, against one built-in collector on 10 tasks, 20 episodes per task and update;
prints the collector's collision rate averaged over blocks of 20 updates.

    python docs/results/pursuing_intruders_meta/intruder_learnability.py straight 100 0.01 baseline
    python docs/results/pursuing_intruders_meta/intruder_learnability.py straight 100 0.03 linear

``LOSS``: 'baseline' (reward-to-go, per-slot baseline, normalised weights: the scenario's
loss without its entropy bonus) or 'linear' (reward-to-go, linear value baseline, GAE
λ = 0.9, normalised weights).
"""

import sys
from functools import partial

import torch

from agents.baselines import baseline_collector
from agents.learners.intruders import adapt_intruders
from agents.loss import LossConfig
from agents.policy import PolicySpec, init_params
from uavswarm import TaskSampler, WorldConfig

torch.set_num_threads(1)
opponent, updates, lr, kind = sys.argv[1], int(sys.argv[2]), float(sys.argv[3]), sys.argv[4]
cfg = WorldConfig(intruders=4, intruder_reward="pursue", intruder_step=7.0, sensing_range=15.0)
tasks = TaskSampler(cfg).sample(10, seed=0)
phi = init_params(PolicySpec.for_intruder(cfg), 1, seed=0)
loss = (LossConfig(reward_to_go=True, baseline=True, normalize=True) if kind == "baseline" else
        LossConfig(reward_to_go=True, value_baseline="linear", gae_lambda=0.9, normalize=True))
_, curve = adapt_intruders(cfg, tasks, {i: phi for i in range(4)},
                           partial(baseline_collector, opponent), updates=updates, episodes=20,
                           lr=lr, seed=1, loss_cfg=loss)
c = curve.mean(1)
print(opponent, kind, f"lr {lr:g}:", "collision % per block of 20 updates:",
      [round(100 * float(c[i:i + 20].mean()), 1) for i in range(0, updates, 20)])
