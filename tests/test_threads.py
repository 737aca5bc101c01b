"""The threads setting: ``uavswarm --threads N``, else ``UAVSWARM_THREADS``, else 0, torch's
own count (``agents.config.ThreadsConfig``), checked by the one validator."""

from __future__ import annotations

import pytest
import torch

from agents.config import MAX_THREADS, THREADS_ENV, ThreadsConfig
from scenarios.cli import apply_threads, main
from uavswarm.config import ConfigError


def test_default_leaves_torch_as_it_is():
    assert ThreadsConfig().threads == 0
    for n in (2, 1):
        torch.set_num_threads(n)
        assert apply_threads(None) == n and torch.get_num_threads() == n
        assert apply_threads(0) == n


def test_option_beats_the_environment(monkeypatch):
    monkeypatch.setenv(THREADS_ENV, "2")
    assert apply_threads(None) == 2 and torch.get_num_threads() == 2
    assert apply_threads(1) == 1 and torch.get_num_threads() == 1
    monkeypatch.setenv(THREADS_ENV, " ")  # blank: as if unset
    torch.set_num_threads(2)
    assert apply_threads(None) == 2


@pytest.mark.parametrize("value, message", [
    ("two", f"{THREADS_ENV} must be an integer, got 'two'"),
    ("-1", f"{THREADS_ENV} must be >= 0"),
    (str(MAX_THREADS + 1), f"{THREADS_ENV} must be <= {MAX_THREADS}"),
])
def test_a_bad_environment_value_is_named(monkeypatch, value, message):
    monkeypatch.setenv(THREADS_ENV, value)
    with pytest.raises(ConfigError, match=message.replace("(", r"\(")):
        apply_threads(None)


def test_a_bad_option_is_an_error_naming_it(capsys):
    with pytest.raises(ConfigError, match="--threads must be >= 0"):
        apply_threads(-1)
    with pytest.raises(ConfigError, match="--threads must be <= "):
        apply_threads(MAX_THREADS + 1)
    with pytest.raises(ConfigError):
        ThreadsConfig(threads=-1)
    assert main(["evaluate", "no_such.pt", "--threads", str(MAX_THREADS + 1)]) == 2
    assert f"--threads must be <= {MAX_THREADS}" in capsys.readouterr().err
