"""The `uavswarm` command's entry point (also `python -m scenarios`): a clean Ctrl-C at start-up.

Before a command runs, its modules are imported (torch, numba, the kernels: a second or more).
A SIGINT that lands then would raise ``KeyboardInterrupt`` inside some library's import and end
with that import's traceback (even a ``RecursionError``); here it is held until the imports are
done, and the command then exits with code 130 and one line, before anything is written.  Once
the command runs, its own handlers take over (Ctrl-C saves and exits 130, ``scenarios.train``).
"""

from __future__ import annotations

import importlib
import signal
import sys

COMMAND = "scenarios.cli"
"""The module whose ``main(argv)`` is the command."""


def run(argv: list[str] | None = None) -> int:
    """Import the command with SIGINT held, then run it (130 when a SIGINT came meanwhile)."""
    held: list[int] = []
    previous = signal.signal(signal.SIGINT, lambda signum, frame: held.append(signum))
    try:
        main = importlib.import_module(COMMAND).main
    finally:
        signal.signal(signal.SIGINT, previous)
    if held:
        print("uavswarm: interrupted while starting, before anything was written", file=sys.stderr)
        return 130
    return main(argv)


if __name__ == "__main__":
    sys.exit(run())
