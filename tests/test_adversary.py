"""Adversarial intruders (``agents.learners.adversary``, ``scenarios.reproduce_adversary``,
``[adversary]``): the shaped pursuit reward against its formula on a hand-made encounter, the
recorded global state against ``global_state``, the critic as the loss's baseline, the speed
curriculum, the league, bit-exact resumption, the held-out collectors never in the training
pool (the command refuses an overlap under any name), and the command end to end."""

import json
import math
import shutil
from functools import partial

import numpy as np
import pytest
import torch

from agents.adversary_config import AdversaryConfig
from agents.baselines import baseline_collector
from agents.learners import TrainConfig
from agents.learners.adversary import (
    EXPLOITER,
    Adversaries,
    StateRecorder,
    adapt_adversaries,
    pursuit_shaping,
)
from agents.loss import LossConfig, returns, weights
from agents.policy import PolicySpec, init_params
from agents.rollout import rollout
from scenarios.cli import main
from scenarios.reproduce_adversary import check_pools, fingerprint
from scenarios.reproduce_intruder_meta import REPO_ROOT
from scenarios.scenario import ScenarioError, load_scenario
from tests._harness import TEST_THREADS
from uavswarm import ConfigError, TaskSampler, WorldConfig
from uavswarm.core import Core
from uavswarm.swarm_env import global_state

CFG = WorldConfig(horizon=15, intruders=3, intruder_reward="pursue", intruder_step=7.0,
                  sensing_range=15.0)
TASKS = TaskSampler(CFG).sample(6, seed=0)
CRITIC_LOSS = LossConfig(reward_to_go=True, value_baseline="critic", gae_lambda=0.9,
                         normalize=True)
TINY = dict(algo="agents", meta_batch=4, inner_updates=3, episodes=3, hidden=(8, 6), seed=2,
            loss=CRITIC_LOSS)
POOL = {n: partial(baseline_collector, n) for n in ("straight", "oracle")}
GROUPS = [{"name": "intruders", "algo": "fomaml", "role": "intruder", "indices": [0, 1, 2]}]
ADV = AdversaryConfig(close_weight=5, cpa_weight=5, critic="central", critic_steps=2,
                      critic_batch=64, critic_hidden=(16,))
QUICK = ["--preset", "quick", "--threads", str(TEST_THREADS), "--quiet"]


def adversaries(adv=ADV, exploiter=None, **tc):
    return Adversaries(CFG, TASKS, TrainConfig(**{**TINY, **tc}), groups=GROUPS,
                       opponents=POOL, adversary=adv, exploiter=exploiter)


# ------------------------------------------------------------------------------ shaping
def test_shaped_pursuit_reward_equals_its_formula_on_a_hand_made_encounter():
    """One collector from (0, 0) flying straight on at 45° (10 m), one intruder at (20, 5)
    flying west (7 m): the closing and collision-course terms by hand."""
    cfg = WorldConfig(intruders=1, intruder_reward="pursue", intruder_step=7.0,
                      sensing_range=15.0, horizon=5)
    core = Core(cfg, 1)
    rec = StateRecorder()
    core.reset(TASKS[0], seed=0, intruder_positions=[[[20.0, 5.0]]], intruder_actions=[[0]])
    rec.start(core)
    straight, west = cfg.n_actions // 2, cfg.intruder_headings // 2
    core.step([[straight]], [[west]])
    rec.step(core)
    rec.finish(1, 1)
    s = math.sqrt(0.5)
    pc1 = (10 * s, 10 * s)  # the collector after the slot
    np.testing.assert_allclose(core.pos[0, 0], pc1, atol=1e-5)
    np.testing.assert_allclose(core.pos[0, 1], (13.0, 5.0), atol=1e-5)
    d0 = math.hypot(20.0, 5.0)
    d1 = math.hypot(13.0 - pc1[0], 5.0 - pc1[1])
    close = (d0 - d1) / (7.0 + 10.0)
    dx, dy = 13.0 - pc1[0], 5.0 - pc1[1]  # Δ = p_i − p_c after the move
    wx, wy = -7.0 - 10 * s, 0.0 - 10 * s  # w = v_i − v_c (their last displacements)
    tau = min(max(-(dx * wx + dy * wy) / (wx * wx + wy * wy), 0.0), 2.0)
    miss = math.hypot(dx + tau * wx, dy + tau * wy)
    cpa = max(0.0, 1.0 - miss / 15.0)
    assert 0 < tau < 2 and 0 < cpa < 1 and close > 0.8
    got = pursuit_shaping(rec.states, cfg, 3.0, 2.0, 2.0)
    assert got.shape == (1, 1, 1)
    np.testing.assert_allclose(got[0, 0, 0], 3.0 * close + 2.0 * cpa, rtol=1e-5)
    only_close = pursuit_shaping(rec.states, cfg, 1.0, 0.0, 2.0)[0, 0, 0]
    np.testing.assert_allclose(only_close, close, rtol=1e-5)
    # a horizon shorter than the closest approach clips τ*, so the miss is larger
    short = pursuit_shaping(rec.states, cfg, 0.0, 1.0, tau / 2)[0, 0, 0]
    m2 = math.hypot(dx + tau / 2 * wx, dy + tau / 2 * wy)
    np.testing.assert_allclose(short, max(0.0, 1 - m2 / 15.0), rtol=1e-5)


def test_shaping_is_zero_without_a_collector_and_negative_when_fleeing():
    cfg = WorldConfig(intruders=1, intruder_reward="pursue", intruder_step=7.0,
                      sensing_range=15.0, horizon=5)
    core = Core(cfg, 1)
    rec = StateRecorder()
    core.reset(TASKS[0], seed=0, intruder_positions=[[[40.0, 0.0]]], intruder_actions=[[0]])
    rec.start(core)
    core.step([[cfg.n_actions // 2]], [[0]])  # the intruder flies east, away from it
    rec.step(core)
    rec.finish(1, 1)
    assert pursuit_shaping(rec.states, cfg, 1.0, 0.0, 2.0)[0, 0, 0] < 0
    gone = rec.states.copy()
    gone[:, :, 5] = 0  # the collector's present flag (STATE_UAV's last field)
    assert pursuit_shaping(gone, cfg, 1.0, 1.0, 2.0)[0, 0, 0] == 0
    with pytest.raises(ConfigError, match="global states"):
        pursuit_shaping(rec.states[:, :1], cfg, 1.0, 1.0, 2.0)


def test_recorded_state_is_the_global_state_of_every_slot():
    seen, width = [], []

    class Checked(StateRecorder):
        def start(self, core):
            super().start(core)
            seen.append(np.array_equal(self._rows[-1], global_state(core)))
            width.append(global_state(core).shape[1])

        def step(self, core):
            super().step(core)
            seen.append(np.array_equal(self._rows[-1], global_state(core)))

    rec = Checked()
    res = rollout(CFG, TASKS[:3], baseline_collector("straight", CFG), 2, 0, recorder=rec)
    assert all(seen) and len(seen) == res.obs.shape[2] + 1
    assert rec.states.shape == (6, res.obs.shape[2] + 1, width[0])


# ------------------------------------------------------------------------------ critic
def test_critic_values_are_the_losss_baseline():
    L = adversaries()
    L.step()
    batch = L._last.intruder_rows
    assert batch.values is not None and batch.values.shape == batch.mask.shape
    assert (batch.values[~batch.mask] == 0).all()
    cfg = LossConfig(reward_to_go=True, value_baseline="critic", gamma=0.9)
    mask = batch.mask.float()
    want = returns(batch.rewards, mask, 0.9, True) - batch.values * mask
    torch.testing.assert_close(weights(batch, cfg), want * mask)
    batch.values = None
    with pytest.raises(ValueError, match="Rollout.values"):
        weights(batch, cfg)
    with pytest.raises(ConfigError, match="value_baseline"):
        adversaries(adv=AdversaryConfig())  # the loss asks for a critic, none is set


def test_the_critic_learns_the_shaped_returns():
    L = adversaries(adv=ADV.replace(critic_steps=20))
    losses = [L.step()["critic_loss"] for _ in range(6)]
    assert losses[-1] < losses[0]


# ------------------------------------------------------------------------------ curriculum
def test_speed_curriculum_plays_the_scheduled_step():
    L = adversaries(adv=ADV.replace(speed_start=10.0, speed_iterations=2))
    assert [L.speed_at(i) for i in range(4)] == [10.0, 8.5, 7.0, 7.0]
    steps = [L.step()["intruder_step"] for _ in range(3)]
    assert steps == [10.0, 8.5, 7.0]
    played = sorted({c.cfg.intruder_step for c in L._cores_by.values()})
    assert played == [7.0, 8.5, 10.0]
    with pytest.raises(ConfigError, match="needs both"):
        AdversaryConfig(speed_start=10.0)


# ------------------------------------------------------------------------------ league
def exploiter_start():
    spec = PolicySpec.for_collector(CFG, (8, 6))
    return init_params(spec, 1, seed=5), spec


def test_league_snapshots_join_the_pool_and_the_exploiter_learns():
    adv = ADV.replace(league_every=2, league_max=2, exploiter="x.pt")
    L = adversaries(adv=adv, exploiter=exploiter_start(), meta_batch=6)
    start = {n: v.clone() for n, v in L.exploiter.params.items()}
    names = []
    for _ in range(6):
        L.step()
        names.append(list(L.opponents))
    assert names[0] == ["straight", "oracle", EXPLOITER]
    assert names[1] == ["straight", "oracle", "league1", EXPLOITER]
    assert names[5] == ["straight", "oracle", "league2", "league3", EXPLOITER]  # max 2
    assert any(not torch.equal(start[n], L.exploiter.params[n]) for n in start)
    with pytest.raises(ConfigError, match="exploiter"):
        adversaries(adv=adv)


def test_adversaries_resume_bit_exact_with_critic_and_league():
    adv = ADV.replace(league_every=2, exploiter="x.pt", speed_start=9.0, speed_iterations=3)
    a = adversaries(adv=adv, exploiter=exploiter_start())
    for _ in range(3):
        a.step()
    b = adversaries(adv=adv, exploiter=exploiter_start())
    b.load_state_dict(a.state_dict())
    assert b.opponents == a.opponents and b.iteration == 3
    for _ in range(2):
        ma, mb = a.step(), b.step()
        assert {k: v for k, v in ma.items() if k != "seconds"} == \
            {k: v for k, v in mb.items() if k != "seconds"}
    assert all(torch.equal(a.phi[n], b.phi[n]) for n in a.phi)
    with pytest.raises(ConfigError, match="critic or league"):
        adversaries().load_state_dict(a.state_dict())


def test_meta_test_adaptation_uses_the_signal_and_is_deterministic():
    L = adversaries()
    L.step()
    run = partial(adapt_adversaries, CFG, TASKS[:2], L.intruder_params(),
                  partial(baseline_collector, "straight"), updates=2, episodes=2, lr=0.02,
                  seed=3, loss_cfg=CRITIC_LOSS, adversary=ADV, critic=L.critic)
    (ta, ca), (tb, cb) = run(), run()
    assert np.array_equal(ca, cb) and ca.shape == (2, 2)
    assert all(torch.equal(ta[0][n], tb[0][n]) for n in ta[0])
    assert not torch.equal(ta[0]["w1"][0], L.intruder_params()[0]["w1"][0])
    with pytest.raises(ConfigError, match="go together"):
        adapt_adversaries(CFG, TASKS[:2], L.intruder_params(),
                          partial(baseline_collector, "straight"), updates=1, episodes=2,
                          lr=0.02, seed=3, loss_cfg=CRITIC_LOSS)


# ------------------------------------------------------------------------------ held out
def scenario(*sets, preset="quick"):
    return load_scenario("pursuing_adversary", [*sets], preset=preset)


def test_held_out_collector_is_never_in_the_training_pool(tmp_path):
    fom = "docs/results/paper_adapt/fomaml/checkpoint.pt"
    joint = "docs/results/paper_adapt/joint/checkpoint.pt"
    pool, held = check_pools(scenario())
    assert fom in held and fom not in pool and "avoider" in held
    with pytest.raises(ScenarioError, match="are in opponents too"):  # the same entry
        scenario(f'agents.test_opponents=["avoider", "{joint}"]')
    spelled = "docs/results/../results/paper_adapt/joint/checkpoint.pt"  # the same file
    with pytest.raises(ConfigError, match="is in the training pool as"):
        check_pools(scenario(f'agents.test_opponents=["{spelled}"]'))
    copy = tmp_path / "renamed.pt"  # a copy of a pool checkpoint under another name
    shutil.copy(REPO_ROOT / joint, copy)
    assert fingerprint(str(copy)) == fingerprint(joint) != fingerprint(fom)
    with pytest.raises(ConfigError, match=f"held-out collector '{copy}' is in the training "
                                          f"pool as '{joint}'"):
        check_pools(scenario(f'agents.test_opponents=["{copy}"]'))
    with pytest.raises(ConfigError, match="exploiter starts from a collector checkpoint"):
        check_pools(scenario("adversary.league_every=2", f"adversary.exploiter={fom}"))


def test_the_command_refuses_an_overlap_with_one_line(tmp_path, capsys):
    copy = tmp_path / "fomaml_copy.pt"
    shutil.copy(REPO_ROOT / "docs/results/paper_adapt/fomaml/checkpoint.pt", copy)
    code = main(["reproduce", "pursuing_adversary", *QUICK, "--out", str(tmp_path / "o"),
                 "--set", f'agents.opponents=["straight", "{copy}"]'])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1
    assert "docs/results/paper_adapt/fomaml/checkpoint.pt" in err and "training pool" in err
    assert not (tmp_path / "o" / "intruders.pt").exists()


def test_adversary_table_errors_are_named(tmp_path):
    with pytest.raises(ScenarioError, match=r"\[adversary\] unknown key"):
        scenario("adversary.shaping=1")
    with pytest.raises(ScenarioError, match="needs both"):
        scenario("adversary.speed_start=9.0")
    bad = tmp_path / "bad.toml"
    bad.write_text('extends = "pursuing_intruders"\n[adversary]\nclose_weight = 1.0\n')
    with pytest.raises(ScenarioError, match="give \\[agents\\] opponents"):
        load_scenario(bad)


# ------------------------------------------------------------------------------ the command
def test_reproduce_trains_continues_and_the_study_plays_it(tmp_path, capsys):
    out = tmp_path / "adv"
    assert main(["reproduce", "pursuing_adversary", *QUICK, "--out", str(out)]) == 0
    for f in ("report.md", "table.csv", "diffs.csv", "curve.csv", "metrics.csv", "intruders.pt",
              "training.png", "timings.json"):
        assert (out / f).is_file(), f
    rows = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
    assert [r["iteration"] for r in rows] == [1, 2, 3]
    assert all("shaping" in r and "critic_loss" in r for r in rows)
    # the clock readings are apart: none in the metrics or the checkpoint
    assert not any({"wall", "seconds"} & set(r) for r in rows)
    assert "train_seconds" not in torch.load(out / "intruders.pt", weights_only=True)["meta"]
    clock = json.loads((out / "timings.json").read_text())
    assert [r["iteration"] for r in clock["iterations"]] == [1, 2, 3]
    table = (out / "table.csv").read_text()
    assert "avoider" in table and "paper_adapt/fomaml" in table
    capsys.readouterr()
    assert main(["reproduce", "pursuing_adversary", *QUICK, "--out", str(out),
                 "--set", "train.iterations=4"]) == 0
    rows = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
    assert [r["iteration"] for r in rows] == [1, 2, 3, 4]
    clock = json.loads((out / "timings.json").read_text())["iterations"]
    assert [r["iteration"] for r in clock] == [1, 2, 3, 4]
    assert clock[3]["wall"] >= clock[2]["wall"]  # continued on the run's own clock
    assert main(["study", "pursuing_intruders", *QUICK,
                 "--intruder-policy", str(out / "intruders.pt"),
                 "--out", str(tmp_path / "study")]) == 0
    assert "learned" in (tmp_path / "study" / "study.csv").read_text()


def test_reproduce_over_seeds_writes_each_seed_and_the_summary(tmp_path):
    out = tmp_path / "seeds"
    sets = ["--set", "adversary.seeds=[0, 3]", "--set", 'agents.test_opponents=["avoider"]']
    assert main(["reproduce", "pursuing_adversary", *QUICK, "--out", str(out), *sets]) == 0
    for s in (0, 3):
        ck = torch.load(out / f"seed{s}" / "intruders.pt", weights_only=True)
        assert ck["meta"]["iteration"] == 3
        assert next(iter(ck["learner_state"]["members"].values()))["train_config"]["seed"] == s
    rows = (out / "seeds.csv").read_text().splitlines()
    assert len(rows) == 1 + 2 * 4  # header, 2 seeds x 4 intruder kinds of the one collector
    report = (out / "report.md").read_text()
    assert "| seed 0 | seed 3 |" in report and "of 2 seeds" in report
    assert (out / "adversary.png").stat().st_size > 1000
    with pytest.raises(ConfigError, match="each seed once"):
        AdversaryConfig(seeds=[1, 1])
