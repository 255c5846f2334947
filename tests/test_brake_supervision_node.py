"""The brake node acting on what its drivers report and refusing stamps from the future, node-level:
the node built from its config, its handlers called, its publications captured (no graph)."""

import time

import pytest

from passive_haptics.graph.bus import ipc_endpoint
from passive_haptics.graph.node import NodeConfig
from passive_haptics.nodes.brake import Brake


def brake(tmp_path, clock="realtime", **params):
    node = Brake(NodeConfig(name="brake", module="brake", run_dir=str(tmp_path), pub_endpoint=ipc_endpoint(str(tmp_path), "b"),
                            clock=clock, rate_hz=1000.0, params={"command_timeout_s": 10.0, "state_timeout_s": 10.0, **params}))
    node.setup()
    node.sent = []
    node.publish = lambda port, msg, source_stamp_ns=None: node.sent.append((port, msg)) or msg
    return node


def close(node):
    node.close()


def state(node, stamp_ns=None, qdot=(0.0, 0.0)):
    """A valid state; its stamp (the source stamp of a command computed from it)."""
    stamp_ns = stamp_ns or time.monotonic_ns()
    node.on_joint_state({"stamp_ns": stamp_ns, "q_rad": [0.0, 0.0], "qdot_rad_s": list(qdot),
                         "tau_h_N_m": [0.0, 0.0], "valid": [True, True]})
    return stamp_ns


def drives(node):
    return [m["current_A"] for p, m in node.sent if p == "brake_drive"]


@pytest.mark.parametrize("clock", ["realtime", "lockstep"])
def test_a_command_stamped_2_63_minus_1_never_drives_and_is_counted(tmp_path, clock):
    node = brake(tmp_path, clock)
    try:
        for _ in range(5):
            state(node)
            node.on_brake_command({"source_stamp_ns": 2**63 - 1, "torque_N_m": [0.5, -0.5]})
        assert all(c == [0.0, 0.0] for c in drives(node)) and node.counters["future_stamps"] == 5
        assert node.watchdog.reason == "future_stamp" and node.watchdog.released
        node.on_brake_command({"source_stamp_ns": state(node), "torque_N_m": [0.5, -0.5]})
        assert drives(node)[-1][0] > 0  # a command from a true sample applies again
    finally:
        close(node)


@pytest.mark.parametrize("clock", ["realtime", "lockstep"])
def test_sim_current_nothing_commanded_releases_reports_and_stops(tmp_path, clock):
    node = brake(tmp_path, clock)
    try:
        assert "brake_measured" in node.subscribes
        state(node)
        node.on_brake_measured({"current_A": [0.02, 0.0], "fault": [0, 0]})  # within the tolerance of 0 A
        assert not node.stop_requested and node.exit_code == 0
        node.on_brake_measured({"current_A": [1.6, 0.0], "fault": [0, 0]})  # 0 A commanded, 1.6 A measured
        assert node.stop_requested and node.exit_code == 1 and node.counters["brake_current_excess"] == 1
        assert node.watchdog.released and node.watchdog.reason == "brake_fault"
        events = [m for p, m in node.sent if p == "brake_events"]
        assert events[0]["name"] == "brake_fault" and events[0]["values"]["measured_current_A"] == 1.6
        assert [m for p, m in node.sent if p == "brake_status"][-1]["watchdog"] == "brake_fault"
        node.on_brake_command({"source_stamp_ns": state(node), "torque_N_m": [0.5, -0.5]})
        assert drives(node)[-1] == [0.0, 0.0]  # latched: no command applies after a brake fault
    finally:
        close(node)


def test_stop_on_fault_false_holds_released_and_runs_on(tmp_path):
    node = brake(tmp_path, stop_on_fault=False)
    try:
        state(node)
        node.on_brake_measured({"current_A": [0.0, 0.0], "fault": [0, 0x40]})  # DRIVER_FAULT
        assert not node.stop_requested and node.exit_code == 0 and node.counters["brake_driver_fault"] == 1
        node.on_brake_measured({"current_A": [0.0, 0.0], "fault": [0, 0x40]})  # the driver reports on at 100 Hz
        assert node.counters["brake_driver_fault"] == 2 and len([p for p, _ in node.sent if p == "brake_events"]) == 1
        node.on_brake_command({"source_stamp_ns": state(node), "torque_N_m": [0.5, -0.5]})
        assert drives(node)[-1] == [0.0, 0.0] and node.watchdog.reason == "brake_fault"
    finally:
        close(node)


def test_a_commanded_current_is_followed_without_a_fault(tmp_path):
    node = brake(tmp_path)
    try:
        node.on_brake_command({"source_stamp_ns": state(node), "torque_N_m": [0.5, -0.5]})
        commanded = drives(node)[-1]
        node.on_brake_measured({"current_A": commanded, "fault": [0, 0]})
        node.on_brake_measured({"current_A": [c * 0.5 for c in commanded], "fault": [0, 0]})  # still rising: no excess
        assert not node.stop_requested and not any(k.startswith("brake_") for k in node.counters)
    finally:
        close(node)


def test_can_output_takes_the_bus_not_the_topic():
    from passive_haptics.nodes.brake import Brake as B

    _, subs = B.ports_for(B.params_of({"output": "can"}))
    assert "brake_measured" not in subs


def moving(node, qdot):
    return state(node, qdot=qdot)


def test_held_torques_pushing_along_the_motion_are_an_active_power_alarm(tmp_path):
    node = brake(tmp_path)
    try:
        node.on_brake_command({"source_stamp_ns": moving(node, [-1.0, 1.0]), "torque_N_m": [0.5, -0.5]})  # dissipating
        assert drives(node)[-1][0] > 0
        moving(node, [-1.0, 1.0])
        moving(node, [1.0, -1.0])  # reversed, and no command came: the held torques now push
        moving(node, [1.0, -1.0])
        assert not node.counters.get("active_power_alarms")
        moving(node, [1.0, -1.0])  # the third state in a row
        assert node.counters["active_power_alarms"] == 1 and node.watchdog.reason == "active_power"
        assert drives(node)[-1] == [0.0, 0.0]
        event = [m for p, m in node.sent if p == "brake_events"][-1]
        assert event["name"] == "active_power" and event["values"]["power_W"] == pytest.approx(1.0)
        moving(node, [1.0, -1.0])
        assert node.counters["active_power_alarms"] == 1  # released: no power, no second alarm
    finally:
        close(node)


def test_passivity_monitor_cost_per_state_is_small(tmp_path):
    """The hot-path cost, printed for docs/safety-supervision.md (no timed assert)."""
    import timeit

    from passive_haptics.device.brakes import PassivityMonitor

    m = PassivityMonitor(0.17, 0.02)
    m.applied([0.5, -0.5])
    n = 20000
    per_call_us = timeit.timeit(lambda: m.state([-0.3, 0.2]), number=n) / n * 1e6
    print(f"PassivityMonitor.state: {per_call_us:.2f} µs per state")
    assert m.above == 0


def statuses(node):
    return [m for p, m in node.sent if p == "brake_status"]


@pytest.mark.parametrize("clock", ["realtime", "lockstep"])
def test_the_sign_limit_judges_a_command_by_its_own_state_not_the_newest(tmp_path, clock):
    node = brake(tmp_path, clock)
    try:
        source = state(node, qdot=(-1.0, 1.0))  # the command below dissipates against this motion
        state(node, qdot=(1.0, -1.0))  # a newer state, reversed, read before the command came
        node.on_brake_command({"source_stamp_ns": source, "torque_N_m": [0.5, -0.5]})
        assert drives(node)[-1][0] > 0 and drives(node)[-1][1] > 0 and not node.counters.get("sign_limited")
        newer = state(node, qdot=(1.0, -1.0))
        node.on_brake_command({"source_stamp_ns": newer, "torque_N_m": [0.5, -0.5]})  # along its own state's motion
        assert drives(node)[-1] == [0.0, 0.0] and node.counters["sign_limited"] == 2
    finally:
        close(node)


def test_a_command_whose_state_never_comes_is_released_after_the_wait(tmp_path):
    node = brake(tmp_path, state_wait_s=0.001)
    try:
        now = state(node, qdot=(-1.0, 1.0))
        node.on_brake_command({"source_stamp_ns": now + 1, "torque_N_m": [0.5, -0.5]})  # its state is not here
        assert drives(node)[-1] == [0.0, 0.0]
        assert node.counters["state_waits"] == 1 and node.counters["sign_state_missing"] == 1
        node.on_brake_command({"source_stamp_ns": now + 1, "torque_N_m": [0.0, 0.0]})  # nothing to judge: no wait
        assert node.counters["state_waits"] == 1
    finally:
        close(node)


def test_on_the_lockstep_clock_a_command_waits_for_its_state_until_a_stop_request(tmp_path):
    """No device time passes while the device waits: the state a command was computed from is waited for however
    late (a 2 ms wait cut short by load released the command, and the run differed); only a stop request ends it."""
    import threading

    node = brake(tmp_path, "lockstep", state_wait_s=0.002)
    stop_at = []

    def stop_later():
        time.sleep(0.05)  # the stimulus only: a wait ended by the 2 ms bound returns before this
        stop_at.append(time.monotonic())
        node.request_stop()

    try:
        now = state(node, qdot=(-1.0, 1.0))
        stopper = threading.Thread(target=stop_later)
        stopper.start()
        node.on_brake_command({"source_stamp_ns": now + 1, "torque_N_m": [0.5, -0.5]})  # its state is not here
        returned_at = time.monotonic()
        stopper.join()
        assert stop_at and returned_at >= stop_at[0], "the wait ended before the stop request"
        assert drives(node)[-1] == [0.0, 0.0] and node.counters["sign_state_missing"] == 1
    finally:
        close(node)


def test_brake_status_rides_on_the_commands_on_the_lockstep_clock(tmp_path):
    node = brake(tmp_path, "lockstep")  # 1 kHz, 50 Hz status: every 20th command
    try:
        node.status_timer.start(time.monotonic_ns() - 10**9)  # overdue, until a command puts it off
        for _ in range(60):
            node.on_brake_command({"source_stamp_ns": state(node), "torque_N_m": [0.5, -0.5]})
        assert len(statuses(node)) == 3 and statuses(node)[-1]["watchdog"] == "ok"
        assert node.status_timer.next_ns > time.monotonic_ns()  # put off by each command: no wake-up of its own
    finally:
        close(node)


def test_the_watchdogs_periodic_look_releases_a_command_gone_stale(tmp_path):
    """Realtime: commands and states stop coming (the planner and sensing died: no handler runs). The node's
    periodic look (check_watchdog, its timer at half the timeout) releases every brake with reason
    command_timeout and says so on brake_status; the brakes stay at zero."""
    node = brake(tmp_path, command_timeout_s=0.02)
    try:
        node.on_brake_command({"source_stamp_ns": state(node), "torque_N_m": [0.5, -0.5]})
        assert drives(node)[-1][0] > 0 and not node.watchdog.released
        deadline = time.monotonic() + 30
        while not node.watchdog.released:  # the command ages on the wall clock; only the look can see it
            assert time.monotonic() < deadline, "the watchdog never released a command 30 s old"
            node.check_watchdog()
        assert node.watchdog.reason == "command_timeout" and drives(node)[-1] == [0.0, 0.0]
        status = [m for p, m in node.sent if p == "brake_status"][-1]
        assert status["released"] and status["watchdog"] == "command_timeout"
        node.check_watchdog()  # released: the look does not engage anything again
        assert drives(node)[-1] == [0.0, 0.0]
    finally:
        close(node)
