"""How well a checkpoint's collision head predicts collisions, on φ's own sampled episodes.

    python docs/results/paper_avoid/levers/head_check.py CHECKPOINT [SCENARIO] [TASKS] [EPISODES]

Plays φ (no adaptation, actions sampled, as in training) on TASKS unseen evaluation tasks ×
EPISODES episodes of the scenario's world and prints, over the flown slots in which a UAV was
sensed (encounters): the positives (slots that ended the episode in a collision), the mean
predicted P(collision) of the taken action on positive and negative slots, the AUC of the
taken action's collision logit, and the mean penalty β·softplus(c) of the straight action
(action 0) against the mean over the actions.  Then the greedy collision rate of φ with the
head (as played) and without it (its keys removed: the policy's own logits h), on the same
episodes.
"""

import sys

import numpy as np
import torch

from agents.checkpoint import load_checkpoint
from agents.loss import collision_labels
from agents.policy import HEAD_NAMES, collision_logits
from agents.rollout import rollout
from scenarios.scenario import load_scenario
from uavswarm.layout import observation_layout


def auc(score: np.ndarray, y: np.ndarray) -> float:
    """Probability that a positive slot scores above a negative one (ties count half)."""
    order = np.argsort(score, kind="stable")
    ranks = np.empty(len(score))
    ranks[order] = np.arange(1, len(score) + 1)
    pos = y > 0.5
    n1, n0 = pos.sum(), (~pos).sum()
    return float((ranks[pos].sum() - n1 * (n1 + 1) / 2) / max(n1 * n0, 1))


def main() -> None:
    path = sys.argv[1]
    scn = load_scenario(sys.argv[2] if len(sys.argv) > 2 else "paper_avoid_safe")
    n_tasks = int(sys.argv[3]) if len(sys.argv) > 3 else 40
    episodes = int(sys.argv[4]) if len(sys.argv) > 4 else 20
    ck = load_checkpoint(path)
    cfg = scn.world.replace(knows_center=ck.cfg.knows_center)
    tasks = scn.task_sets()["eval"][:n_tasks]
    batch = rollout(cfg, tasks, ck.params, episodes, 7)
    K, M, T, D = batch.obs.shape
    with torch.no_grad():
        c = collision_logits({n: v.expand(K, *v.shape[1:]) for n, v in ck.params.items()},
                             batch.obs.reshape(K, M * T, D)).view(K, M, T, -1)
    y = collision_labels(batch)
    lay = observation_layout(cfg, "collector")
    sensed = torch.zeros_like(batch.mask)
    for k in range(lay.max_sensed):
        sensed |= batch.obs[..., lay.slot(k).present] > 0.5
    sel = (batch.mask & sensed).numpy()
    ca = c.gather(-1, batch.actions.unsqueeze(-1)).squeeze(-1).numpy()[sel]
    yy = y.numpy()[sel]
    p = 1 / (1 + np.exp(-ca))
    beta = float(ck.params["cbeta"].flatten()[0])
    pen = beta * torch.nn.functional.softplus(c).numpy()[sel]
    print(f"{path}: {int(sel.sum())} encounter slots, {int(yy.sum())} collisions "
          f"(all flown slots: {int(y.sum())}); P(collision | taken action) "
          f"{p[yy > 0.5].mean():.3f} on collision slots, {p[yy < 0.5].mean():.3f} on others; "
          f"AUC {auc(ca, yy):.3f}; penalty of action 0 {pen[:, 0].mean():.2f}, mean over "
          f"actions {pen.mean():.2f} (beta {beta:g})")
    plain = {n: v for n, v in ck.params.items() if n not in HEAD_NAMES}
    for name, params in (("with head", ck.params), ("without head", plain)):
        ev = rollout(cfg, tasks, params, episodes, 11, greedy=True)
        s = ev.summary()
        print(f"  greedy {name}: collision {100 * s['cause_collision']:.1f} %, lost "
              f"{100 * s['cause_lost']:.1f} %, data {s['data_collected']:.2f}, per encounter "
              f"{100 * s['cause_collision'] / s['encounters']:.1f} %")


if __name__ == "__main__":
    main()
