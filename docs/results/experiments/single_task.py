import sys, time, json, numpy as np, torch
torch.set_num_threads(1)
from uavswarm import WorldConfig, TaskSampler
import agents.loss as AL
from agents.loss import LossConfig
from agents.adapt import adapt
from agents.rollout import rollout
from agents.policy import init_params, PolicySpec

NORM = {"on": False}
_orig = AL.returns
def returns_norm(rewards, mask, gamma, reward_to_go=False):
    g = _orig(rewards, mask, gamma, reward_to_go)
    if NORM["on"]:
        m = mask.to(g.dtype)
        n = m.sum((1, 2), keepdim=True).clamp(min=1)
        mu = (g * m).sum((1, 2), keepdim=True) / n
        sd = (((g - mu) ** 2 * m).sum((1, 2), keepdim=True) / n).sqrt()
        g = (g - mu) / (sd + 1e-6) * m
    return g
AL.returns = returns_norm

cfg = WorldConfig()
tasks = TaskSampler(cfg).sample(20, seed=1)
N = int(sys.argv[1])
for v in json.loads(sys.argv[2]):
    t0 = time.time()
    v = dict(v); lr = v.pop("lr", 0.02); NORM["on"] = v.pop("norm", False)
    lc = LossConfig(**v)
    spec = PolicySpec.for_collector(cfg)
    phi = init_params(spec, 1, seed=123)
    res = adapt(cfg, tasks, phi, updates=N, episodes=20, lr=lr, seed=3, loss_cfg=lc, final_rollout=False)
    ev = rollout(cfg, tasks, res.params, 20, 9, greedy=True).summary()
    ent = res.entropy_curve[-1].mean()
    cur = res.curve.mean(1)
    print(f"lr={lr} norm={NORM['on']} {v} | sampled R@{N//4},{N//2},{N}: {cur[N//4-1]:.1f} {cur[N//2-1]:.1f} {cur[-1]:.1f} H={ent:.2f} | greedy R={ev['reward']:.1f} d={ev['data_collected']:.2f} s={ev['success_rate']:.2f} lost={ev['cause_lost']:.2f} dl={ev.get('cause_deadline',0):.2f} | {time.time()-t0:.0f}s", flush=True)
