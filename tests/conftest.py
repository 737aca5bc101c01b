"""What every test shares: the process-wide state each test starts from.

The tests run in one process, and some of them change what is global to it: torch's thread
count (``uavswarm ... --threads``, the thread tests), the SIGINT/SIGTERM handlers (training
installs its own while it runs), the working directory.  Each test starts from the same state
and whatever it changed is put back after it, so that no test's result depends on which
files ran before it.  The thread count is ``tests._harness.TEST_THREADS``.
"""

from __future__ import annotations

import os
import signal

import pytest
import torch

from tests._harness import TEST_THREADS

SIGNALS = (signal.SIGINT, signal.SIGTERM)


def pytest_configure(config) -> None:
    torch.set_num_threads(TEST_THREADS)


@pytest.fixture(autouse=True)
def _process_state(monkeypatch):
    """Every test starts at ``TEST_THREADS`` threads, with the default signal handlers, in the
    directory it was started in, without ``UAVSWARM_THREADS``; all of it is put back after."""
    monkeypatch.delenv("UAVSWARM_THREADS", raising=False)
    torch.set_num_threads(TEST_THREADS)
    handlers = {s: signal.getsignal(s) for s in SIGNALS}
    cwd = os.getcwd()
    yield
    torch.set_num_threads(TEST_THREADS)
    for s, handler in handlers.items():
        signal.signal(s, handler)
    os.chdir(cwd)
