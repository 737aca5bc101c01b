import os, sys, time, json, numpy as np, torch
os.makedirs("runs/experiments", exist_ok=True)
torch.set_num_threads(1)
from uavswarm import WorldConfig, TaskSampler
from agents.learners import TrainConfig, make_learner
from agents.learners.base import descend, task_gradients, batch_metrics
from agents.policy import leaf, repeat_params, logits
from agents.adapt import evaluate
from agents.loss import LossConfig
cfg = WorldConfig(); ts = TaskSampler(cfg)
train = ts.sample(100, seed=0); val = ts.sample(50, seed=1)
its = int(sys.argv[1]); v = json.loads(sys.argv[2]); evs = json.loads(sys.argv[3]); tag = sys.argv[4]
lamH = v.pop("init_entropy", 0.0)
tc = TrainConfig(**v)
L = make_learner(cfg, train, tc)
def ent_grad(phi, batch):
    p = {n: x.detach().requires_grad_(True) for n, x in phi.items()}
    K, M, T, D = batch.obs.shape
    lg = logits({k: x.expand(K, *x.shape[1:]) for k, x in p.items()}, batch.obs.reshape(K, M*T, D)).view(K, M, T, -1)
    lp = torch.log_softmax(lg, -1); m = batch.mask.float()
    H = ((-(lp.exp()*lp).sum(-1))*m).sum() / m.sum()
    g = torch.autograd.grad(-H, list(p.values()))
    return dict(zip(p, g)), float(H.detach())
def step(rng):
    tasks = L.sample_tasks(rng)
    theta = leaf(repeat_params(L.phi, len(tasks)))
    inner = torch.optim.Adam(list(theta.values()), lr=tc.inner_lr)
    b0 = None
    for _ in range(tc.inner_updates - 1):
        batch = L.collect(tasks, theta, rng)
        b0 = b0 or batch
        descend(inner, theta, batch, L.loss_cfg)
    batch = L.collect(tasks, theta, rng)
    grads, ent = task_gradients(theta, batch, L.loss_cfg)
    mg = {n: g.mean(0, keepdim=True) for n, g in grads.items()}
    gH, H0 = ent_grad(L.phi, b0)
    for n in mg: mg[n] = mg[n] + lamH * gH[n]
    L.meta(mg)
    return {"reward": batch.summary()["reward"], "H0": H0, "Hth": float(ent.mean()), "r0": b0.summary()["reward"]}
rng = np.random.default_rng(tc.seed + 1)
t0 = time.time(); hist = []
for i in range(its):
    m = step(rng); hist.append((m["r0"], m["reward"], m["H0"], m["Hth"]))
    if (i+1) % 50 == 0: print(i+1, np.array(hist[-50:]).mean(0).round(2), flush=True)
torch.save(L.phi, f"runs/experiments/phi_{tag}.pt")
print(f"{v} lamH={lamH} | {time.time()-t0:.0f}s", flush=True)
f = lambda s: f"R={s['reward']:6.1f} d={s['data_collected']:.2f} s={s['success_rate']:.2f} lost={s['cause_lost']:.0f}"
for e in evs:
    e = dict(e); alr = e.pop("lr", tc.inner_lr)
    lc = LossConfig(**{**dict(gamma=tc.gamma, reward_to_go=tc.reward_to_go, baseline=tc.baseline, entropy_coef=tc.entropy_coef), **e})
    print(f"   adapt {e} lr={alr}: {f(evaluate(L.cfg, val, L.phi, updates=20, episodes=20, lr=alr, eval_episodes=20, seed=5, loss_cfg=lc).summary())}", flush=True)
print(f"   no-update: {f(evaluate(L.cfg, val, L.phi, updates=0, eval_episodes=20, seed=5).summary())}", flush=True)
