"""Hypothesis test (not a feature): the relative sensed positions scaled by L / r_A (so that
|Δ| <= r_A reads as [-1, 1]) in every collector observation, monkeypatched into the core for
one process that trains fomaml (paper_adapt + the relative frame) and evaluates it on 40 tasks.
usage, from the repository root: python docs/results/paper_avoid/levers/diag_scaled.py NAME ITER
SCALE [--set ...]"""
import sys

import numpy as np

from scenarios.cli import main
from uavswarm import core as core_mod
from uavswarm.config import WorldConfig
from uavswarm.layout import observation_layout

name, iters, scale, extra = sys.argv[1], sys.argv[2], float(sys.argv[3]), sys.argv[4:]
lay = observation_layout(WorldConfig(sensed_frame="relative"), "collector")
cols = np.array([c for k in range(lay.max_sensed) for c in (lay.slot(k).x, lay.slot(k).y)])
print("scaled columns", cols, "by", scale, flush=True)


def wrap(fn):
    def inner(self, *a, **kw):
        res = fn(self, *a, **kw)
        res.collector_obs[..., cols] *= scale
        return res
    return inner


core_mod.Core.reset = wrap(core_mod.Core.reset)
core_mod.Core.step = wrap(core_mod.Core.step)
out = f"runs/diag/{name}"
sets = ["--set", "world.sensed_frame=\"relative\"", "--set", "train.validate_every=100000"]
for e in extra:
    sets += ["--set", e]
rc = main(["train", "paper_adapt", "--algo", "fomaml", "--iterations", iters, *sets,
           "--out", f"{out}/fomaml", "--quiet"])
rc = rc or main(["evaluate", f"{out}/fomaml/checkpoint.pt", "--tasks", "40", "--out",
                 f"{out}/eval", "--quiet", *sets])
sys.exit(rc)
