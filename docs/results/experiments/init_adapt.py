import os, sys, time, json, numpy as np, torch
os.makedirs("runs/experiments", exist_ok=True)
torch.set_num_threads(1)
from uavswarm import WorldConfig, TaskSampler
from agents.learners import TrainConfig, make_learner
from agents.adapt import evaluate
from agents.loss import LossConfig
from agents.policy import init_params
cfg = WorldConfig()
ts = TaskSampler(cfg)
train = ts.sample(100, seed=0); val = ts.sample(50, seed=1)
its = int(sys.argv[1]); v = json.loads(sys.argv[2]); evs = json.loads(sys.argv[3]); tag = sys.argv[4]
t0 = time.time()
tc = TrainConfig(**v)
L = make_learner(cfg, train, tc)

if os.environ.get("INIT"):
    src = torch.load(os.environ["INIT"])
    with torch.no_grad():
        for n in L.phi: L.phi[n].copy_(src[n])
hist = []
for i in range(its):
    m = L.step()
    hist.append((m.get('meta_grad_norm', 0), m['reward'], m.get('before_entropy', 0), m['entropy']))
h = np.array(hist[-20:])
torch.save(L.phi, f"runs/experiments/phi_{tag}.pt")
print(f"{v} | last20 mgn={h[:,0].mean():.2f} trainR={h[:,1].mean():.1f} Hphi={h[:,2].mean():.2f} Hth={h[:,3].mean():.2f} | {time.time()-t0:.0f}s", flush=True)
f = lambda s: f"R={s['reward']:6.1f} d={s['data_collected']:.2f} s={s['success_rate']:.2f} lost={s['cause_lost']:.2f}"
for e in evs:
    e = dict(e); alr = e.pop("lr", 0.02)
    lc = LossConfig(**{**dict(gamma=tc.gamma, reward_to_go=tc.reward_to_go, baseline=tc.baseline, entropy_coef=tc.entropy_coef), **e})
    res = evaluate(L.cfg, val, L.phi, updates=20, episodes=20, lr=alr, eval_episodes=20, seed=5, loss_cfg=lc).summary()
    print(f"   adapt {e} lr={alr}: {f(res)}", flush=True)
nou = evaluate(L.cfg, val, L.phi, updates=0, eval_episodes=20, seed=5).summary()
print(f"   no-update: {f(nou)}", flush=True)
