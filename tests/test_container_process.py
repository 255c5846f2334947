"""A component container killed mid-contact, as a real graph on the realtime clock (device=can compose=loop):
the brake node dies with the container, so the drivers' own command timeout releases (in the device emulator,
a process apart, as the real boards are). The time from the kill to the brakes' release is printed (the figure
of docs/safety.md), never asserted."""

import json
import os
import signal
import time

import numpy as np
import pytest

from graphutil import Graph, TopicListener, above_the_graph, first_message
from test_scene_loss_process import HELD, VIRTUAL_WALL, kill_mid_contact
from passive_haptics.messages import BrakeStatus, DeviceTruth
from passive_haptics.records.report import load_run

pytestmark = pytest.mark.process

RELEASED = 0.05  # of the capacity the brakes held at the kill: released (the coil current's lag makes it a decay)


def released_after(truth: dict, killed_ns: int) -> float:
    """Seconds from the kill to the first true state from which every brake's capacity stays below RELEASED of
    what it held at the kill (the emulator's device_truth: the physics, not a command)."""
    stamps, capacity = truth["stamp_ns"], np.asarray(truth["brake_capacity_N_m"])
    before = stamps <= killed_ns
    assert before.any() and (~before).any(), "no true state on both sides of the kill"
    held = capacity[before][-1]
    assert held.max() > 0.0, "the brakes held nothing at the kill"
    low = (capacity <= RELEASED * held.max()).all(axis=1) & ~before
    assert low[-1], f"a brake still held {capacity[-1]} N·m at the log's end"
    first = len(low) - int(np.argmin(low[::-1]))  # the start of the last run of released states
    return (stamps[first] - killed_ns) / 1e9


def test_killing_the_container_mid_contact_releases_through_the_drivers_timeout(tmp_path):
    """The launcher is paused (SIGSTOP) over the kill: it would stop the emulated device, whose drivers must be seen
    releasing (a real device outlives its host's run), at once; the device's true states are read from it live."""
    run_dir = str(tmp_path / "run")
    held = [0]

    def holding(m: dict) -> bool:
        held[0] = held[0] + 1 if not m["released"] and max(m["current_A"]) > 0.0 else 0
        return held[0] >= HELD

    with Graph(VIRTUAL_WALL, run_dir, "clock=realtime", "device=can", "compose=loop") as g:
        manifest = g.wait_running(timeout=60)
        endpoint = {n["name"]: n["endpoint"] for n in manifest["nodes"]}
        # above the graph's SCHED_FIFO nodes where permitted: starved behind them on a loaded machine the test saw
        # the hold and set up its listener only as the run ended (CI, twice, beside two burners and another test)
        with above_the_graph():
            first_message(endpoint["brake"], "brake_status", BrakeStatus, timeout=60, what="brakes holding",
                          predicate=holding)
            truth = TopicListener(endpoint["device_emulator"], "device_truth", DeviceTruth)
            first_message(endpoint["device_emulator"], "device_truth", DeviceTruth, timeout=30)  # the listener's peer is up
        assert g.proc.poll() is None, "the run ended before the kill (the hold came at its end, on a loaded machine)"
        os.kill(g.proc.pid, signal.SIGSTOP)
        try:
            killed_ns = time.monotonic_ns()
            os.kill(g.node_pid("brake"), signal.SIGKILL)
            heard = truth.messages
            end = time.monotonic() + 60  # until the brakes let go, or 1 s of the device's life after the kill
            while time.monotonic() < end and not any(
                    m["stamp_ns"] > killed_ns + 1_000_000_000 or (m["stamp_ns"] > killed_ns and
                                                                  max(m["brake_capacity_N_m"]) == 0.0) for m in heard):
                time.sleep(0.05)
            assert heard and heard[-1]["stamp_ns"] > killed_ns, (
                f"the device said nothing after the kill (heard {len(heard)} states"
                + (f", the last {(heard[-1]['stamp_ns'] - killed_ns) / 1e6:.1f} ms after it)" if heard else ")"))
        finally:
            os.kill(g.proc.pid, signal.SIGCONT)
        states = truth.stop()
        code, out, err = g.wait(timeout=90)
    out += err
    # the container holds the required brake and wall: its death is theirs, the run stops and says so
    assert code == 1 and "required node" in out and "exited with code -9" in out, out
    assert "lost brake: exit code -9" in out and "lost planner: exit code -9" in out, out
    cols = {"stamp_ns": np.array([m["stamp_ns"] for m in states]),
            "brake_capacity_N_m": [m["brake_capacity_N_m"] for m in states]}
    delay_s = released_after(cols, killed_ns)
    print(f"\ncan, compose=loop: container killed; brakes below {RELEASED:.0%} of their capacity {delay_s * 1e3:.1f} ms "
          f"after the kill")


def test_a_stalled_container_is_killed_by_the_launcher_and_the_drivers_release(tmp_path):
    run_dir = str(tmp_path / "run")
    # a run long enough to outlast the stall timeout: at 5.5 s the device once ended the run first
    code, out, stopped_ns = kill_mid_contact(run_dir, "brake", "device=can", "compose=loop", "sim_duration=60",
                                             sig=signal.SIGSTOP)
    manifest = json.load(open(os.path.join(run_dir, "graph.json")))
    # silent for its stall_timeout_s (2 s): killed, and that is a required node's death
    assert "container loop: no node_status" in out and "stalled, killed" in out, out
    assert manifest["stalled_containers"]["loop"] > 2.0 and code == 1, out
    assert "exited with code -9" in out, out
    delay_s = released_after(load_run(run_dir)["data"]["device_truth"], stopped_ns)
    print(f"\ncan, compose=loop: container stopped (SIGSTOP); brakes below {RELEASED:.0%} of their capacity "
          f"{delay_s * 1e3:.1f} ms after; killed by the launcher {manifest['stalled_containers']['loop']:.2f} s after "
          f"its last node_status")
