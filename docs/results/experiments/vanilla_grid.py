import time, sys, numpy as np, torch, itertools
from uavswarm import WorldConfig, TaskSampler
from agents.policy import PolicySpec, init_params, leaf
from agents.rollout import rollout
from agents.loss import reinforce_loss, LossConfig
torch.set_num_threads(1)
cfg = WorldConfig()
spec = PolicySpec.for_collector(cfg)
def run(task, lr, gamma, rtg, base, iters=300, seed=0):
    lc = LossConfig(gamma=gamma, reward_to_go=rtg, baseline=base)
    p = leaf(init_params(spec, 1, seed=seed))
    opt = torch.optim.Adam(p.values(), lr=lr)
    for it in range(iters):
        b = rollout(cfg, [task], p, 20, seed=it)
        loss, info = reinforce_loss(p, b, lc)
        opt.zero_grad(); loss.sum().backward(); opt.step()
    g = rollout(cfg, [task], p, 50, seed=10**6, greedy=False).summary()
    return g
tasks = TaskSampler(cfg).sample(3, seed=3)
for lr, gamma, rtg, base in itertools.product([0.02, 0.005], [0.9, 0.99], [False, True], [False, True]):
    rs=[run(t, lr, gamma, rtg, base) for t in tasks]
    print(f"lr={lr} g={gamma} rtg={rtg:d} base={base:d}: R={np.mean([r['reward'] for r in rs]):6.1f} succ={np.mean([r['success_rate'] for r in rs]):.2f} data={np.mean([r['data_collected'] for r in rs]):.2f}", flush=True)
