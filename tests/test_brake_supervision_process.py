"""The red-team case as real processes: another process sends BRAKE_CMD frames onto the emulated CAN bus (a
python-can-remote client, as a foreign board or user would) to engage a brake while the host commands 0 A.
The driver releases on the bad counter and reports it, the brake node sees the fault bit (or the current it
did not command): brakes released, counted, a brake_fault event in the log, and the run stopped with exit 1."""

import os
import time

import can
import numpy as np
import pytest

from graphutil import REPO, Graph, member_bus, shutdown_bus
from passive_haptics.can import DeviceCodec
from passive_haptics.records.mcaplog import LogReader
from passive_haptics.records.report import load_run

pytestmark = pytest.mark.process

VIRTUAL_WALL = os.path.join(REPO, "launch", "virtual_wall.toml")


def test_foreign_brake_frames_are_detected_released_reported_and_stop_the_run(tmp_path):
    run_dir = str(tmp_path / "run")
    codec = DeviceCodec(joints=2)
    with Graph(VIRTUAL_WALL, run_dir, "device=can", "sim_duration=30.0") as g:
        manifest = g.wait_running()
        bus = member_bus(manifest, g.secret)
        sent = 0
        try:
            end = time.monotonic() + 60  # bound: the run stops long before (30 s of simulated time otherwise)
            while g.proc.poll() is None and time.monotonic() < end:
                try:
                    bus.send(codec.brake_command_frame(0, 1.6, True, sent))  # 1.6 A on brake 0
                except (OSError, can.CanError):
                    break  # the run stopped and took its bus server with it
                sent += 1
                time.sleep(0.001)
        finally:
            shutdown_bus(bus)
        code, out, err = g.wait(timeout=60)
    assert sent > 0
    assert code == 1, f"{out}\n{err}"  # the brake node, required, exited 1
    final = {n["name"]: n for n in load_run(run_dir)["manifest"]["nodes"]}
    assert final["brake"]["exit_codes"] == [1]
    events = [m for _, _, m in LogReader(os.path.join(run_dir, "log.mcap")).messages(["brake_events"])]
    # on a loaded machine a current deficit of the other brake (its measured current late) may be reported first
    faults = [m for m in events if m["name"] == "brake_fault"]
    assert faults and faults[0]["values"]["brake"] == 0.0, events  # the brake the foreign frames engaged
    assert all(m["name"] in ("brake_fault", "brake_current_deficit") for m in events), events
    last = {}
    for _, _, m in LogReader(os.path.join(run_dir, "log.mcap")).messages(["node_status"]):
        last[m["node"]] = m
    counters = last["brake"]["counters"]
    assert counters.get("brake_driver_fault", 0) + counters.get("brake_current_excess", 0) >= 1, counters
    run = load_run(run_dir)
    status = run["data"]["brake_status"]
    assert status["watchdog"][-1] == "brake_fault" and status["released"][-1]
    drive = run["data"]["brake_drive"]
    fault_at = faults[0]["stamp_ns"]
    after = drive["stamp_ns"] > fault_at
    assert after.any() and (drive["current_A"][after] == 0.0).all()  # released from the fault on
    assert np.isfinite(drive["current_A"]).all()
