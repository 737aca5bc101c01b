"""The tiny scenario (paper's world, horizon 10, a few tasks and iterations) that the CLI and
sweep tests run through the ``uavswarm`` command: one text, each test file picks its ``[study]``
grid with :func:`tiny_scenario`."""

from __future__ import annotations

BASE = """\
extends = "paper"
name = "tiny"

[world]
horizon = 10

[tasks]
n_train = 3
n_validation = 2
n_eval = 3

[train]
meta_batch = 2
inner_updates = 2
episodes = 2
iterations = 4
vanilla_iterations = 3
checkpoint_every = 2
validate_every = 2
validation_updates = 1
validation_episodes = 2

[eval]
updates = 1
episodes = 2
eval_episodes = 2
"""


def tiny_scenario(study: str) -> str:
    """``BASE`` with ``study`` (TOML lines) as its ``[study]`` table; the grid's common part
    (0 and 2 intruders, 5 m steps, 10 m sensing, 2 tasks × 2 episodes) is written here."""
    return (f'{BASE}\n[study]\nintruders = [0, 2]\nintruder_step = [5.0]\nsensing_range = [10.0]\n'
            f'{study.strip()}\ntasks = 2\nepisodes = 2\n')
