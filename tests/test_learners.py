"""The learners: FOMAML's meta-gradient, second-order MAML against finite differences,
Reptile's step, joint learning, resumption, a learning smoke test, and the decentralised
multi-agent learners (TrainConfig's validation: tests/test_config.py)."""

import copy
import dataclasses

import numpy as np
import pytest
import torch

from agents.checkpoint import load_checkpoint, save_checkpoint
from agents.learners import ALGOS, LEARNERS, TrainConfig, make_learner
from agents.learners.base import MetaStep
from agents.learners.decentralised import AgentGroup, DecentralisedLearners, pursuit_groups
from agents.learners.maml import inner_sgd
from agents.loss import reinforce_loss
from agents.policy import PolicySpec, init_params, select
from agents.rollout import rollout
from uavswarm import ConfigError, TaskSampler, WorldConfig

CFG = WorldConfig(horizon=15)
TASKS = TaskSampler(CFG).sample(6, seed=0)
TINY = dict(meta_batch=3, inner_updates=3, episodes=4, hidden=(8, 6))


def clone(p):
    return {n: v.detach().clone() for n, v in p.items()}


def world_for(algo):
    """CFG, with an intruder reward for 'pursuit' (whose intruders learn from it)."""
    return CFG.replace(intruder_reward="pursue") if algo == "pursuit" else CFG


def build(algo):
    """The learner of ``algo`` on TINY ('agents': one fomaml group of every collector, whose
    own tests are tests/test_groups.py)."""
    groups = [{"name": "collectors", "algo": "fomaml", "role": "collector", "indices": [0]}]
    return make_learner(world_for(algo), TASKS, TrainConfig(algo=algo, **TINY),
                        **({"groups": groups} if algo == "agents" else {}))


def test_make_learner_variants():
    for algo in ALGOS:
        L = build(algo)
        assert isinstance(L, LEARNERS[algo])
        assert L.iteration == 0 and L.phi["w1"].shape[0] == 1
        assert L.cfg.knows_center == (algo == "joint-center")
        assert L.tasks == (TASKS[:1] if algo == "vanilla" else TASKS)
        assert LEARNERS[algo].task_set == ("figure" if algo == "vanilla" else "train")
        assert list(L.extra_policies()) == (["intruders.pt"] if algo == "pursuit" else [])
    with pytest.raises(ConfigError, match="needs the agent groups"):
        make_learner(CFG, TASKS, TrainConfig(algo="agents"))
    jc = make_learner(CFG, TASKS, TrainConfig(algo="joint-center"))
    assert jc.spec.obs_dim == make_learner(CFG, TASKS, TrainConfig(algo="joint")).spec.obs_dim + 2


def test_pursuit_needs_intruders_with_a_reward():
    tc = TrainConfig(algo="pursuit", **TINY)
    with pytest.raises(ConfigError, match="needs intruders"):
        make_learner(CFG.replace(intruders=0, intruder_reward="pursue"), TASKS, tc)
    with pytest.raises(ConfigError, match="needs an intruder reward"):
        make_learner(CFG, TASKS, tc)
    L = make_learner(world_for("pursuit"), TASKS, tc)
    ((spec, params, meta),) = L.extra_policies().values()
    assert spec.layout.startswith("intruder") and params is L.params["intruders"]
    assert meta == {"role": "intruder"}


@pytest.mark.parametrize("algo", list(LEARNERS))
def test_every_learner_steps_and_logs(algo):
    L = build(algo)
    phi0 = clone(L.phi)
    m = L.step()
    for key in ("reward", "data_collected", "success_rate", "entropy", "cause_goal",
                "cause_collision", "cause_lost", "cause_deadline", "seconds"):
        assert np.isfinite(m[key]), key
    causes = m["cause_goal"] + m["cause_collision"] + m["cause_lost"] + m["cause_deadline"]
    assert causes == pytest.approx(1.0)
    assert L.iteration == 1 and not torch.equal(phi0["w1"], L.phi["w1"])


# ------------------------------------------------------------------------------ the algorithms
def per_task_gradient(theta, batch, k, loss_cfg):
    """∇L_Tk at θ_k on task k's data, computed on a K = 1 copy alone."""
    one = {n: v.requires_grad_(True) for n, v in select(theta, k).items()}
    loss, _ = reinforce_loss(one, batch.subset(tasks=k), loss_cfg)
    return dict(zip(one, torch.autograd.grad(loss.sum(), list(one.values()))))


def test_fomaml_meta_gradient_is_mean_of_last_inner_gradients():
    L = make_learner(CFG, TASKS, TrainConfig(**TINY, meta_lr=0.5))
    L.record = True
    phi0 = clone(L.phi)
    L.step()
    theta, batch = L.last["theta"], L.last["batch"]
    assert not torch.allclose(theta["w3"][0], phi0["w3"][0])  # the I − 1 inner updates moved θ
    assert not torch.allclose(theta["w3"][0], theta["w3"][1])  # ... differently per task
    gs = [per_task_gradient(theta, batch, k, L.loss_cfg) for k in range(3)]
    for n in phi0:
        mean_g = sum(g[n] for g in gs) / 3
        # the sign fix: φ moves *down* the mean gradient
        torch.testing.assert_close(L.phi[n], phi0[n] - 0.5 * mean_g, rtol=1e-4, atol=1e-6)


def record_batches(learner) -> list:
    """Make ``learner.collect`` also append every rollout it returns to the list returned."""
    seen, collect = [], learner.collect

    def recording(*args, **kwargs):
        seen.append(collect(*args, **kwargs))
        return seen[-1]

    learner.collect = recording
    return seen


def test_fomaml_all_meta_gradient_averages_the_whole_inner_loop():
    """meta_gradient='all': with α = 0 every θ_i^j is φ, so the meta-gradient is the mean over
    the I batches (the I − 1 inner ones and D′) and the K tasks of ∇L at φ."""
    L = make_learner(CFG, TASKS, TrainConfig(**TINY, meta_lr=0.5, inner_lr=0.0,
                                             meta_gradient="all"))
    seen = record_batches(L)
    phi0 = clone(L.phi)
    L.step()
    assert len(seen) == TINY["inner_updates"]
    theta = {n: v.expand(3, *v.shape[1:]) for n, v in phi0.items()}
    gs = [per_task_gradient(theta, b, k, L.loss_cfg) for b in seen for k in range(3)]
    for n in phi0:
        mean_g = sum(g[n] for g in gs) / len(gs)
        torch.testing.assert_close(L.phi[n], phi0[n] - 0.5 * mean_g, rtol=1e-4, atol=1e-6)
    # with one inner update there is no inner loop: 'all' is 'last'
    a, b = (make_learner(CFG, TASKS, TrainConfig(**{**TINY, "inner_updates": 1},
                                                 meta_gradient=m)) for m in ("all", "last"))
    a.step(), b.step()
    for n in a.phi:
        assert torch.equal(a.phi[n], b.phi[n])


def test_fomaml_first_plus_last_and_per_task_meta_steps():
    """'first+last' with α = 0: g_i + ∇L(φ; D_i⁰), both at φ; 'per_task' with SGD makes K
    steps of β·g_i, which is one step of K·β on the mean."""
    L = make_learner(CFG, TASKS, TrainConfig(**TINY, meta_lr=0.5, inner_lr=0.0,
                                             meta_gradient="first+last"))
    seen = record_batches(L)
    phi0 = clone(L.phi)
    L.step()
    theta = {n: v.expand(3, *v.shape[1:]) for n, v in phi0.items()}
    gs = [per_task_gradient(theta, b, k, L.loss_cfg) for b in (seen[0], seen[-1])
          for k in range(3)]
    for n in phi0:
        step = sum(g[n] for g in gs) / 3  # mean over tasks of (first + last)
        torch.testing.assert_close(L.phi[n], phi0[n] - 0.5 * step, rtol=1e-4, atol=1e-6)
    per, mean = (make_learner(CFG, TASKS, TrainConfig(**TINY, meta_lr=lr, meta_steps=m))
                 for m, lr in (("per_task", 0.1), ("mean", 0.3)))
    per.step(), mean.step()
    for n in per.phi:
        torch.testing.assert_close(per.phi[n], mean.phi[n], rtol=1e-4, atol=1e-6)


def test_the_meta_steps_foreach_adam_is_the_per_tensor_adam():
    """``MetaStep``'s Adam runs its foreach form: φ and the moments after many per-task steps
    of gradients of every scale are those of torch's per-tensor Adam, bit for bit; a state
    saved without the setting (foreach=None) resumes foreach, with the same values."""
    phi = init_params(PolicySpec(7, 5, (6, 4)), 1, seed=0)
    ref = {n: v.clone().requires_grad_(True) for n, v in phi.items()}
    meta, adam = MetaStep(phi, "adam", 0.01), torch.optim.Adam(list(ref.values()), lr=0.01)
    rng = torch.Generator().manual_seed(0)
    for i in range(60):
        g = {n: torch.randn(v.shape, generator=rng) * 10.0 ** (i % 5 - 2) for n, v in phi.items()}
        meta(g)
        for n, v in ref.items():
            v.grad = g[n].clone()
        adam.step()
        if i == 30:
            meta.load_state_dict(copy.deepcopy(adam.state_dict()))  # foreach=None there
            assert meta.adam.param_groups[0]["foreach"] is True
    for n in phi:
        assert torch.equal(phi[n], ref[n].detach()), n
        assert torch.equal(meta.adam.state[phi[n]]["exp_avg_sq"], adam.state[ref[n]]["exp_avg_sq"])


def maml_objective(phi, inner_batches, outer, lr, loss_cfg, K):
    """(1/K) Σ_k L_Tk(θ_k^{I−1}(φ); D′_k) on fixed data, as a plain function of φ."""
    theta = {n: v.detach().requires_grad_(True).expand(K, *v.shape[1:]) for n, v in phi.items()}
    for b in inner_batches:
        theta, _ = inner_sgd(theta, b, lr, loss_cfg, create_graph=True)
    return reinforce_loss(theta, outer, loss_cfg)[0].mean()


def to_double(batch):
    return dataclasses.replace(batch, obs=batch.obs.double(), rewards=batch.rewards.double())


def test_maml_gradient_matches_finite_differences():
    """Second-order MAML's meta-gradient is the derivative of the meta-loss through the inner
    SGD steps (data fixed): checked against central differences in float64, and it differs
    from the first-order gradient (so the Hessian terms are really there)."""
    tc = TrainConfig(algo="maml", meta_batch=2, inner_updates=3, episodes=3, hidden=(5, 4),
                     inner_lr=0.05, meta_lr=1.0)
    L = make_learner(CFG, TASKS, tc)
    L.record = True
    phi0 = clone(L.phi)
    L.step()
    grad = {n: phi0[n] - L.phi[n] for n in phi0}  # β = 1, SGD
    inner = [to_double(b) for b in L.last["inner_batches"]]
    outer = to_double(L.last["batch"])
    phi_d = {n: v.double() for n, v in phi0.items()}
    F = lambda p: maml_objective(p, inner, outer, tc.inner_lr, L.loss_cfg, 2).item()
    # first-order (FOMAML) gradient at the same θ^{I−1}: no Hessian terms
    theta = {n: v.clone().requires_grad_(True).expand(2, *v.shape[1:]) for n, v in phi_d.items()}
    for b in inner:
        theta, _ = inner_sgd(theta, b, tc.inner_lr, L.loss_cfg, create_graph=False)
    theta = {n: v.detach().requires_grad_(True) for n, v in theta.items()}
    lo = reinforce_loss(theta, outer, L.loss_cfg)[0].mean()
    first = {n: g.sum(0, keepdim=True)
             for n, g in zip(theta, torch.autograd.grad(lo, list(theta.values())))}
    g = torch.Generator().manual_seed(0)
    h = 1e-5
    for _ in range(3):
        v = {n: torch.randn(x.shape, generator=g, dtype=torch.float64) for n, x in phi_d.items()}
        fd = (F({n: phi_d[n] + h * v[n] for n in v}) - F({n: phi_d[n] - h * v[n] for n in v})) / (
            2 * h)
        an = sum(float((grad[n].double() * v[n]).sum()) for n in v)
        fo = sum(float((first[n] * v[n]).sum()) for n in v)
        assert an == pytest.approx(fd, rel=2e-3, abs=1e-4)
        assert abs(fo - fd) > 20 * abs(an - fd) + 1e-4


def test_reptile_moves_phi_towards_adapted_params():
    L = make_learner(CFG, TASKS, TrainConfig(algo="reptile", **TINY, reptile_lr=0.25))
    L.record = True
    phi0 = clone(L.phi)
    L.step()
    theta = L.last["theta"]
    for n in phi0:
        want = phi0[n] + 0.25 * (theta[n].detach() - phi0[n]).mean(0, keepdim=True)
        torch.testing.assert_close(L.phi[n], want, rtol=1e-5, atol=1e-7)


def test_joint_sgd_is_algorithm_2():
    """joint_mode='sequential', SGD: K updates φ ← φ − α2·∇L_Ti(φ), each on fresh episodes of
    T_i played with the φ of the moment — replayed here from the same random stream."""
    tc = TrainConfig(algo="joint", joint_mode="sequential", joint_optimizer="sgd",
                     joint_lr=0.01, **TINY)
    L = make_learner(CFG, TASKS, tc)
    phi = clone(L.phi)
    L.step()
    rng = np.random.default_rng([tc.seed, 0])
    tasks = [TASKS[i] for i in rng.choice(len(TASKS), size=3, replace=False)]
    for task in tasks:
        batch = rollout(CFG, [task], phi, tc.episodes, rng)
        g = per_task_gradient(phi, batch, 0, L.loss_cfg)
        phi = {n: phi[n] - 0.01 * g[n] for n in phi}
    for n in phi:
        torch.testing.assert_close(L.phi[n], phi[n], rtol=1e-5, atol=1e-7)


# ------------------------------------------------------------------------------ resumption
RESUME = [("fomaml", {}), ("fomaml", {"meta_optimizer": "adam"}), ("joint", {}),
          ("vanilla", {}), ("maml", {"inner_updates": 2}), ("reptile", {"meta_optimizer": "adam"})]


@pytest.mark.parametrize("algo, extra", RESUME)
def test_resume_is_bit_exact(algo, extra, tmp_path):
    tc = TrainConfig(algo=algo, **{**TINY, **extra})
    straight = make_learner(CFG, TASKS, tc)
    for _ in range(4):
        straight.step()
    first = make_learner(CFG, TASKS, tc)
    for _ in range(2):
        first.step()
    save_checkpoint(tmp_path / "ck.pt", spec=first.spec, cfg=first.cfg, params=first.phi,
                    learner_state=first.state_dict())
    ck = load_checkpoint(tmp_path / "ck.pt")
    resumed = make_learner(ck.cfg, TASKS, tc)
    resumed.load_state_dict(ck.learner_state)
    assert resumed.iteration == 2
    for _ in range(2):
        resumed.step()
    for n in straight.phi:
        assert torch.equal(straight.phi[n], resumed.phi[n]), n


def test_load_state_checks_algo_and_layout():
    fom = make_learner(CFG, TASKS, TrainConfig(**TINY))
    with pytest.raises(ConfigError, match="algo 'fomaml'"):
        make_learner(CFG, TASKS, TrainConfig(algo="reptile", **TINY)).load_state_dict(
            fom.state_dict())
    other = make_learner(CFG.replace(knows_center=True), TASKS, TrainConfig(**TINY))
    with pytest.raises(ConfigError, match="observation layout"):
        other.load_state_dict(fom.state_dict())


def test_refused_learner_state_leaves_the_learner_unchanged():
    sgd = make_learner(CFG, TASKS, TrainConfig(**TINY))
    sgd.step()
    adam = make_learner(CFG, TASKS, TrainConfig(meta_optimizer="adam", **TINY))
    phi0 = clone(adam.phi)
    with pytest.raises(ConfigError, match="Adam"):
        adam.load_state_dict(sgd.state_dict())
    assert adam.iteration == 0
    for n in phi0:
        assert torch.equal(adam.phi[n], phi0[n]), n


# ------------------------------------------------------------------------------ learning
def random_policy_reward(cfg, task, episodes, seed):
    zero = {n: torch.zeros_like(v) for n, v in
            make_learner(cfg, [task], TrainConfig(algo="vanilla")).phi.items()}
    return rollout(cfg, [task], zero, episodes, seed).episode_return.mean()


def test_vanilla_beats_a_random_policy_on_its_task():
    cfg = WorldConfig()
    task = TaskSampler(cfg).sample(1, seed=3)[0]
    L = make_learner(cfg, [task], TrainConfig(algo="vanilla", episodes=10, seed=1))
    for _ in range(40):
        L.step()
    trained = rollout(cfg, [task], L.phi, 100, seed=99).episode_return.mean()
    random = random_policy_reward(cfg, task, 100, seed=99)
    assert random < 0 and trained > random + 25


# ------------------------------------------------------------------------------ multi-agent
def test_decentralised_learners_train_side_by_side(tmp_path):
    cfg = CFG.replace(intruder_reward="pursue")
    tc = TrainConfig(meta_batch=2, episodes=4, hidden=(8, 6))
    groups = pursuit_groups(cfg, each=True)
    ma = DecentralisedLearners(cfg, TASKS, groups, tc)
    assert set(ma.params) == {"datacollector", "intruder0", "intruder1", "intruder2"}
    before = {n: clone(p) for n, p in ma.params.items()}
    m = ma.step()
    for name in ("intruder0", "intruder1", "intruder2"):
        assert np.isfinite(m[f"{name}_reward"]) and np.isfinite(m[f"{name}_entropy"])
    # the collector learns; an intruder moves exactly when it hit the collector (without a hit
    # its reward, and so its gradient and Adam step, is zero)
    for n, p in ma.params.items():
        learns = n == "datacollector" or m[f"{n}_hit_rate"] > 0
        assert torch.equal(p["w1"], before[n]["w1"]) != learns, n
    ma.step()
    state = ma.state_dict()
    again = DecentralisedLearners(cfg, TASKS, groups, tc)
    again.load_state_dict(state)
    a, b = ma.step(), again.step()
    assert a["reward"] == b["reward"]
    for n in ma.params:
        assert torch.equal(ma.params[n]["w3"], again.params[n]["w3"])


def test_refused_decentralised_state_leaves_the_learners_unchanged():
    cfg = CFG.replace(intruder_reward="pursue")
    tc = TrainConfig(meta_batch=2, episodes=4, hidden=(8, 6))
    ma = DecentralisedLearners(cfg, TASKS, pursuit_groups(cfg, each=True), tc)
    ma.step()
    state = ma.state_dict()
    state["layouts"]["intruder2"] = "intruder/v0"  # the last group does not fit
    fresh = DecentralisedLearners(cfg, TASKS, pursuit_groups(cfg, each=True), tc)
    before = {n: clone(p) for n, p in fresh.params.items()}
    with pytest.raises(ConfigError, match="intruder2"):
        fresh.load_state_dict(state)
    assert fresh.iteration == 0
    for n, p in fresh.params.items():
        assert torch.equal(p["w1"], before[n]["w1"]), n


def test_decentralised_groups_are_checked():
    with pytest.raises(ConfigError, match="already in another group"):
        DecentralisedLearners(CFG, TASKS, [AgentGroup("c"), AgentGroup("a", "intruder", (0,)),
                                           AgentGroup("b", "intruder", (0, 1))])
    with pytest.raises(ConfigError, match="exactly one collector"):
        DecentralisedLearners(CFG, TASKS, [AgentGroup("a", "intruder")])
    with pytest.raises(ConfigError, match="at least one training task"):
        DecentralisedLearners(CFG, [], pursuit_groups(CFG))


def test_pursuing_intruders_that_hit_the_collector_learn():
    """In a crowded world the intruders hit the collector; each intruder group with hits gets a
    non-zero policy gradient and its parameters move, the others keep theirs (in the sparse
    world of the side-by-side test above no intruder hits)."""
    cfg = WorldConfig(horizon=10, area_size=25.0, final_area_size=5.0, intruders=4,
                      uav_radius=2.0, intruder_step=5.0, intruder_reward="pursue")
    tasks = TaskSampler(cfg).sample(2, seed=1)
    tc = TrainConfig(meta_batch=2, episodes=16, hidden=(8, 6))
    ma = DecentralisedLearners(cfg, tasks, pursuit_groups(cfg, each=True), tc)
    before = {n: clone(p) for n, p in ma.params.items()}
    m = ma.step()
    hit = [n for n in ma.params if n != "datacollector" and m[f"{n}_hit_rate"] > 0]
    assert hit, "the crowded world should produce hits"
    for n in ma.params:
        moved = not torch.equal(ma.params[n]["w3"], before[n]["w3"])
        assert moved == (n == "datacollector" or n in hit), n


def test_decentralised_fixed_intruder_policy_plays_only_the_free_intruders():
    """One ``Policy`` given for the intruders plays those no group learns (its docstring): a
    group learning intruder 0 beside a Pursuer for the rest trains, instead of the rollout
    refusing intruder 0 as named twice."""
    from agents.baselines import Pursuer
    from agents.learners.base import free_intruder_policies
    from agents.learners.decentralised import AgentGroup, DecentralisedLearners
    cfg = WorldConfig(intruder_reward="pursue")
    tasks = TaskSampler(cfg).sample(4, seed=0)
    groups = [AgentGroup("collector"), AgentGroup("hunter", "intruder", (0,))]
    pursuer = Pursuer(cfg)
    ma = DecentralisedLearners(cfg, tasks, groups, TrainConfig(meta_batch=2, episodes=2),
                               intruder_policies=pursuer)
    assert "hunter_reward" in ma.step()
    assert free_intruder_policies(pursuer, {0: None}, 3) == {1: pursuer, 2: pursuer}
    assert free_intruder_policies(pursuer, {0: None, 1: None, 2: None}, 3) is None
    assert free_intruder_policies(pursuer, {}, 3) is pursuer
