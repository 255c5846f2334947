"""A control node killed mid-contact, as real graphs on the realtime clock: the wall (the scene's publisher) and
can_sensing (the device's states over CAN). Every brake must be released, each for its reason; the time from the
kill to the first zero-current drive is printed (the figure of docs/safety.md), never asserted."""

import os
import signal
import time

import numpy as np
import pytest

from graphutil import REPO, Graph, above_the_graph, first_message
from passive_haptics.messages import BrakeStatus
from passive_haptics.records.mcaplog import LogReader
from passive_haptics.records.report import load_run

pytestmark = pytest.mark.process

VIRTUAL_WALL = os.path.join(REPO, "launch", "virtual_wall.toml")
HELD = 10  # brake_status reports in a row (50 Hz): 0.2 s


def kill_mid_contact(run_dir: str, node: str, *args: str, sig: int = signal.SIGKILL) -> tuple[int, str, int]:
    """virtual_wall on the realtime clock; SIGKILL (or ``sig``) of ``node`` once the brakes have held the hand at the
    wall for ``HELD`` brake_status reports in a row (the press, or the slide after it). (exit code,
    summary, the kill's CLOCK_MONOTONIC ns: the clock of the log's stamps)."""
    held = [0]

    def holding(m: dict) -> bool:  # a low-rate topic: a test starved by the graph does not fall behind it
        held[0] = held[0] + 1 if not m["released"] and max(m["current_A"]) > 0.0 else 0
        return held[0] >= HELD

    with Graph(VIRTUAL_WALL, run_dir, "clock=realtime", *args) as g:
        manifest = g.wait_running(timeout=60)
        brake = next(n["endpoint"] for n in manifest["nodes"] if n["name"] == "brake")
        with above_the_graph():  # the kill mid-contact, not after a starved test caught up (graphutil.above_the_graph)
            first_message(brake, "brake_status", BrakeStatus, timeout=60, what="brakes holding", predicate=holding)
            pid = g.node_pid(node)
            killed_ns = time.monotonic_ns()
            os.kill(pid, sig)
        code, out, err = g.wait(timeout=90)
    return code, out + err, killed_ns


def last_status(run_dir: str, node: str) -> dict:
    """The final node_status of ``node`` in the run's log."""
    last = {}
    for _, _, msg in LogReader(os.path.join(run_dir, "log.mcap")).messages(["node_status"]):
        last[msg["node"]] = msg
    return last[node]


def first_release_after(bd: dict, killed_ns: int) -> int:
    """The index of the first drive after the kill from which every drive is zero current, to the log's end."""
    after = bd["stamp_ns"] > killed_ns
    held = after & (bd["current_A"].max(axis=1) > 0.0)
    assert after.any(), "no drive after the kill"
    start = np.nonzero(held)[0][-1] + 1 if held.any() else np.nonzero(after)[0][0]
    assert start < len(held), f"a brake still drew current at the log's end ({int(held.sum())} drives after the kill)"
    return int(start)


@pytest.mark.parametrize("device, contact", [("sim", "planner"), ("can", "planner"), ("sim", "wall")])
def test_killing_the_wall_releases_every_brake_as_a_stale_scene(tmp_path, device, contact):
    """contact=planner: the planner renders against the wall's scene, whose publisher is gone; contact=wall (the
    three-hop loop): the wall_contact publisher is gone. Either way the planner releases (stale_scene)."""
    run_dir = str(tmp_path / "run")
    code, out, killed_ns = kill_mid_contact(run_dir, "wall", f"device={device}", f"contact={contact}")
    d = load_run(run_dir)["data"]
    bc, bd = d["brake_command"], d["brake_drive"]
    release = first_release_after(bd, killed_ns)  # every brake released, to the end
    # the wall is required: its loss stops the experiment, and the summary says why
    assert code == 1 and "stopped: required node wall exited with code -9" in out, out
    planner = last_status(run_dir, "planner")["counters"]
    after = bc["stamp_ns"] > killed_ns
    reasons = [r for r, a in zip(bc["release_reason"], after) if a]
    # on the sim graph (one core's worth) the planner always ran again before the graph's stop, and the logger
    # recorded it; on the CAN graph, which takes both cores, the stop may come first, or the planner's stale_scene
    # releases after the logger's last record (its counter says so; CI once, beside two burners)
    if device == "sim":
        assert "stale_scene" in reasons, f"no stale_scene release after the wall died: {sorted(set(reasons))}"
    if "stale_scene" in reasons:
        # it planned after it saw the scene's publisher gone: from its first stale_scene on, no command holds a
        # brake (each released for the stale scene, unless its state was bad first: that reason is kept)
        first = int(np.nonzero(after)[0][reasons.index("stale_scene")])
        assert (bc["torque_N_m"][first:] == 0.0).all()
        assert set(bc["release_reason"][first:]) <= {"stale_scene", "invalid_state", "stale_state"}
        how = f"first stale_scene command {(bc['stamp_ns'][first] - killed_ns) / 1e6:.1f} ms after"
    elif planner.get("releases_stale_scene"):
        how = "the planner released for the stale scene after the logger's last record"
    else:
        # the graph's stop for the required wall came first (the loaded CAN graph: the planner had no CPU before
        # it): the brake node released on its way out; the planner planned no state after it could have known
        how = "the run stopped before the planner ran again"
    print(f"\n{device}, contact={contact}: wall killed; first zero drive {(bd['stamp_ns'][release] - killed_ns) / 1e6:.1f} ms "
          f"after the kill, {int(((bd['stamp_ns'] > killed_ns) & (bd['current_A'].max(axis=1) > 0)).sum())} non-zero drives "
          f"after it; {how}")


def test_killing_can_sensing_releases_every_brake_through_the_watchdog(tmp_path):
    run_dir = str(tmp_path / "run")
    code, out, killed_ns = kill_mid_contact(run_dir, "can_sensing", "device=can")
    # not required: the graph goes on without the device's states, to the emulator's sim_duration, and says so
    assert code == 1 and "lost can_sensing: exit code -9" in out, out
    d = load_run(run_dir)["data"]
    bd, st = d["brake_drive"], d["brake_status"]
    release = first_release_after(bd, killed_ns)
    # no states, so no commands: the brake node's watchdog releases for the commands it no longer gets, and stays
    # released to the end (on the loaded machine its drivers' status frames may come late first: driver_lost). A
    # command of a state sensed before the kill may still arrive and engage after a first release (CI once: a
    # status released, the next engaged): from the last command on, every status is released
    last_command = int(d["brake_command"]["stamp_ns"].max())
    released = np.nonzero((st["stamp_ns"] > max(killed_ns, last_command)) & st["released"])[0]
    assert len(released), "the watchdog never released after can_sensing died"
    assert st["released"][released[0]:].all()
    assert st["watchdog"][released[0]] in ("command_timeout", "stale_state", "driver_lost")
    print(f"\ncan: can_sensing killed; first zero drive {(bd['stamp_ns'][release] - killed_ns) / 1e6:.1f} ms after the kill")
