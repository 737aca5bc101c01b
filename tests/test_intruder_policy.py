"""Any intruder policy, from Python and the command line (``agents.baselines.intruder_policy``,
``--intruder-policy`` of ``study``, ``evaluate`` and ``train``) and the episode mixture of robust
training (``agents.mixture``): scripted names, checkpoints and import paths of the user's own
code are loaded, checked against the intruders' spaces and played; every misfit is one line
naming the spec."""

import json
import textwrap

import numpy as np
import pytest

from agents.baselines import Pursuer, baseline_collector, intruder_policy
from agents.checkpoint import load_checkpoint, save_checkpoint
from agents.mixture import EpisodeMixture
from agents.policy import PolicySpec, init_params
from agents.rollout import rollout
from scenarios.cli import main
from scenarios.reproduce_intruder_meta import REPO_ROOT
from tests._harness import TEST_THREADS
from uavswarm import ConfigError, RandomWalk, TaskSampler, WorldConfig
from uavswarm.core import intruder_obs_dim

CFG = WorldConfig(horizon=10, intruders=3, intruder_reward="pursue", intruder_step=7.0,
                  sensing_range=15.0)
TASKS = TaskSampler(CFG).sample(3, seed=0)
FOMAML = "docs/results/paper_adapt/fomaml/checkpoint.pt"
USER_CODE = """\
import numpy as np

class Const:
    def __init__(self, cfg, a=3):
        self.cfg, self.a = cfg, a

    def act(self, obs, rng):
        return np.full(len(obs), self.a, np.int64)

def make(cfg):
    return Const(cfg)

def too_big(cfg):
    return Const(cfg, cfg.intruder_headings)

class Pairs(Const):
    def act(self, obs, rng):
        return np.zeros((len(obs), 2), np.int64)

def pairs(cfg):
    return Pairs(cfg)

def broken(cfg):
    raise RuntimeError("no model file")

def nothing(cfg):
    return 42

class Spaced(Const):
    import gymnasium
    observation_space = gymnasium.spaces.Box(0, 1, (7,))
    action_space = gymnasium.spaces.Discrete(8)

def spaced(cfg):
    return Spaced(cfg)

NOT_CALLABLE = 1
"""


@pytest.fixture
def user_module(tmp_path, monkeypatch):
    """``mypolicies`` in the working folder, as a user's own code would be."""
    (tmp_path / "mypolicies.py").write_text(textwrap.dedent(USER_CODE))
    monkeypatch.chdir(tmp_path)
    yield "mypolicies"
    import sys
    sys.modules.pop("mypolicies", None)


def test_scripted_names_and_checkpoints_load(tmp_path):
    assert isinstance(intruder_policy("random_walk", CFG), RandomWalk)
    assert isinstance(intruder_policy(None, CFG), RandomWalk)
    assert isinstance(intruder_policy("pursuer", CFG), Pursuer)
    spec = PolicySpec.for_intruder(CFG)
    path = tmp_path / "runs" / "adv" / "intruders.pt"
    path.parent.mkdir(parents=True)
    save_checkpoint(path, spec=spec, cfg=CFG, params=init_params(spec, 1, seed=0))
    assert intruder_policy(path, CFG).greedy  # a path object too; greedy by default
    assert not intruder_policy(str(path), CFG, greedy=False).greedy  # as the commands play
    with pytest.raises(ConfigError, match="intruder_policy must be one of .*got 'walker'"):
        intruder_policy("walker", CFG)
    with pytest.raises(ConfigError, match="no intruders"):
        intruder_policy("pursuer", CFG.replace(intruders=0))


def test_a_collectors_checkpoint_is_refused_as_an_intruder_policy(tmp_path):
    with pytest.raises(ConfigError, match="fomaml/checkpoint.pt' is a collector's checkpoint"):
        intruder_policy(str(REPO_ROOT / FOMAML), CFG)
    other = CFG.replace(sensed_frame="ego")  # an intruder policy of another layout
    spec = PolicySpec.for_intruder(other)
    path = tmp_path / "ego.pt"
    save_checkpoint(path, spec=spec, cfg=other, params=init_params(spec, 1, seed=0))
    with pytest.raises(ConfigError, match="does not fit this world's intruders"):
        intruder_policy(str(path), CFG)
    with pytest.raises(ConfigError, match="no checkpoint file"):
        intruder_policy(str(tmp_path / "missing.pt"), CFG)


def test_the_users_import_path_policy_is_loaded_checked_and_played(user_module):
    policy = intruder_policy(f"{user_module}:make", CFG)
    res = rollout(CFG, TASKS, baseline_collector("straight", CFG), 2, 0,
                  intruder_policies=policy, record_intruders=True)
    acted = res.intruder_rows.actions[res.intruder_rows.mask]
    assert acted.numel() and (acted == 3).all()


@pytest.mark.parametrize("name, match", [
    ("nomodule_xyz:make", "cannot import module 'nomodule_xyz'"),
    ("mypolicies:missing", "has no callable 'missing'"),
    ("mypolicies:NOT_CALLABLE", "has no callable 'NOT_CALLABLE'"),
    ("mypolicies:broken", r"broken\(cfg\) failed: RuntimeError: no model file"),
    ("mypolicies:nothing", r"nothing\(cfg\) returned int, which has no act"),
    ("mypolicies:too_big", r"values in \[8, 8\]; the intruders need \[6\] integers in \[0, 8\)"),
    ("mypolicies:pairs", r"returned shape \[6, 2\]"),
    ("mypolicies:spaced", r"declares the observation space .*Box of shape \(14,\)"),
])
def test_every_misfit_is_one_line_naming_the_spec(user_module, name, match):
    with pytest.raises(ConfigError, match=match) as e:
        intruder_policy(name, CFG)
    assert name in str(e.value) and "\n" not in str(e.value)


def test_a_policy_object_is_checked_too():
    """What Python callers hand the reader (an object, a factory) meets the same checks."""
    class Wide:
        def act(self, obs, rng):
            return np.full(len(obs), CFG.intruder_headings + 1, np.int64)

    with pytest.raises(ConfigError, match=r"the intruders need \[6\] integers in \[0, 8\)"):
        intruder_policy(Wide(), CFG)
    assert isinstance(intruder_policy(Pursuer, CFG), Pursuer)  # a factory: built, checked


def test_study_evaluate_and_train_take_an_import_path(user_module, tmp_path, capsys):
    spec = ["--intruder-policy", f"{user_module}:make"]
    quick = ["--preset", "quick", "--quiet", "--threads", str(TEST_THREADS)]
    assert main(["study", "pursuing_intruders", *quick, *spec, "--out", str(tmp_path / "s"),
                 "--set", "study.tasks=2", "--set", "study.episodes=2",
                 "--set", "study.seeds=[0]"]) == 0
    study = (tmp_path / "s" / "study.md").read_text()
    assert "intruder_policy 'learned': mypolicies:make" in study
    fomaml = str(REPO_ROOT / FOMAML)
    assert main(["evaluate", fomaml, "--scenario", "pursuing_intruders", *quick[2:], *spec,
                 "--tasks", "2", "--updates", "0", "--eval-episodes", "2",
                 "--out", str(tmp_path / "e")]) == 0
    assert json.loads((tmp_path / "e" / "evaluate.json").read_text())["intruders"] == \
        "mypolicies:make"
    run = ["train", "pursuing_intruders", "--algo", "joint", *quick, "--iterations", "2",
           "--out", str(tmp_path / "t")]
    assert main([*run, *spec, "--intruder-mix", "0.5"]) == 0
    meta = load_checkpoint(tmp_path / "t" / "checkpoint.pt").meta
    assert meta["intruder_policy"] == "mypolicies:make" and meta["intruder_mix"] == 0.5
    capsys.readouterr()
    assert main([*run, "--resume", "--iterations", "3", "--intruder-policy", "pursuer"]) == 2
    assert "trained with intruder_policy 'mypolicies:make'" in capsys.readouterr().err
    assert main([*run, "--resume", "--iterations", "3", *spec, "--intruder-mix", "0.5"]) == 0
    assert main(["study", "pursuing_intruders", *quick, "--intruder-policy", fomaml,
                 "--out", str(tmp_path / "s2")]) == 2
    assert "is a collector's checkpoint" in capsys.readouterr().err
    assert main([*run[:-2], "--out", str(tmp_path / "t2"), "--intruder-mix", "0.5"]) == 2
    assert "--intruder-mix needs --intruder-policy" in capsys.readouterr().err


# ------------------------------------------------------------------------------ the mixture
class Count:
    def __init__(self):
        self.calls = 0

    def act(self, obs, rng):
        self.calls += 1
        return np.full(len(obs), 5, np.int64)


def test_episode_mixture_keeps_each_episode_on_one_side():
    mix = EpisodeMixture(CFG, Count(), 0.5)
    res = rollout(CFG, TaskSampler(CFG).sample(8, seed=1), baseline_collector("straight", CFG),
                  4, 0, intruder_policies=mix, record_intruders=True)
    acts, mask = res.intruder_rows.actions, res.intruder_rows.mask  # [K, E·N, T]
    K, M, T = acts.shape
    per_episode = acts.view(K, M // CFG.intruders, CFG.intruders, T)
    m = mask.view(K, M // CFG.intruders, CFG.intruders, T)
    adv = ((per_episode == 5) | ~m).all(-1).all(-1)  # every intruder, every slot: the policy
    walk = ~((per_episode == 5) & m).all(-1).all(-1)
    assert adv.any() and walk.any() and (adv | walk).all()
    assert mix.adversarial.sum() == adv.sum()
    never = Count()
    rollout(CFG, TASKS, baseline_collector("straight", CFG), 2, 0,
            intruder_policies=EpisodeMixture(CFG, never, 0.0))
    assert never.calls == 0
    with pytest.raises(ConfigError, match="fraction must be in"):
        EpisodeMixture(CFG, never, 1.5)
    with pytest.raises(ConfigError, match="all 3 intruders"):
        EpisodeMixture(CFG, never, 0.5).act(np.zeros((4, intruder_obs_dim(CFG))), None)
