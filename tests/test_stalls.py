"""benchmarks/stalls.py's reading of a run's stamps: the graph's freezes and the node silent before a release
(the attribution docs/performance.md gives for the CAN graph's releases without a fault)."""

from __future__ import annotations

import os
import sys

import numpy as np

from graphutil import REPO

sys.path.insert(0, os.path.join(REPO, "benchmarks"))
import stalls  # noqa: E402

MS = 1_000_000


def ticks(start_ms: float, end_ms: float) -> np.ndarray:
    return (np.arange(start_ms, end_ms, 1.0) * MS).astype(np.int64)


def test_a_freeze_is_a_stretch_without_any_message_of_any_topic():
    device = np.concatenate([ticks(0, 100), ticks(150, 300)])  # the device stopped 50 ms at 100 ms
    assert len(stalls.graph_freezes(np.concatenate([device, ticks(0.3, 300)]))) == 0  # the host went on meanwhile
    host = np.concatenate([ticks(0.3, 100), ticks(150.3, 300)])  # the host stopped with it
    freezes = stalls.graph_freezes(np.concatenate([device, host]))
    assert freezes.tolist() == [[int(99.3 * MS), int(50.7 * MS)]]
    assert len(stalls.graph_freezes(np.concatenate([ticks(0, 100), ticks(118, 200)]))) == 0  # 19 ms: not one
    releases = [(151 * MS, "command_timeout"), (165 * MS, "stale_state"), (200 * MS, "driver_lost")]
    assert stalls.releases_in_freezes(releases, freezes) == 2  # in it or within 20 ms of its end (150 ms)


def test_the_node_silent_before_a_release_is_the_first_of_the_chain():
    device = np.concatenate([ticks(0, 100), ticks(130, 300)])
    sensing = np.concatenate([ticks(0.1, 100), ticks(130.1, 200), ticks(215, 300)])  # the bus: 15 ms at 200 ms
    planner = np.concatenate([ticks(0.2, 100), ticks(130.2, 200), ticks(215.2, 250), ticks(270, 300)])
    stamps = {"device_truth": device, "joint_state": sensing, "brake_command": planner}
    releases = [(131 * MS, "command_timeout"), (216 * MS, "stale_state"), (271 * MS, "command_timeout"),
                (290 * MS, "driver_lost")]
    assert stalls.silent_before(releases, stamps) == {"command_timeout@device": 1, "stale_state@sensing": 1,
                                                     "command_timeout@planner": 1, "driver_lost@brake": 1}
