import sys, json, time, numpy as np, torch
torch.set_num_threads(1)
from scenarios.scenario import load_scenario
from agents.learners import make_learner
from agents.adapt import evaluate
algo = sys.argv[1]; seed = int(sys.argv[2]); its = int(sys.argv[3]); over = json.loads(sys.argv[4])
scn = load_scenario("paper_adapt")
tc = scn.train_config(algo, seed=seed, **over)
sets = scn.task_sets()
L = make_learner(scn.world, sets["train"], tc)
t0 = time.time()
for i in range(its):
    m = L.step()
f = lambda s: f"R={s['reward']:6.1f} d={s['data_collected']:.2f} s={s['success_rate']:.2f}"
ad = evaluate(L.cfg, sets["validation"], L.phi, updates=20, episodes=20, lr=0.005, eval_episodes=20, seed=0, loss_cfg=scn.loss_config()).summary()
no = evaluate(L.cfg, sets["validation"], L.phi, updates=0, eval_episodes=20, seed=0).summary()
print(algo, seed, over, "adapt", f(ad), "| no-update", f(no), f"| H={m['entropy']:.2f} {time.time()-t0:.0f}s", flush=True)
