"""The examples in examples/ run, at tiny sizes, with the clients they show (each skipped where
its client is not installed: ``pip install -e ".[examples]"`` brings SB3, TorchRL and Tianshou,
which CI runs; ``[rllib]`` needs a venv of its own)."""

import importlib.util
import warnings
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def example(name: str):
    spec = importlib.util.spec_from_file_location(f"example_{name}", EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(autouse=True)
def _quiet():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        yield


def test_sb3_ppo_collector():
    pytest.importorskip("stable_baselines3")
    out = example("sb3_ppo_collector").main(["--timesteps", "256", "--n-envs", "2",
                                             "--episodes", "2"])
    assert sum(out["after"]["causes"].values()) == 2


def test_sb3_ppo_on_the_batched_adapter():
    pytest.importorskip("stable_baselines3")
    out = example("sb3_ppo_collector").main(["--timesteps", "256", "--n-envs", "8",
                                             "--episodes", "2", "--batched"])
    assert sum(out["after"]["causes"].values()) == 2


def test_sb3_through_supersuit():
    pytest.importorskip("stable_baselines3")
    out = example("sb3_supersuit").main(["--timesteps", "256", "--copies", "2",
                                         "--intruder-policy", "pursuer"])
    assert out["timesteps"] >= 256 and out["envs"] == 2


def test_torchrl_pettingzoo():
    pytest.importorskip("torchrl")
    out = example("torchrl_pettingzoo").main(["--steps", "120", "--intruders", "2"])
    assert out["steps"] == 120 and out["episodes"] >= 2 and sum(out["causes"].values()) >= 2


def test_torchrl_mappo_trains_and_learns():
    """TorchRL's MAPPO tutorial loop on SwarmTorchEnv, a few seeded iterations: the episodes
    ending in the last batch return more than those of the first (Welch's t-test, p < 0.01;
    a random-init policy loses the collector out of the area in most episodes)."""
    pytest.importorskip("torchrl")
    from scipy import stats

    history = example("torchrl_mappo").train(iterations=6, envs=64, steps=32, minibatch=256,
                                             seed=0)
    assert len(history) == 6 and all(h["episodes"] > 0 for h in history)
    first, last = history[0]["returns"], history[-1]["returns"]
    test = stats.ttest_ind(last, first, equal_var=False, alternative="greater")
    assert test.pvalue < 0.01, (sum(first) / len(first), sum(last) / len(last), test)


def test_sb3_intruder_swapped_into_the_study(tmp_path):
    pytest.importorskip("stable_baselines3")
    out = example("sb3_intruder_study").main(["--timesteps", "64", "--tiny",
                                              "--out", str(tmp_path)])
    assert (tmp_path / "sb3_intruder.pt").exists() and (tmp_path / "study" / "study.csv").exists()
    assert "| intruder_policy | learned |" in out["table"]
    assert set(out["rollout"]) == {"random walk", "SB3 PPO"}


def test_tianshou_multiagent():
    pytest.importorskip("tianshou")
    out = example("tianshou_multiagent").main(["--episodes", "4"])
    assert out["episodes"] >= 4 and not out["buffer_has_nan"]


def test_rllib_ppo():
    pytest.importorskip("ray.rllib")
    out = example("rllib_ppo").main(["--iterations", "2", "--batch", "200"])
    assert len(out) == 2 and all(r["episodes"] for r in out)


def test_custom_intruder_import_path_in_study_evaluate_and_train(tmp_path):
    out = example("custom_intruder").main(["--out", str(tmp_path)])
    assert out["codes"] == {"study": 0, "evaluate": 0, "train": 0}
    assert "intruder_policy 'learned': examples.custom_intruder:make" in \
        (tmp_path / "study" / "study.md").read_text()
