import sys, json, time, numpy as np, torch
torch.set_num_threads(1)
from scenarios.scenario import load_scenario
from agents.learners import make_learner
seed = int(sys.argv[1]); its = int(sys.argv[2]); over = json.loads(sys.argv[3])
scn = load_scenario("paper_adapt")
tc = scn.train_config("fomaml", seed=seed, **over)
L = make_learner(scn.world, scn.task_sets()["train"], tc)
t0 = time.time(); out = []
for i in range(its):
    m = L.step()
    if (i + 1) % 10 == 0:
        out.append(f"{m['before_entropy']:.2f}/{m['reward']:.0f}")
print(seed, over, " ".join(out), f"{time.time()-t0:.0f}s", flush=True)
