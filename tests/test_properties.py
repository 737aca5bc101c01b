"""Property-based tests of the core over random worlds and random action sequences."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from uavswarm import Core, TaskSampler, WorldConfig
from uavswarm.core import collector_obs_dim, intruder_obs_dim

F32_PI = np.float32(np.pi)


@st.composite
def worlds(draw) -> WorldConfig:
    L = draw(st.floats(20.0, 200.0))
    return WorldConfig(
        area_size=L,
        final_area_size=draw(st.floats(1.0, L / 2)),
        horizon=draw(st.integers(1, 30)),
        collectors=draw(st.integers(1, 3)),
        collector_step=draw(st.floats(1.0, 20.0)),
        intruders=draw(st.integers(0, 5)),
        intruder_step=draw(st.floats(0.5, min(L, 30.0))),
        uav_radius=draw(st.floats(0.1, 3.0)),
        sensing_range=draw(st.floats(0.5, 60.0)),
        max_sensed=draw(st.integers(0, 3)),
        collision_check=draw(st.sampled_from(["swept", "endpoint"])),
        intruder_reward=draw(st.sampled_from(["none", "avoid", "pursue"])),
        gn_min=1, gn_max=draw(st.integers(1, 8)),
        cluster_std=draw(st.floats(0.0, 20.0)),
        gn_data=draw(st.floats(0.01, 5.0)),
        knows_center=draw(st.booleans()),
        altitude_range=(5.0, 20.0), path_loss_exponent_range=(2.0, 4.0),
    )


def check_step(core: Core, res, initial: np.ndarray) -> None:
    cfg, B, C, N = core.cfg, core.B, core.C, core.N
    L = np.float32(cfg.area_size)
    assert res.collector_obs.shape == (B, C, collector_obs_dim(cfg))
    assert res.intruder_obs.shape == (B, N, intruder_obs_dim(cfg))
    assert res.collector_obs.dtype == res.intruder_obs.dtype == np.float32
    for a in (res.collector_obs, res.intruder_obs, res.collector_reward, res.intruder_reward,
              res.collected):
        assert np.all(np.isfinite(a))
    assert res.collector_reward.shape == res.collected.shape == (B, C)
    assert res.intruder_reward.shape == (B, N)
    assert np.all(res.collected >= 0)
    assert not np.any(res.terminated & ~res.active)
    # live UAVs are inside the area; intruders always are
    pos = core.pos
    live = ~core.ended
    inside = (pos >= 0).all(-1) & (pos <= L).all(-1)
    assert np.all(inside[:, :C][live])
    assert np.all(inside[:, C:])
    h = core.heading
    assert np.all((h >= -F32_PI) & (h < F32_PI))
    # collected + remaining = initial data, per row
    total = core.data_collected.sum(1) + core.gn_remaining.sum(1)
    np.testing.assert_allclose(total, initial, rtol=1e-5, atol=1e-6)
    assert np.all(core.gn_remaining >= 0)
    # sensed slots: present is 0/1, an empty slot is all zeros
    k = cfg.max_sensed
    for obs, first in ((res.collector_obs, 6 + cfg.id_bits), (res.intruder_obs, 4)):
        s = obs[..., first:first + 5 * k].reshape(*obs.shape[:2], k, 5)
        assert np.all((s[..., 0] == 0) | (s[..., 0] == 1))
        assert np.all(s[s[..., 0] == 0] == 0)
    co = res.collector_obs
    assert np.all((co[..., 2] >= 0) & (co[..., 2] <= 1))
    assert np.all((co[..., 5] >= 0) & (co[..., 5] <= 1))
    assert np.all((co[..., 4] >= -1) & (co[..., 4] < 1))


@settings(max_examples=30, deadline=None)
@given(cfg=worlds(), B=st.integers(1, 4), n_steps=st.integers(1, 25),
       seed=st.integers(0, 2**32 - 1), autoreset=st.booleans(),
       scripted_intruders=st.booleans())
def test_invariants_over_random_worlds(cfg, B, n_steps, seed, autoreset, scripted_intruders):
    rng = np.random.default_rng(seed)
    tasks = TaskSampler(cfg).sample(B, rng)
    initial = np.array([t.gn_data.sum() for t in tasks])
    core = Core(cfg, batch_size=B)
    res = core.reset(tasks, seed=seed)
    check_step(core, res, initial)
    for _ in range(n_steps):
        a = rng.integers(0, cfg.n_actions, (B, cfg.collectors))
        ia = (rng.integers(0, cfg.intruder_headings, (B, cfg.intruders))
              if scripted_intruders else None)
        was_done = core.done
        res = core.step(a, ia, autoreset=autoreset)
        check_step(core, res, initial)
        assert not res.active[was_done].any()  # a done row stays out of play
        np.testing.assert_array_equal(res.collector_reward[was_done], 0)
        if not autoreset:
            np.testing.assert_array_equal(res.done, core.done)
            np.testing.assert_array_equal(core.ended.all(1), res.done)
        else:  # a row that ended in this slot is already a fresh episode of its task
            assert not core.done.any()
            assert np.all(core.t[res.done] == 0)
            np.testing.assert_array_equal(core.data_collected[res.done], 0)


@settings(max_examples=15, deadline=None)
@given(cfg=worlds(), B=st.integers(2, 4), n_steps=st.integers(1, 15),
       seed=st.integers(0, 2**32 - 1))
def test_each_row_equals_a_core_of_its_own(cfg, B, n_steps, seed):
    """Vectorisation: row b of a batch evolves exactly as a B = 1 core given its task, start
    and actions."""
    rng = np.random.default_rng(seed)
    tasks = TaskSampler(cfg).sample(B, rng)
    C, N, L = cfg.collectors, cfg.intruders, cfg.area_size
    ip = rng.uniform(0, L, (B, N, 2))
    ih = rng.integers(0, cfg.intruder_headings, (B, N))
    cp = rng.uniform(0, L, (B, C, 2))
    ch = rng.uniform(-np.pi, np.pi, (B, C))
    acts = rng.integers(0, cfg.n_actions, (n_steps, B, C))
    iacts = rng.integers(0, cfg.intruder_headings, (n_steps, B, N))
    big = Core(cfg, batch_size=B)
    big.reset(tasks, intruder_positions=ip, intruder_actions=ih, collector_positions=cp,
              collector_headings=ch)
    out = [big.step(acts[t], iacts[t]) for t in range(n_steps)]
    for b in range(B):
        one = Core(cfg, batch_size=1)
        one.reset(tasks[b], intruder_positions=ip[b:b + 1], intruder_actions=ih[b:b + 1],
                  collector_positions=cp[b:b + 1], collector_headings=ch[b:b + 1])
        for t in range(n_steps):
            r = one.step(acts[t, b:b + 1], iacts[t, b:b + 1])
            for name in r._fields:
                np.testing.assert_allclose(getattr(r, name)[0], getattr(out[t], name)[b],
                                           rtol=1e-6, atol=1e-6, err_msg=name)
        n = tasks[b].n_gns
        np.testing.assert_allclose(one.gn_remaining[0], big.gn_remaining[b, :n], atol=1e-6)
        np.testing.assert_array_equal(one.cause[0], big.cause[b])
