"""FOMAML whose meta-optimiser takes one step per task gradient g_i (K Adam steps per
meta-iteration, like joint learning's K steps) instead of one step on their mean.  With
"with_phi": true in the config, each task's step also adds the gradient at φ on the task's
first inner batch (joint learning's gradient): g_i + ∇L(φ; D_i^0).

    python docs/results/experiments/fomaml_per_task.py ITERS 'TrainConfig JSON' 'adaptation variants JSON' TAG
"""
import os, sys, time, json, numpy as np, torch
os.makedirs("runs/experiments", exist_ok=True)
torch.set_num_threads(1)
from uavswarm import WorldConfig, TaskSampler
from agents.learners import TrainConfig, make_learner
from agents.learners.base import descend, task_gradients
from agents.policy import leaf, repeat_params
from agents.adapt import evaluate
from agents.loss import LossConfig
cfg = WorldConfig(); ts = TaskSampler(cfg)
train = ts.sample(100, seed=0); val = ts.sample(50, seed=1)
its = int(sys.argv[1]); v = json.loads(sys.argv[2]); evs = json.loads(sys.argv[3]); tag = sys.argv[4]
WITH_PHI = bool(v.pop("with_phi", False))  # add the gradient at φ on the first inner batch
tc = TrainConfig(**v)
L = make_learner(cfg, train, tc)
opt = torch.optim.Adam(list(L.phi.values()), lr=tc.meta_lr)
rng = np.random.default_rng(tc.seed + 1)
t0 = time.time(); hist = []
for it in range(its):
    tasks = L.sample_tasks(rng)
    theta = leaf(repeat_params(L.phi, len(tasks)))
    inner = torch.optim.Adam(list(theta.values()), lr=tc.inner_lr)
    H0 = None
    acc = {n: torch.zeros_like(x) for n, x in theta.items()}
    for j in range(tc.inner_updates - 1):
        batch = L.collect(tasks, theta, rng)
        e = descend(inner, theta, batch, L.loss_cfg, grads_into=acc if (WITH_PHI and j == 0) else None)
        H0 = float(e.mean()) if H0 is None else H0
    batch = L.collect(tasks, theta, rng)
    grads, ent = task_gradients(theta, batch, L.loss_cfg)
    if WITH_PHI:
        grads = {n: g + acc[n] for n, g in grads.items()}
    for k in range(len(tasks)):
        for n, p in L.phi.items():
            p.grad = grads[n][k:k + 1].clone()
        opt.step()
    for p in L.phi.values():
        p.grad = None
    hist.append((batch.summary()["reward"], H0 or 0.0, float(ent.mean())))
    if (it + 1) % 100 == 0:
        print(it + 1, np.array(hist[-100:]).mean(0).round(2), flush=True)
torch.save(L.phi, f"runs/experiments/phi_{tag}.pt")
print(f"{v} | {time.time() - t0:.0f}s", flush=True)
f = lambda s: f"R={s['reward']:6.1f} d={s['data_collected']:.2f} s={s['success_rate']:.2f} lost={s['cause_lost']:.0f}"
for e in evs:
    e = dict(e); alr = e.pop("lr", tc.inner_lr)
    print(f"   adapt {e} lr={alr}: {f(evaluate(L.cfg, val, L.phi, updates=20, episodes=20, lr=alr, eval_episodes=20, seed=5, loss_cfg=LossConfig(**e)).summary())}", flush=True)
print(f"   no-update: {f(evaluate(L.cfg, val, L.phi, updates=0, eval_episodes=20, seed=5).summary())}", flush=True)
