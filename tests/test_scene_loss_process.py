"""A control node killed mid-contact, as real graphs on the realtime clock: the wall (the scene's publisher) and
can_sensing (the device's states over CAN). Every brake must be released, each for its reason; the time from the
kill to the first zero-current drive is printed (the figure of docs/safety.md), never asserted."""

import os
import signal
import time

import numpy as np
import pytest

from graphutil import REPO, Graph, first_message
from passive_haptics.messages import BrakeStatus, Event
from passive_haptics.records.report import load_run

pytestmark = pytest.mark.process

VIRTUAL_WALL = os.path.join(REPO, "launch", "virtual_wall.toml")


def kill_mid_contact(run_dir: str, node: str, *args: str) -> tuple[int, str, int]:
    """virtual_wall on the realtime clock; SIGKILL of ``node`` in the slide (the hand slides along the wall from 2.0 to
    3.5 s of simulated time), once the brakes hold. (exit code, summary, the kill's CLOCK_MONOTONIC ns: the clock of
    the log's stamps)."""
    with Graph(VIRTUAL_WALL, run_dir, "clock=realtime", "sim_duration=4.0", *args) as g:
        manifest = g.wait_running(timeout=60)
        endpoint = {t: n["endpoint"] for n in manifest["nodes"] for t in n["publishes"]}
        # the device's phase events, a few a run (its 1 kHz truth would leave a loaded test behind)
        first_message(endpoint["events"], "events", Event, timeout=60, what="the slide",
                      predicate=lambda m: m["name"] == "phase" and m["detail"] == "slide")
        first_message(endpoint["brake_status"], "brake_status", BrakeStatus, timeout=30, what="engaged brakes",
                      predicate=lambda m: not m["released"] and max(m["current_A"]) > 0.0)
        pid = g.node_pid(node)
        killed_ns = time.monotonic_ns()
        os.kill(pid, signal.SIGKILL)
        code, out, err = g.wait(timeout=90)
    return code, out + err, killed_ns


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
    after = bc["stamp_ns"] > killed_ns
    reasons = [r for r, a in zip(bc["release_reason"], after) if a]
    assert "stale_scene" in reasons, f"no stale_scene release after the wall died: {sorted(set(reasons))}"
    first = int(np.nonzero(after)[0][reasons.index("stale_scene")])
    # from the planner's first stale_scene on, no command holds a brake: released, each for the stale scene
    assert (bc["torque_N_m"][first:] == 0.0).all() and set(bc["release_reason"][first:]) == {"stale_scene"}
    release = first_release_after(bd, killed_ns)
    print(f"\n{device}, contact={contact}: wall killed; first zero drive {(bd['stamp_ns'][release] - killed_ns) / 1e6:.1f} ms after the kill, "
          f"{int(((bd['stamp_ns'] > killed_ns) & (bd['current_A'].max(axis=1) > 0)).sum())} non-zero drives after it; "
          f"first stale_scene command {(bc['stamp_ns'][first] - killed_ns) / 1e6:.1f} ms after")
    # the wall is required: its loss stops the experiment, and the summary says why
    assert code == 1 and "required node wall exited with code -9" in out, out


def test_killing_can_sensing_releases_every_brake_through_the_watchdog(tmp_path):
    run_dir = str(tmp_path / "run")
    code, out, killed_ns = kill_mid_contact(run_dir, "can_sensing", "device=can")
    # not required: the graph goes on without the device's states, to the emulator's sim_duration, and says so
    assert code == 1 and "lost can_sensing: exit code -9" in out, out
    d = load_run(run_dir)["data"]
    bd, st = d["brake_drive"], d["brake_status"]
    release = first_release_after(bd, killed_ns)
    later = st["stamp_ns"] > bd["stamp_ns"][release]
    # no states, so no commands: the brake node's watchdog releases for the commands it no longer gets (a driver
    # whose status frames stop being read may be named later: driver_lost)
    assert later.any() and st["released"][later].all()
    assert st["watchdog"][np.nonzero(later)[0][0]] in ("command_timeout", "stale_state")
    print(f"\ncan: can_sensing killed; first zero drive {(bd['stamp_ns'][release] - killed_ns) / 1e6:.1f} ms after the kill")
