"""The stacked policy (K task copies in one batched forward) against K separate torch models,
the stacked Adam against K separate Adams, ``TorchPolicy``, and the rollout on the core
(shapes, masks, seeding, learned and recorded intruders)."""

import numpy as np
import pytest
import torch
from torch import nn

from agents import _kernels
from agents.policy import (
    Actor,
    GumbelNoise,
    PolicySpec,
    TorchPolicy,
    check_params,
    init_params,
    leaf,
    logits,
    repeat_params,
    sample_actions,
    select,
)
from agents.rollout import rollout
from uavswarm import CAUSES, ConfigError, TaskSampler, WorldConfig
from uavswarm.core import collector_obs_dim, intruder_obs_dim

K = 3
SPEC = PolicySpec(obs_dim=7, n_actions=5, hidden=(6, 4))


def separate_models(params) -> list[nn.Sequential]:
    """K independent ``nn.Linear`` stacks holding the stacked copies' values."""
    models = []
    for k in range(K):
        m = nn.Sequential(nn.Linear(7, 6), nn.ReLU(), nn.Linear(6, 4), nn.ReLU(),
                          nn.Linear(4, 5))
        with torch.no_grad():
            for i, lin in enumerate(m[::2], start=1):
                lin.weight.copy_(params[f"w{i}"][k].T)
                lin.bias.copy_(params[f"b{i}"][k, 0])
        models.append(m)
    return models


def task_loss(lg: torch.Tensor, target: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
    """A REINFORCE-shaped loss: −mean(w · log π(target))."""
    lp = torch.log_softmax(lg, -1).gather(-1, target[..., None])[..., 0]
    return -(weight * lp).mean()


def test_stacked_forward_equals_separate_models():
    params = init_params(SPEC, K, seed=0)
    obs = torch.randn(K, 11, 7)
    out = logits(params, obs)
    for k, m in enumerate(separate_models(params)):
        torch.testing.assert_close(out[k], m(obs[k]), rtol=1e-5, atol=1e-6)


def test_stacked_adam_equals_k_separate_adams():
    """One Adam over the stacked tensors, loss summed over tasks == K models with K Adams,
    step after step (each task its own data, so the copies drift apart)."""
    theta = leaf(init_params(SPEC, K, seed=1))
    models = separate_models(theta)
    opt = torch.optim.Adam(list(theta.values()), lr=0.05)
    opts = [torch.optim.Adam(m.parameters(), lr=0.05) for m in models]
    g = torch.Generator().manual_seed(2)
    for _ in range(6):
        obs = torch.randn(K, 13, 7, generator=g)
        target = torch.randint(0, 5, (K, 13), generator=g)
        weight = torch.randn(K, 13, generator=g) * torch.arange(1, K + 1)[:, None]
        lg = logits(theta, obs)
        opt.zero_grad()
        sum(task_loss(lg[k], target[k], weight[k]) for k in range(K)).backward()
        opt.step()
        for k, (m, o) in enumerate(zip(models, opts)):
            o.zero_grad()
            task_loss(m(obs[k]), target[k], weight[k]).backward()
            o.step()
    for k, m in enumerate(models):
        for i, lin in enumerate(m[::2], start=1):
            torch.testing.assert_close(theta[f"w{i}"][k].T, lin.weight, rtol=1e-5, atol=1e-6)
            torch.testing.assert_close(theta[f"b{i}"][k, 0], lin.bias, rtol=1e-5, atol=1e-6)
    assert not torch.allclose(theta["w1"][0], theta["w1"][1])  # they did learn different things


def test_init_like_nn_linear_and_copies():
    p = init_params(SPEC, 2, seed=0)
    assert p["w1"].shape == (2, 7, 6) and p["b3"].shape == (2, 1, 5)
    assert p["w1"].abs().max() <= 1 / 7 ** 0.5
    assert not torch.equal(p["w1"][0], p["w1"][1])
    torch.testing.assert_close(init_params(SPEC, 2, seed=0)["w2"], p["w2"])
    r = repeat_params(select(p, 1), 4)
    assert r["w1"].shape == (4, 7, 6) and torch.equal(r["w1"][3], p["w1"][1])
    check_params(r, SPEC)
    with pytest.raises(ValueError, match="w2 has shape"):
        check_params({**r, "w2": torch.zeros(1, 3, 3)}, SPEC)


def test_torch_policy_greedy_and_sampling():
    p = init_params(SPEC, 1, seed=3)
    obs = np.random.default_rng(0).standard_normal((50, 7)).astype(np.float32)
    greedy = TorchPolicy(p, SPEC).act(obs, np.random.default_rng(0))
    np.testing.assert_array_equal(greedy, logits(p, torch.from_numpy(obs)[None])[0].argmax(-1))
    a = TorchPolicy(p, SPEC, greedy=False).act(obs, np.random.default_rng(1))
    assert a.shape == (50,) and a.dtype == np.int64 and 0 <= a.min() and a.max() < 5
    with pytest.raises(ValueError, match="observations"):
        TorchPolicy(p, SPEC).act(obs[:, :3], np.random.default_rng(0))


def test_one_sampling_function_draws_from_the_softmax():
    """``sample_actions`` (Gumbel-max) is what the rollout and ``TorchPolicy`` both sample
    with: its frequencies are softmax(logits), and ``TorchPolicy`` draws through it from a
    generator seeded by one draw of its ``rng``."""
    lg = torch.tensor([[2.0, 0.0, -1.0, 1.0, -3.0]]).expand(40000, 5)
    a = sample_actions(lg, torch.Generator().manual_seed(0))
    freq = np.bincount(a.numpy(), minlength=5) / len(a)
    np.testing.assert_allclose(freq, torch.softmax(lg[0], -1).numpy(), atol=0.01)
    assert torch.equal(sample_actions(lg[:3], None, greedy=True), torch.zeros(3, dtype=torch.long))
    p = init_params(SPEC, 1, seed=3)
    obs = np.random.default_rng(0).standard_normal((50, 7)).astype(np.float32)
    seed = int(np.random.default_rng(5).integers(2 ** 62))
    want = sample_actions(logits(p, torch.from_numpy(obs)[None])[0],
                          torch.Generator().manual_seed(seed))
    got = TorchPolicy(p, SPEC, greedy=False).act(obs, np.random.default_rng(5))
    np.testing.assert_array_equal(got, want.numpy())


def test_actor_is_sample_actions_of_logits_bit_for_bit():
    """The rollout's ``Actor`` (buffers reused across calls, in-place steps) draws exactly
    what the textbook Gumbel-max ``argmax(lg − log(−log U))`` on ``logits`` draws, for K
    stacked copies and for one copy expanded to K, greedy or sampled."""
    obs = [torch.randn(K, 9, 7) for _ in range(4)]
    stacked = init_params(SPEC, K, seed=1)
    expanded = {n: v.expand(K, *v.shape[1:]) for n, v in init_params(SPEC, 1, seed=2).items()}
    for p in (stacked, expanded):
        for greedy in (False, True):
            actor, ref = Actor(p, torch.Generator().manual_seed(4), greedy), \
                torch.Generator().manual_seed(4)
            for o in obs + obs:  # the second pass reuses the buffers
                lg = logits(p, o)
                u = torch.rand(lg.shape, generator=ref).clamp(1e-12, 1.0)
                want = lg.argmax(-1) if greedy else (lg - torch.log(-torch.log(u))).argmax(-1)
                assert torch.equal(actor(o), want)
                if not greedy:
                    assert torch.equal(sample_actions(lg, torch.Generator().manual_seed(9)),
                                       sample_actions(lg, torch.Generator().manual_seed(9),
                                                      noise=torch.empty(lg.shape)))


def test_the_compiled_argmax_is_torchs():
    """``agents._kernels``'s argmax takes torch's choice: the first maximum, a NaN the
    largest (the first NaN), with and without the subtracted noise."""
    rng = np.random.default_rng(0)
    lg = rng.integers(-2, 3, (500, 5)).astype(np.float32)  # many ties
    lg[rng.random(lg.shape) < 0.05] = np.nan
    lg[:3] = np.nan
    u = rng.integers(-1, 2, lg.shape).astype(np.float32)
    out = np.empty(len(lg), np.int64)
    _kernels.argmax(lg, out)
    np.testing.assert_array_equal(out, torch.from_numpy(lg).argmax(-1).numpy())
    _kernels.gumbel_argmax(lg, u, out)
    np.testing.assert_array_equal(out, (torch.from_numpy(lg) - torch.from_numpy(u)).argmax(-1))


def test_gumbel_noise_read_ahead_gives_the_values_of_the_draws_one_by_one():
    """``GumbelNoise`` read ahead (several requests' values drawn and transformed in one
    call, requests straddling the calls) takes exactly the values that ``sample_actions``'
    own draws of the same sizes, one call each, subtract; and two actors sharing one noise
    draw in the order of their calls, as two actors on one generator did."""
    sizes = [int(n) for n in np.random.default_rng(0).integers(1, 3000, 60)]
    ref, got = torch.Generator().manual_seed(7), GumbelNoise(torch.Generator().manual_seed(7),
                                                              ahead=4999)
    for n in sizes:
        u = torch.rand(n, generator=ref)
        u.clamp_(1e-12, 1.0).log_().neg_().log_()
        np.testing.assert_array_equal(got.take(n), u.numpy())
    p, q = init_params(SPEC, K, seed=1), init_params(SPEC, K, seed=2)
    obs = [torch.randn(K, 9, 7) for _ in range(5)]
    g = torch.Generator().manual_seed(3)
    a, b = Actor(p, g), Actor(q, g)
    want = [(a(o), b(o)) for o in obs]
    noise = GumbelNoise(torch.Generator().manual_seed(3), ahead=1000)
    a, b = Actor(p, None, noise=noise), Actor(q, None, noise=noise)
    for o, (wa, wb) in zip(obs, want):
        assert torch.equal(a(o), wa) and torch.equal(b(o), wb)


# ------------------------------------------------------------------------------ rollout
CFG = WorldConfig(horizon=12)
TASKS = TaskSampler(CFG).sample(3, seed=0)
CSPEC = PolicySpec.for_collector(CFG)
ISPEC = PolicySpec.for_intruder(CFG)


def biased(spec: PolicySpec, action: int, k: int = 1):
    """A policy that (almost) always takes ``action``."""
    p = {n: torch.zeros_like(v) for n, v in init_params(spec, k).items()}
    p["b3"][..., action] = 50.0
    return p


def test_the_rollout_plays_on_one_torch_thread_and_restores_the_count():
    """The episode loop runs torch on one thread and gives the caller's count back (also when
    it fails); what it computes there does not depend on the count: the actors' logits and
    noise at one and two threads are the same bits."""
    p = init_params(CSPEC, 3, seed=0)
    torch.set_num_threads(2)
    try:
        a = rollout(CFG, TASKS, p, 4, 1)
        assert torch.get_num_threads() == 2
        with pytest.raises(ConfigError):
            rollout(CFG, TASKS, {0: p, 5: p}, 4, 1)  # refused while building the actors
        with pytest.raises(ValueError):
            rollout(CFG, TASKS, BrokenPolicy(), 4, 1)  # fails inside the loop
        assert torch.get_num_threads() == 2
        obs = torch.rand(20, 80, CSPEC.obs_dim, generator=torch.Generator().manual_seed(0))
        q = init_params(CSPEC, 20, seed=1)
        two = logits(q, obs), GumbelNoise(torch.Generator().manual_seed(2)).take(50000).copy()
    finally:
        torch.set_num_threads(1)
    assert all(torch.equal(getattr(a, f), getattr(rollout(CFG, TASKS, p, 4, 1), f))
               for f in ("obs", "actions", "rewards", "mask"))
    assert torch.equal(two[0], logits(q, obs))
    np.testing.assert_array_equal(two[1], GumbelNoise(torch.Generator().manual_seed(2)).take(50000))


class BrokenPolicy:
    def act(self, obs, rng):
        raise ValueError("broken")


def test_rollout_shapes_mask_and_metrics():
    r = rollout(CFG, TASKS, repeat_params(init_params(CSPEC, 1, seed=0), 3), 4, seed=0)
    K_, M, T, D = r.obs.shape
    assert (K_, M, D) == (3, 4, collector_obs_dim(CFG)) and T <= CFG.horizon
    assert r.actions.shape == r.rewards.shape == r.mask.shape == (3, 4, T)
    np.testing.assert_array_equal(r.length, r.mask.sum(-1).numpy())
    # the mask is a prefix: a collector flies until it ends, then never again
    m = r.mask.numpy()
    assert np.all(m[..., :-1] >= m[..., 1:]) and np.all(m[..., 0])
    np.testing.assert_allclose(r.episode_return, (r.rewards * r.mask).sum(-1).double().numpy(),
                               rtol=1e-5, atol=1e-4)
    assert np.all(r.cause > 0)  # every episode ended, one way or another
    s = r.summary()
    assert sum(s[f"cause_{c}"] for c in CAUSES[1:]) == pytest.approx(1.0)
    # per task: the same metrics, each task's means; counts agree with the rates
    t = r.per_task()
    assert list(t) == list(s) and all(v.shape == (3,) for v in t.values())
    np.testing.assert_array_equal(t["reward"], r.episode_return.mean(1))
    np.testing.assert_array_equal(t["success_rate"], r.success.mean(1))
    for k in s:  # equal episodes per task: the mean of the task means is the overall mean
        assert t[k].mean() == pytest.approx(s[k])
    counts = r.cause_counts(per_task=True)
    for c in CAUSES[1:]:
        np.testing.assert_array_equal(counts[c], t[f"cause_{c}"] * 4)
        assert r.cause_counts()[c] == counts[c].sum()


def test_rollout_is_seeded():
    p = init_params(CSPEC, 1, seed=0)
    a, b = rollout(CFG, TASKS, p, 3, seed=7), rollout(CFG, TASKS, p, 3, seed=7)
    assert torch.equal(a.obs, b.obs) and torch.equal(a.actions, b.actions)
    c = rollout(CFG, TASKS, p, 3, seed=8)
    assert not torch.equal(a.actions, c.actions)


def test_rollout_greedy_straight_reaches_goal():
    """A policy that always flies straight (heading π/4) reaches the final area."""
    cfg = CFG.replace(intruders=0, horizon=50)
    r = rollout(cfg, TASKS, biased(CSPEC, 2), 2, seed=0, greedy=True)
    assert (r.actions[r.mask] == 2).all() and r.success.all()


def test_record_intruders_and_learned_intruders():
    cfg = CFG.replace(intruder_reward="pursue")
    N = cfg.intruders
    east = biased(ISPEC, 0)  # heading 0: east
    r = rollout(cfg, TASKS, init_params(CSPEC, 1), 4, seed=1, intruder_params={1: east},
                record_intruders=True)
    it = r.intruder_rows
    assert it.obs.shape == (3, 4 * N, r.obs.shape[2], intruder_obs_dim(cfg))
    assert it.actions.shape == it.rewards.shape == it.mask.shape == (3, 4 * N, r.obs.shape[2])
    # intruder 1 (rows 1, 1+N, ...) always flies east; the random walkers do not
    assert (it.actions[:, 1::N][it.mask[:, 1::N]] == 0).all()
    assert (it.actions[:, 0::N][it.mask[:, 0::N]] != 0).any()
    # an intruder flies while its row is not done: as long as the row's longest collector
    row_len = r.length.reshape(3, 4, 1).repeat(N, 2).reshape(3, 4 * N)
    np.testing.assert_array_equal(it.length, row_len)
    # pursue: +50 exactly where an intruder hit the collector
    assert set(np.unique(it.rewards.numpy())) <= {0.0, 50.0}
    hits = int((it.rewards > 0).sum())
    assert hits <= int((r.cause == CAUSES.index("collision")).sum()) * N
    np.testing.assert_allclose(it.episode_return, it.rewards.sum(-1).numpy())
    sub = it.subset(rows=slice(1, None, N))
    assert sub.obs.shape[1] == 4 and torch.equal(sub.actions, it.actions[:, 1::N])
    # a world without intruders records none: their metrics are NaN, not an error
    none = rollout(cfg.replace(intruders=0), TASKS, init_params(CSPEC, 1), 2, seed=1,
                   record_intruders=True).intruder_rows
    assert none.obs.shape[1] == 0 and all(np.isnan(v) for v in none.summary().values())
    assert all(v.shape == (3,) and np.isnan(v).all() for v in none.per_task().values())


def test_intruders_policy_and_params_may_not_overlap():
    from agents.protocol import RandomWalkPolicy

    with pytest.raises(ConfigError, match="both"):
        rollout(CFG, TASKS, init_params(CSPEC, 1), 1, seed=0,
                intruder_policies={0: RandomWalkPolicy(CFG)},
                intruder_params={0: biased(ISPEC, 0)})
    with pytest.raises(ConfigError, match="out of range"):
        rollout(CFG, TASKS, init_params(CSPEC, 1), 1, seed=0, intruder_params={5: biased(ISPEC, 0)})
    with pytest.raises(ConfigError, match="copies"):
        rollout(CFG, TASKS, init_params(CSPEC, 2), 1, seed=0)


def test_rollout_on_a_reused_core_is_the_same():
    from uavswarm import Core

    p = init_params(CSPEC, 1, seed=0)
    core = Core(CFG, 3 * 2)
    fresh = [rollout(CFG, TASKS, p, 2, seed=s) for s in (1, 2)]
    reused = [rollout(CFG, TASKS, p, 2, seed=s, core=core) for s in (1, 2)]
    other = rollout(CFG, TASKS[::-1], p, 2, seed=3, core=core)  # new tasks on the same core
    for a, b in zip(fresh, reused):
        assert torch.equal(a.obs, b.obs) and torch.equal(a.rewards, b.rewards)
    assert torch.equal(other.obs, rollout(CFG, TASKS[::-1], p, 2, seed=3).obs)
