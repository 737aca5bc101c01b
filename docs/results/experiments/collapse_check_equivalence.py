"""collapse_check.py's loop and the train cell of its sweep form, at --preset quick: the same
numbers?  python docs/results/experiments/collapse_check_equivalence.py (output:
collapse_check_equivalence.log).  Writes /tmp/f2eq/cell."""
import csv

import torch

from agents.learners import make_learner
from scenarios.cli import main
from scenarios.scenario import load_scenario

torch.set_num_threads(1)
its = 10
scn = load_scenario("paper_adapt", ["train.loss.entropy_coef=5.0"], preset="quick")
tc = scn.train_config("fomaml", seed=1)
L = make_learner(scn.world, scn.task_sets()["train"], tc)
script = [(m["before_entropy"], m["reward"]) for m in (L.step() for _ in range(its))]
assert main(["train", "paper_adapt", "--algo", "fomaml", "--seed", "1", "--preset", "quick",
             "--set", "train.loss.entropy_coef=5.0", "--iterations", str(its),
             "--set", f"train.validate_every={its}", "--out", "/tmp/f2eq/cell", "--quiet"]) == 0
with open("/tmp/f2eq/cell/metrics.csv") as fh:
    rows = [r for r in csv.DictReader(fh) if r["reward"]]
cli = [(float(r["before_entropy"]), float(r["reward"])) for r in rows]
print(len(script), len(cli))
print(script[:3])
print(cli[:3])
print("identical:", script == cli)
