"""The CAN back-end as real processes: a python-can-remote server sharing a `virtual` bus on 127.0.0.1,
the device emulator playing the boards, can_sensing and the brake node on that bus."""

import json
import math
import os

import can
import numpy as np
import pytest

from graphutil import REPO, Graph, member_bus, node_status, run_inproc, run_processes, shutdown_bus
from passive_haptics.can import DEFAULT_DBC, read_frames
from passive_haptics.records.report import load_run, run_summary

pytestmark = pytest.mark.process

VIRTUAL_WALL = os.path.join(REPO, "launch", "virtual_wall.toml")


def run_graph(run_dir, *args):
    """One run to its end, one process per node (without the post-run report: the tests read the log)."""
    code, out = run_processes(VIRTUAL_WALL, run_dir, *args)
    assert code == 0, out
    run = load_run(run_dir)
    return run, run_summary(run_dir, run)


@pytest.fixture(scope="module")
def sim_and_can(tmp_path_factory):
    base = tmp_path_factory.mktemp("can")
    # the sim reference in one process (its control topics are the multi-process run's, tests/test_inproc.py)
    code, out = run_inproc(VIRTUAL_WALL, str(base / "sim"), "device=sim", "clock=lockstep", "seed=2")
    assert code == 0, out
    sim_run = load_run(str(base / "sim"))
    sim = sim_run, run_summary(str(base / "sim"), sim_run)
    over_can = run_graph(str(base / "can"), "device=can", "clock=lockstep", "seed=2")  # default frame timeout
    return sim, over_can, str(base / "can")


def on_sim_time(run, topic, field):
    """A field of a topic against simulated time (from device_truth, paired by stamps)."""
    d = run["data"]
    truth = d["device_truth"]
    t = np.interp(d[topic]["stamp_ns"], truth["stamp_ns"], truth["sim_time_s"])
    return t, d[topic][field]


def test_can_experiment_gives_the_sim_experiments_wall(sim_and_can):
    """Same seed, same physics (shared code), same sensing algorithm: the wall behaves the same within
    0.5 mm of peak penetration, 2 % of contact time and 0.5 mm RMS of endpoint path (measured: 0.02 mm,
    0.02 %, 0.06 mm). The residue comes from the frames' quantisation (1 mN·m torques, 1 mA currents)."""
    (sim_run, sim), (can_run, over_can), _ = sim_and_can
    for s in (sim, over_can):  # every tick answered by its own command, no wall-clock watchdog in device time
        assert s["lockstep_timeouts"] == 0 and not s["watchdog_releases"], s["node_counters"]
    assert over_can["superseded_states"] == 0
    assert not over_can["node_counters"]["can_sensing"].get("incomplete_cycles")
    valid = can_run["data"]["joint_state"]["valid"].all(axis=1)
    last_valid = int(np.nonzero(valid)[0][-1])
    assert valid[:last_valid].all()  # no false frame timeout in lockstep (after the emulator's end, a true one)
    assert over_can["sim_time_s"] == pytest.approx(sim["sim_time_s"], abs=0.01)
    assert abs(over_can["penetration_max_m"] - sim["penetration_max_m"]) < 0.0005
    assert abs(over_can["contact_fraction"] - sim["contact_fraction"]) < 0.02
    ts, xs = sim_run["data"]["device_truth"]["sim_time_s"], sim_run["data"]["device_truth"]["endpoint_m"]
    tc, xc = can_run["data"]["device_truth"]["sim_time_s"], can_run["data"]["device_truth"]["endpoint_m"]
    diff = np.stack([np.interp(ts, tc, xc[:, k]) for k in range(2)], axis=1) - xs
    assert float(np.sqrt((diff ** 2).sum(axis=1).mean())) < 0.0005
    assert over_can["brake_power_max_W"] <= 0.0
    assert over_can["contact_fraction"] > 0.3  # the hand did meet the wall over CAN


def test_recorded_can_frames_give_the_logged_angles(sim_and_can):
    """can.blf, read back with python-can's reader and decoded with cantools through the DBC, holds the
    encoder counts behind every joint_state angle in the MCAP log, in order."""
    import cantools

    _, (can_run, _), run_dir = sim_and_can
    db = cantools.database.load_file(DEFAULT_DBC)
    params = next(n["params"] for n in can_run["manifest"]["nodes"] if n["name"] == "can_sensing")
    cpr = params["device"].get("counts_per_rev", 10000)
    frames = {0: [], 1: []}
    for msg in read_frames(os.path.join(run_dir, "can.blf")):
        for j in (0, 1):
            if msg.arbitration_id == db.get_message_by_name(f"ENCODER_{j}").frame_id:
                frames[j].append(db.decode_message(msg.arbitration_id, msg.data)["counts"] * 2 * math.pi / cpr)
    q = can_run["data"]["joint_state"]["q_rad"]
    valid = can_run["data"]["joint_state"]["valid"].all(axis=1)
    for j in (0, 1):
        assert len(frames[j]) >= valid.sum()
        it = iter(frames[j])
        for value in q[valid, j]:  # each logged angle is a recorded frame's, in the same order
            assert any(abs(value - f) < 1e-12 for f in it), f"joint {j}: angle {value} not in the CAN record"


FAULTS = {
    # fault: (the counter that must show it, the fault's start in simulated s)
    "drop": ("bad_counter", 0.0),
    "stuck": ("bad_counter", 1.5),
    "bad_counter": ("bad_counter", 1.5),
    "silence": ("frame_timeouts", 1.5),
}


@pytest.mark.parametrize("fault", sorted(FAULTS))
def test_injected_faults_are_detected_and_release_the_brakes(tmp_path, fault):
    counter, _ = FAULTS[fault]
    run, summary = run_graph(str(tmp_path / "run"), "device=can", f"faults={fault}", "sim_duration=2.5")
    d = run["data"]
    js, bc, bd = d["joint_state"], d["brake_command"], d["brake_drive"]
    invalid = ~js["valid"].all(axis=1)
    assert invalid.any(), f"{fault}: no joint was ever marked invalid"
    # never a command computed from an invalid state: every one of them is a full release
    bad_states = set(js["stamp_ns"][invalid].tolist())
    for k, src in enumerate(bc["source_stamp_ns"].tolist()):
        if src in bad_states:
            assert (bc["torque_N_m"][k] == 0.0).all() and bc["release_reason"][k] == "invalid_state"
    for k, src in enumerate(bd["source_stamp_ns"].tolist()):
        if src in bad_states:
            assert (bd["current_A"][k] == 0.0).all()
    # and node_status reports it
    from passive_haptics.records.mcaplog import LogReader

    last = {}
    for _, _, msg in LogReader(os.path.join(str(tmp_path / "run"), "log.mcap")).messages(["node_status"]):
        last[msg["node"]] = msg
    assert last["can_sensing"]["counters"].get(counter, 0) >= 1, last["can_sensing"]["counters"]
    # no valid state carries a velocity differenced across a gap (the estimator restarts after an outage)
    assert abs(js["qdot_rad_s"][~invalid]).max() < 5.0
    if fault == "stuck":  # a frozen board stays invalid: the brakes stay released to the end
        assert invalid[-10:].all() and (bd["current_A"][-10:] == 0.0).all()


@pytest.mark.parametrize("bus_in_emulator", ["false", "true"])
def test_unknown_ids_wrong_dlc_and_error_frames_are_counted_and_survived(tmp_path, bus_in_emulator):
    """Foreign frames on the run's bus: counted by can_sensing, and the graph runs on. The run has no end
    of its own (the SCHED_FIFO graph can starve this test's process for seconds on a 2-core machine: a
    fixed-length run may end before the frames are sent), it is stopped once the counters are seen. Was: the
    default sim_duration (5.5 s) ended it; under load the emulator had ended the run and the bus server was gone
    before the test joined the bus (ConnectionRefusedError) or before can_sensing counted the frames."""
    from passive_haptics.records.report import run_summary as summary_of

    run_dir = str(tmp_path / "run")
    with Graph(VIRTUAL_WALL, run_dir, "device=can", f"bus_in_emulator={bus_in_emulator}", "sim_duration=3600") as g:
        manifest = g.wait_running()
        sensing = next(n for n in manifest["nodes"] if n["name"] == "can_sensing")
        bus = member_bus(manifest, g.secret)
        try:
            for _ in range(5):
                bus.send(can.Message(arbitration_id=0x555, data=bytes(8), is_extended_id=False))
            for _ in range(3):
                bus.send(can.Message(arbitration_id=0x100, data=bytes(3), is_extended_id=False))  # ENCODER_0 is DLC 8
            for _ in range(2):
                bus.send(can.Message(arbitration_id=0x0, is_error_frame=True, data=bytes(0)))
            c = node_status(sensing["endpoint"], "can_sensing", timeout=90, predicate=lambda s: (
                s["counters"].get("unknown_id", 0) >= 5 and s["counters"].get("wrong_dlc", 0) >= 3
                and s["counters"].get("error_frame", 0) >= 2))["counters"]
        finally:
            shutdown_bus(bus)
        code, out, err = g.interrupt()
    assert code == 0, err
    summary = summary_of(run_dir)
    assert summary["sim_time_s"] > 0 and not summary["lost_nodes"], summary  # the graph ran on, nothing lost
    assert c["published"] > 0


def test_lockstep_silence_is_caught_by_the_counters(tmp_path):
    """On the lockstep clock the frame timeout is long (the graph's stalls must not count), so a 200 ms
    bus silence is caught by the sample counters that ran on meanwhile: the first cycle after it is invalid
    and the velocity estimate restarts, never differencing 200 ms of motion over one period."""
    run, _ = run_graph(str(tmp_path / "run"), "device=can", "clock=lockstep", "faults=silence", "sim_duration=2.5")
    js = run["data"]["joint_state"]
    valid = js["valid"].all(axis=1)
    assert (~valid).any() and run["node_counters"]["can_sensing"].get("bad_counter", 0) >= 1
    assert abs(js["qdot_rad_s"][valid]).max() < 5.0


def test_the_bus_served_by_the_emulator_gives_the_same_run_as_a_bus_server_process(sim_and_can, tmp_path):
    """bus_in_emulator=true (the boards on the emulator's in-process virtual bus, python-can-remote served
    from its process) and the separate bus server carry the same frames: in lockstep, the control topics
    are the same message for message; the run ends when the emulator ends it, every node with exit code 0."""
    from passive_haptics.records.compare import compare_logs

    *_, separate = sim_and_can
    inside = str(tmp_path / "inside")
    code, out = run_processes(VIRTUAL_WALL, inside, "device=can", "clock=lockstep", "seed=2", "bus_in_emulator=true")
    assert code == 0, out
    with open(os.path.join(inside, "graph.json")) as fh:
        manifest = json.load(fh)
    assert "required node device_emulator exited with code 0" in out
    assert "can_server" not in {n["name"] for n in manifest["nodes"]}
    assert all(n["exit_codes"] == [0] for n in manifest["nodes"]), manifest["nodes"]
    diffs = compare_logs(os.path.join(separate, "log.mcap"), os.path.join(inside, "log.mcap"),
                         topics=("joint_state", "wall_contact", "brake_command", "brake_drive", "device_truth"))
    assert all(d.identical and d.count_a > 100 for d in diffs), "\n".join(map(str, diffs))
