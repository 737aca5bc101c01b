"""The core plays the recorded golden trajectories bit for bit.

``tests/data/core_trajectories.npz`` holds, for every world of
``tests/data/record_trajectories.py`` (the paper's world with 10,000 rows, several collectors,
endpoint collisions, intruder rewards, no sensing, frozen rows and partial resets, float64,
the relative/ego/ego_cpa frames, per-task intruder paths, per-task channels, the proximity
shaping, per-row seeds), a digest of every state and result array at every slot.  The core
replays each world from the same seeds and must give the same bytes: positions, headings,
velocities, observations, rewards, collected data, endings, causes, connections and GN data.
A change meant to move these numbers re-records the file
(``python tests/data/record_trajectories.py``) and says why in its commit.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from tests.data.record_trajectories import (
    FIELDS,
    PATH,
    WORLDS,
    canonical,
    load,
    play,
    slot_difference,
)
from uavswarm import CAUSES


@pytest.fixture(scope="module")
def recording():
    return load(PATH)


def test_the_recording_is_of_these_worlds(recording):
    meta, rec = recording
    assert meta["worlds"] == json.loads(canonical(WORLDS)), \
        "WORLDS changed since the recording: re-record (python tests/data/record_trajectories.py)"
    assert sorted(rec) == sorted(WORLDS) and meta["fields"] == list(FIELDS)
    for name, spec in WORLDS.items():
        assert rec[name]["digest"].shape == (spec["steps"] + 1, len(FIELDS)), name


ALL = {"goal", "collision", "lost"}
SHOWS = {"three_collectors": ALL | {"collector partner"},
         "pursue_blind": ALL | {"collector partner"},
         "endpoint": {"goal", "lost"}, "frozen_rows": ALL, "relative": ALL, "ego": ALL,
         "ego_cpa": ALL, "channel": ALL, "proximity": ALL}
"""Endings each world's trajectory shows in its state (with autoreset and one collector a row
is reset in the slot that ends it, so its cause is never seen)."""


@pytest.mark.parametrize("name", list(WORLDS))
def test_the_core_replays_the_recorded_trajectory(name, recording):
    meta, rec = recording
    causes, ended, partners, slots = set(), 0, 0, 0
    for s, slot in enumerate(play(WORLDS[name])):
        diff = slot_difference(name, s, slot, rec[name], meta["kept_rows"])
        assert diff is None, f"{diff}; recorded with numpy {meta['numpy']}, numba " \
                             f"{meta['numba']} on {meta['machine']}"
        causes |= {CAUSES[c] for c in np.unique(slot["cause"])}
        ended += int(slot["terminated"].sum())
        partners += int(slot["collided_with_collector"].sum())
        slots += 1
    assert slots == len(rec[name]["digest"])
    assert ended > 0  # the world's episodes do end within the recording
    assert causes | ({"collector partner"} if partners else set()) >= SHOWS.get(name, set())
