"""Intruders that meta-learn against a pool of collector policies (``agents.learners.intruders``,
``scenarios.reproduce_intruder_meta``, ``[agents] opponents``): decentralisation (no gradient
reaches a collector, the inner loop reads its own intruders' rows only), the per-task opponent, the
intruder checkpoint (resumes bit-exact, refuses another layout, plays in ``uavswarm study``),
the meta-test, and every configuration error."""

import json
from functools import partial

import numpy as np
import pytest
import torch

from agents.baselines import baseline_collector
from agents.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from agents.learners import TrainConfig
from agents.learners.groups import agent_rows
from agents.learners.intruders import IntruderMeta, Opponents, adapt_intruders
from agents.loss import reinforce_loss
from agents.policy import PolicySpec, TorchPolicy, init_params, leaf
from agents.rollout import rollout
from scenarios.cli import main
from scenarios.scenario import ScenarioError, load_scenario
from scenarios.sections import parse_agents, parse_opponents
from uavswarm import ConfigError, TaskSampler, WorldConfig
from uavswarm.core import intruder_obs_dim

CFG = WorldConfig(horizon=15, intruders=3, intruder_reward="pursue", intruder_step=7.0,
                  sensing_range=15.0)
TASKS = TaskSampler(CFG).sample(6, seed=0)
TINY = dict(algo="agents", meta_batch=4, inner_updates=3, episodes=3, hidden=(8, 6), seed=2)
POOL = {n: partial(baseline_collector, n) for n in ("straight", "oracle")}


def group(name, algo, *idx):
    return {"name": name, "algo": algo, "role": "intruder", "indices": list(idx)}


SHARED = [group("intruders", "fomaml", 0, 1, 2)]


def meta(groups=SHARED, opponents=POOL, **tc):
    return IntruderMeta(CFG, TASKS, TrainConfig(**{**TINY, **tc}), groups=groups,
                        opponents=opponents)


def same(p, q):
    return all(torch.equal(p[n], q[n]) for n in p)


# ------------------------------------------------------------------------------ opponents
class Const:
    def __init__(self, a):
        self.a = a

    def act(self, obs, rng):
        return np.full(len(obs), self.a, np.int64)


def test_opponents_play_each_tasks_own_collector():
    E, C = 2, 1
    pol = Opponents([Const(0), Const(4), Const(2)], [1, 0, 1, 2], E, C)
    got = pol.act(np.zeros((4 * E * C, 3)), np.random.default_rng(0))
    assert got.tolist() == [4, 4, 0, 0, 4, 4, 2, 2]
    with pytest.raises(ConfigError, match="4 tasks x 2 rows, got 3"):
        pol.act(np.zeros((3, 3)), np.random.default_rng(0))


def test_each_task_flies_its_drawn_opponent():
    L = meta(opponents={"left": lambda cfg, core: Const(0), "right": lambda cfg, core: Const(4)})
    L.step()
    first = L._last.actions[:, :, 0]  # every episode's first slot (all fly then)
    assert len(L.chosen) == TINY["meta_batch"] and len(set(L.chosen.tolist())) == 2
    for k, j in enumerate(L.chosen):
        assert (first[k] == 4 * j).all()


# ------------------------------------------------------------------------------ decentralised
def test_no_gradient_reaches_a_learned_collector():
    spec = PolicySpec.for_collector(CFG, (8, 6))
    col = leaf(init_params(spec, 1, seed=4))
    ispec = PolicySpec.for_intruder(CFG, (8, 6))
    theta = leaf(init_params(ispec, 1, seed=5))
    batch = rollout(CFG, TASKS[:3], TorchPolicy(col, spec, greedy=False), 4, 0,
                    intruder_params=theta, record_intruders=True)
    loss, _ = reinforce_loss(theta, agent_rows(batch.intruder_rows, CFG.intruders, [0, 1, 2]),
                             TrainConfig().loss)
    grads = torch.autograd.grad(loss.sum(), [*theta.values(), *col.values()],
                                allow_unused=True)
    assert all(g is not None for g in grads[:len(theta)])
    assert all(g is None or not g.any() for g in grads[len(theta):])
    # the learner never changes a learned opponent's parameters
    before = {n: v.detach().clone() for n, v in col.items()}
    L = meta(opponents={"learned": lambda cfg, core: TorchPolicy(col, spec)})
    L.step()
    L.step()
    assert same(before, col)


def test_inner_loop_is_sent_its_own_intruders_rows_only():
    L = meta([group("first", "fomaml", 0), group("rest", "reptile", 1, 2)])
    for m in L.members.values():
        m.record = True
    out = L.step()
    last = L._last.intruder_rows  # the round of FOMAML's D′ and of Reptile's last update
    E, N, D = TINY["episodes"], CFG.intruders, intruder_obs_dim(CFG)
    got = L.members["first"].last["batch"]
    assert got.obs.shape[1:] == (E, last.obs.shape[2], D)
    assert torch.equal(got.obs, last.obs[:, 0::N]) and torch.equal(got.rewards,
                                                                   last.rewards[:, 0::N])
    assert L.collector_params() == {} and set(L.intruder_params()) == {0, 1, 2}
    assert {"first_reward", "rest_entropy", "cause_collision", "collision_vs_straight",
            "collision_vs_oracle"} <= set(out)
    assert L.spec.layout == PolicySpec.for_intruder(CFG).layout  # φ is the intruders'


def test_meta_test_adapts_from_own_rows_and_is_deterministic():
    phi = init_params(PolicySpec.for_intruder(CFG, (8, 6)), 1, seed=1)
    run = partial(adapt_intruders, CFG, TASKS[:3], {0: phi, 1: phi}, POOL["straight"],
                  updates=2, episodes=3, lr=0.05, seed=9, loss_cfg=TrainConfig().loss)
    (a, ca), (b, cb) = run(), run()
    assert set(a) == {0, 1} and a[0] is a[1]  # one group, intruder 2 walks randomly
    assert a[0]["w1"].shape[0] == 3 and same(a[0], b[0]) and np.array_equal(ca, cb)
    assert ca.shape == (2, 3) and not same(a[0], {n: v.expand_as(a[0][n])
                                                  for n, v in phi.items()})


# ------------------------------------------------------------------------------ checkpoints
def test_intruder_checkpoint_resumes_bit_exact_and_refuses_another_layout(tmp_path):
    L = meta(meta_optimizer="adam")
    L.step()
    path = tmp_path / "intruders.pt"
    save_checkpoint(path, spec=L.spec, cfg=L.cfg, params=L.phi, learner_state=L.state_dict())
    L.step()
    R = meta(meta_optimizer="adam")
    R.load_state_dict(load_checkpoint(path, PolicySpec.for_intruder(CFG)).learner_state)
    R.step()
    assert R.iteration == 2 and same(R.phi, L.phi)
    state = load_checkpoint(path).learner_state
    other = meta(opponents={"straight": POOL["straight"]}, meta_optimizer="adam")
    with pytest.raises(ConfigError, match="trained against the opponents"):
        other.load_state_dict(state)
    split = meta([group("a", "fomaml", 0), group("b", "fomaml", 1, 2)], meta_optimizer="adam")
    before = {n: v.clone() for n, v in split.phi.items()}
    with pytest.raises(ConfigError, match="agent groups"):
        split.load_state_dict(state)
    assert same(split.phi, before) and split.iteration == 0
    with pytest.raises(CheckpointError, match="observation layout"):
        load_checkpoint(path, PolicySpec.for_collector(CFG))
    with pytest.raises(CheckpointError, match="observation layout"):
        load_checkpoint(path, PolicySpec.for_intruder(CFG.replace(max_sensed=3)))


# ------------------------------------------------------------------------------ config errors
def test_opponents_table_gives_intruder_groups():
    table = {"intruders": "reptile", "opponents": ["straight", "a/b/checkpoint.pt"],
             "test_opponents": ["avoider"]}
    assert parse_agents(table, 1, 2) == (
        {"name": "intruder_0", "algo": "reptile", "role": "intruder", "indices": [0]},
        {"name": "intruder_1", "algo": "reptile", "role": "intruder", "indices": [1]})
    assert parse_opponents(table) == (("straight", "a/b/checkpoint.pt"), ("avoider",))
    assert parse_opponents({"datacollectors": "fomaml"}) == ((), ())


@pytest.mark.parametrize("table, match", [
    ({"datacollectors": "fomaml", "intruders": "fomaml", "opponents": ["straight"],
      "test_opponents": ["avoider"]}, "datacollector_0 = 'fomaml': with opponents"),
    ({"intruders": "joint", "opponents": ["straight"], "test_opponents": ["avoider"]},
     r"need a learner of fomaml, maml, reptile .* \{'intruder_0': 'joint'"),
    ({"opponents": ["straight"], "test_opponents": ["avoider"]}, "got none"),
    ({"intruders": "fomaml", "opponents": ["straight"]}, "need both"),
    ({"intruders": "fomaml", "opponents": "straight", "test_opponents": ["avoider"]},
     "opponents must be a list"),
    ({"intruders": "fomaml", "opponents": ["pilot"], "test_opponents": ["avoider"]},
     r"not \['pilot'\]"),
    ({"intruders": "fomaml", "opponents": ["straight", "straight"],
      "test_opponents": ["avoider"]}, "each entry once"),
    ({"intruders": "fomaml", "opponents": ["straight"], "test_opponents": ["straight"]},
     r"test_opponents \['straight'\] are in opponents too"),
])
def test_every_opponents_error_is_named(table, match):
    with pytest.raises(ConfigError, match=match):
        parse_agents(table, 1, 2)


def test_learner_errors_are_named():
    with pytest.raises(ConfigError, match="the opponents pool plays every collector"):
        IntruderMeta(CFG, TASKS, TrainConfig(**TINY), opponents=POOL,
                     groups=[{"name": "c", "algo": "fomaml", "role": "collector",
                              "indices": [0]}, *SHARED])
    with pytest.raises(ConfigError, match="group 'intruders': .* got 'vanilla'"):
        meta([group("intruders", "vanilla", 0, 1, 2)])
    with pytest.raises(ConfigError, match="at least one opponent"):
        meta(opponents={})


def test_scenario_errors_are_named(tmp_path):
    with pytest.raises(ScenarioError, match="test_opponents"):
        load_scenario("pursuing_intruders_meta", ["agents.test_opponents=[]"])
    out = tmp_path / "r"
    code = main(["reproduce", "pursuing_intruders_meta", "--preset", "quick", "--out", str(out),
                 "--quiet", "--set", 'agents.opponents=["straight", "no/such/checkpoint.pt"]'])
    assert code == 2
    code = main(["reproduce", "pursuing_intruders_meta", "--preset", "quick", "--out", str(out),
                 "--quiet", "--set", "agents.opponents="
                 '["docs/results/paper_adapt/joint-center/checkpoint.pt"]'])
    assert code == 2
    assert main(["train", "pursuing_intruders_meta", "--algo", "agents", "--preset", "quick",
                 "--out", str(tmp_path / "t"), "--quiet"]) == 2


def test_opponent_errors_say_what(capsys, tmp_path):
    from scenarios.reproduce_intruder_meta import opponents
    scn = load_scenario("pursuing_intruders_meta", preset="quick")
    with pytest.raises(ConfigError, match="'no/such/checkpoint.pt': no checkpoint there"):
        opponents(("no/such/checkpoint.pt",), scn)
    with pytest.raises(ConfigError, match="the cluster centre"):
        opponents(("docs/results/paper_adapt/joint-center/checkpoint.pt",), scn)


# ------------------------------------------------------------------------------ end to end
def test_reproduce_writes_the_table_and_study_plays_the_checkpoint(tmp_path, capsys):
    out = tmp_path / "meta"
    args = ["reproduce", "pursuing_intruders_meta", "--preset", "quick", "--out", str(out),
            "--quiet", "--set", "train.iterations=2", "--set", "tasks.n_eval=3"]
    assert main(args) == 0
    import csv
    rows = list(csv.DictReader(open(out / "table.csv")))
    assert [(r["collector"], r["intruders"]) for r in rows] == [
        (c, k) for c in ("avoider", "paper_adapt/fomaml")
        for k in ("random walk", "pursuer (scripted)", "learned φ (no update)", "adapted")]
    assert all(r["n_tasks"] == "3" for r in rows)
    assert rows[3]["updates"] == "2" and rows[2]["updates"] == "0"
    text = (out / "report.md").read_text()
    assert "- avoider: adapted − φ " in text and "paper_adapt/joint" in text
    ck = load_checkpoint(out / "intruders.pt")
    assert ck.meta["iteration"] == 2 and ck.meta["role"] == "intruder"
    capsys.readouterr()
    assert main(args) == 0 and "reusing" in capsys.readouterr().out  # same run: not retrained
    (out / "intruders.pt").write_bytes(b"not a checkpoint")  # unreadable: trained afresh
    assert main(args) == 0 and "training afresh" in capsys.readouterr().out
    assert load_checkpoint(out / "intruders.pt").meta["iteration"] == 2
    assert main(["study", "pursuing_intruders", "--preset", "quick", "--intruder-checkpoint",
                 str(out / "intruders.pt"), "--out", str(tmp_path / "study"), "--quiet",
                 "--set", "study.seeds=[0]", "--set", "study.tasks=2",
                 "--set", "study.episodes=2", "--set", "study.baselines=[]"]) == 0
    study = list(csv.DictReader(open(tmp_path / "study" / "study.csv")))
    assert any(r["factor"] == "intruder_policy" and r["value"] == "learned" for r in study)
    ev = tmp_path / "evaluate"
    assert main(["evaluate", "docs/results/paper_adapt/fomaml/checkpoint.pt", "--scenario",
                 "pursuing_intruders", "--intruder-checkpoint", str(out / "intruders.pt"),
                 "--tasks", "2", "--updates", "1", "--episodes", "2", "--eval-episodes", "2",
                 "--out", str(ev), "--quiet"]) == 0
    assert json.loads((ev / "evaluate.json").read_text())["intruders"].endswith("intruders.pt")
    assert main(["evaluate", "docs/results/paper_adapt/fomaml/checkpoint.pt", "--scenario",
                 "pursuing_intruders", "--intruder-checkpoint",
                 "docs/results/paper_adapt/fomaml/checkpoint.pt", "--tasks", "2",
                 "--out", str(ev), "--quiet"]) == 2
    assert "is a collector's checkpoint" in capsys.readouterr().err
