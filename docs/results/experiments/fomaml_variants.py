import sys, time, json, numpy as np, torch
torch.set_num_threads(1)
from uavswarm import WorldConfig, TaskSampler
from agents.learners import TrainConfig, make_learner
from agents.adapt import evaluate
from agents.policy import init_params
cfg = WorldConfig()
ts = TaskSampler(cfg)
train = ts.sample(100, seed=0); val = ts.sample(50, seed=1)
its = int(sys.argv[1]); variants = json.loads(sys.argv[2])
for v in variants:
    t0 = time.time()
    tc = TrainConfig(**{k: x for k, x in v.items() if k != "alr"})
    alr = v.get("alr", tc.inner_lr)
    L = make_learner(cfg, train, tc)
    hist = []
    for i in range(its):
        m = L.step()
        hist.append((m.get('meta_grad_norm', 0), m['reward'], m.get('before_entropy', 0), m['entropy']))
    h = np.array(hist[-20:])
    lc = tc.loss
    res = evaluate(L.cfg, val, L.phi, updates=20, episodes=20, lr=alr, eval_episodes=20, seed=5, loss_cfg=lc).summary()
    nou = evaluate(L.cfg, val, L.phi, updates=0, eval_episodes=20, seed=5, loss_cfg=lc).summary()
    scr = evaluate(L.cfg, val, init_params(L.spec, 1, seed=123), updates=20, episodes=20, lr=alr, eval_episodes=20, seed=5, loss_cfg=lc).summary()
    f = lambda s: f"R={s['reward']:6.1f} d={s['data_collected']:.2f} s={s['success_rate']:.2f}"
    print(f"{v} | last20 mgn={h[:,0].mean():.2f} trainR={h[:,1].mean():.1f} Hphi={h[:,2].mean():.2f} Hth={h[:,3].mean():.2f} | adapted {f(res)} | no-upd {f(nou)} | scratch {f(scr)} | {time.time()-t0:.0f}s", flush=True)
