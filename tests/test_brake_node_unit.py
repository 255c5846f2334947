"""The brake node's step, one behaviour at a time, on the in-process executor (tests/nodeharness.py: messages
encoded and checked as in a graph, simulated time, timers on their deadlines), and with output = can on
python-can's ``virtual`` bus (the driver boards' side a second bus on the same channel). What each test pins
is what the node says (brake_drive, brake_status, brake_events, counters, node_status.info), not its
attributes."""

import itertools
import select
import time

import can
import pytest
from nodeharness import NodeHarness

from passive_haptics.can import BoardState, DeviceCodec, drain
from passive_haptics.graph.node import NodeConfig, ParameterError
from passive_haptics.graph.bus import ipc_endpoint
from passive_haptics.nodes.brake import NO_BUS_RELEASE, Brake

DISSIPATING = (-1.0, 1.0)  # the velocity against which torques (0.5, -0.5) dissipate
REVERSED = (1.0, -1.0)  # ... and along which they push
TORQUE = (0.5, -0.5)


def harness(clock="realtime", **params):
    """The node set up and started (its timers run as time advances)."""
    h = NodeHarness(Brake, {"command_timeout_s": 10.0, "state_timeout_s": 10.0, **params}, name="brake", clock=clock)
    h.node.start_running()
    return h


def state(h, qdot=(0.0, 0.0), valid=(True, True)):
    """A state of the device, read at once (the node's ports that wake nothing are read when it wakes or asks:
    ``read_quiet``); its stamp (the source stamp of a command computed from it)."""
    n = len(qdot)
    stamp = h.publish("joint_state", {"q_rad": [0.0] * n, "qdot_rad_s": list(qdot), "tau_h_N_m": [0.0] * n,
                                      "valid": list(valid)})["stamp_ns"]
    h.node.read_quiet()
    return stamp


def command(h, torque=TORQUE, source=None):
    h.publish("brake_command", {"torque_N_m": list(torque), "mode": [0] * len(torque), "displayable": True},
              source_stamp_ns=state(h, DISSIPATING) if source is None else source)


def measured(h, current_A, fault=(0, 0)):
    h.publish("brake_measured", {"current_A": list(current_A), "fault": list(fault)})
    h.node.read_quiet()


def drives(h):
    return [d["current_A"] for d in h.published("brake_drive")]


def status(h):
    return h.published("brake_status")[-1]


def events(h):
    return h.published("brake_events")


# -- commands -------------------------------------------------------------------------------------------------
def test_a_command_for_another_number_of_brakes_is_ignored_and_said():
    with harness(command_timeout_s=0.02) as h:
        command(h)
        engaged = drives(h)
        h.advance(0.015)
        command(h, torque=(0.5, 0.5, 0.5))
        assert drives(h) == engaged and h.node.counters["wrong_length_commands"] == 1
        assert h.node.info == "brake_command for 3 brakes, this node drives 2: ignored"
        h.advance(0.01)  # 25 ms after the last command of this node's: the ignored one restarted no timeout
        assert drives(h)[-1] == [0.0, 0.0] and status(h)["watchdog"] == "command_timeout"


def test_a_state_of_another_device_is_no_device_time_and_no_velocity():
    """Lockstep: device time is the states of this device; 20 of a 3-joint device move it on by nothing."""
    with harness("lockstep", command_timeout_s=0.01) as h:
        command(h)
        for _ in range(20):
            state(h, (0.0, 0.0, 0.0), (True, True, True))
        assert drives(h)[-1][0] > 0 and h.node.clock.samples == 1
        for _ in range(11):
            state(h)
        assert drives(h)[-1] == [0.0, 0.0] and h.node.counters["watchdog_command_timeout"] == 1


def test_a_partly_invalid_state_gives_the_sign_limit_no_velocity():
    with harness() as h:
        source = state(h, DISSIPATING, (True, False))
        command(h, source=source)
        assert drives(h)[-1] == [0.0, 0.0] and h.node.counters["sign_state_missing"] == 1
        assert "state_waits" not in h.node.counters  # it came: nothing to wait for


def test_a_partly_invalid_state_is_no_fresh_state():
    """Realtime: only invalid states for longer than state_timeout_s: the watchdog's look releases (stale_state)."""
    with harness(state_timeout_s=0.02, watchdog_period_s=0.002) as h:
        command(h)
        for _ in range(15):  # valid states keep it fresh
            h.advance(0.002)
            state(h, DISSIPATING)
        assert drives(h)[-1][0] > 0 and "watchdog_stale_state" not in h.node.counters
        for _ in range(15):
            h.advance(0.002)
            state(h, DISSIPATING, (False, True))
        assert drives(h)[-1] == [0.0, 0.0] and status(h)["watchdog"] == "stale_state"
        assert h.node.counters["watchdog_stale_state"] == 1


def test_a_partly_invalid_state_is_no_input_of_the_passivity_monitor():
    with harness(active_power_ticks=3) as h:
        command(h)
        for _ in range(5):
            state(h, REVERSED, (True, False))
        assert "active_power_alarms" not in h.node.counters and drives(h)[-1][0] > 0


def test_a_command_with_one_brake_at_zero_is_still_judged_by_its_states_velocity():
    with harness() as h:
        command(h, torque=(0.5, 0.0), source=state(h, (1.0, 0.0)))  # brake 0 would push along the motion
        assert drives(h)[-1] == [0.0, 0.0] and h.node.counters["sign_limited"] == 1


def test_a_zero_command_needs_no_state_and_engages():
    with harness() as h:
        stamp = state(h)
        command(h, torque=(0.0, 0.0), source=stamp + 100)  # its state has not come: nothing to judge, no wait
        assert drives(h)[-1] == [0.0, 0.0] and status(h)["watchdog"] == "ok"
        assert not any(k in h.node.counters for k in ("state_waits", "sign_state_missing", "sign_limited"))
        h.advance(0.03)
        assert status(h)["watchdog"] == "ok" and not status(h)["released"]


def test_torques_beyond_the_limit_are_clipped_counted_and_held_clipped():
    """The passivity monitor judges the torques the brakes hold (2 N·m each), not the 5 N·m asked."""
    with harness(max_torque_N_m=[2.0], max_current_A=[3.0]) as h:
        command(h, torque=(5.0, -5.0))
        assert drives(h)[-1] == [2.0, 2.0] and h.node.counters["torque_limited"] == 2
        for _ in range(3):
            state(h, REVERSED)
        assert events(h)[-1]["values"]["power_W"] == pytest.approx(4.0)


def test_the_enables_follow_the_currents():
    with harness() as h:
        command(h, torque=(0.5, 0.0))
        assert h.published("brake_drive")[-1]["enable"] == [True, False]


def test_the_drive_answers_the_commands_state_and_a_release_the_state_that_tripped_it():
    with harness("lockstep", command_timeout_s=0.002) as h:
        source = state(h, DISSIPATING)
        command(h, source=source)
        assert h.published("brake_drive")[-1]["source_stamp_ns"] == source
        state(h)
        state(h)
        tripping = state(h)
        last = h.published("brake_drive")[-1]
        assert last["current_A"] == [0.0, 0.0] and last["source_stamp_ns"] == tripping
        assert status(h)["watchdog"] == "command_timeout" and status(h)["source_stamp_ns"] != tripping


def test_a_refused_command_releases_with_its_reason_once_and_every_time():
    with harness(state_timeout_s=0.5) as h:
        old = state(h, DISSIPATING)
        h.advance(1.0)
        state(h, DISSIPATING)
        for _ in range(3):
            command(h, source=old)  # computed from a state 1 s old
        assert drives(h)[-3:] == [[0.0, 0.0]] * 3 and h.published("brake_drive")[-1]["source_stamp_ns"] == old
        assert h.node.counters["watchdog_stale_state"] == 1 and "future_stamps" not in h.node.counters
        assert h.node.info == "watchdog: stale state, brakes released"
        command(h)
        assert drives(h)[-1][0] > 0


# -- the wait for a command's state ---------------------------------------------------------------------------
def command_before_its_state(h, qdot):
    """A command is handled while its state, sent first, is still on its way (it comes after the node read its
    states for this wake-up, as on sockets): the command's wake-up alone, the state queued behind it."""
    source = h.time.now_ns + 1_000
    h.queue("brake_command", {"torque_N_m": list(TORQUE), "mode": [0, 0], "displayable": True}, source_stamp_ns=source)
    h.time.advance(source)
    h.queue("joint_state", {"q_rad": [0.0, 0.0], "qdot_rad_s": list(qdot), "tau_h_N_m": [0.0, 0.0], "valid": [True, True]})
    h.node.dispatch(h.node.subscriber.recv_pending())


def test_a_command_whose_state_comes_during_the_wait_is_judged_by_it():
    with harness(state_wait_s=0.002) as h:
        state(h)
        command_before_its_state(h, DISSIPATING)
        assert drives(h)[-1][0] > 0 and h.node.counters["state_waits"] == 1
        assert "sign_state_missing" not in h.node.counters


def test_no_wait_with_state_wait_s_zero():
    with harness(state_wait_s=0.0) as h:
        state(h)
        command_before_its_state(h, DISSIPATING)
        assert drives(h)[-1] == [0.0, 0.0] and h.node.counters["sign_state_missing"] == 1


def test_a_command_whose_state_never_comes_is_released_in_process():
    """In one process nothing comes while the node waits: the wait ends at once and the command is released
    (before, read_quiet asked the in-process inbox for a socket it has not, and the handler failed, leaving
    the previous current on)."""
    with harness() as h:
        command(h)
        command(h, source=h.time.now_ns + 100)
        assert drives(h)[-1] == [0.0, 0.0] and h.node.counters["sign_state_missing"] == 1
        assert h.node.counters["state_waits"] == 1 and h.node.counters["handler_errors"] == 0


def test_the_newest_valid_state_judges_when_the_source_is_invalid():
    with harness() as h:
        source = state(h, DISSIPATING, (False, False))
        state(h, REVERSED)  # newer and valid: the motion as it is now
        command(h, source=source)
        assert drives(h)[-1] == [0.0, 0.0] and h.node.counters["sign_limited"] == 2
        assert "state_waits" not in h.node.counters


# -- the watchdog's look and the status ---------------------------------------------------------------------
def test_the_look_releases_within_one_watchdog_period_after_the_timeout():
    with harness(command_timeout_s=0.02, watchdog_period_s=0.005) as h:
        command(h)
        t0 = h.time.now_ns
        assert h.node.watchdog_look.next_ns >= t0 + 5_000_000  # put off by the command: no look of its own
        h.advance(0.02)
        assert drives(h)[-1][0] > 0
        h.advance(0.0051)
        release = h.published("brake_drive")[-1]
        assert release["current_A"] == [0.0, 0.0] and 0.02e9 < release["stamp_ns"] - t0 < 0.0251e9
        assert status(h)["watchdog"] == "command_timeout" and status(h)["released"]
        assert h.node.info == "watchdog: command timeout, brakes released"
        n = len(drives(h))
        h.advance(0.05)
        assert len(drives(h)) == n  # no boards to hear it again: one zero


def test_brake_status_comes_at_its_rate_while_commands_stop_with_the_commands_age():
    with harness(status_rate_hz=100.0) as h:
        command(h)
        t0, n = h.time.now_ns, len(h.published("brake_status"))
        h.advance(0.1)
        statuses = h.published("brake_status")
        assert len(statuses) - n == 10  # the timer's, put off by the command
        last = statuses[-1]
        assert last["current_A"] == drives(h)[-1] and last["fault"] == [0, 0]
        assert last["command_age_s"] == pytest.approx((last["stamp_ns"] - t0) / 1e9, abs=1e-6)
        assert last["watchdog"] == "ok" and not last["released"]


def test_brake_status_before_any_command():
    with harness(status_rate_hz=50.0) as h:
        h.advance(0.0201)
        s = status(h)
        assert s["current_A"] == [0.0, 0.0] and s["fault"] == [0, 0] and s["released"]
        assert s["watchdog"] == "command_timeout" and s["command_age_s"] == 1e9


def test_nothing_held_before_the_first_command_is_no_active_power():
    with harness() as h:
        for _ in range(5):
            state(h, (1.0, 1.0))
        assert "active_power_alarms" not in h.node.counters and h.node.counters["handler_errors"] == 0


# -- what the drivers report -----------------------------------------------------------------------------
def test_the_sim_status_gives_the_commanded_current_and_the_drivers_fault_bits():
    with harness() as h:
        command(h)
        commanded = drives(h)[-1]
        measured(h, [c - 0.05 for c in commanded], (0, 0x04))  # the driver's own command timeout: counted only
        h.advance(0.03)
        assert status(h)["current_A"] == commanded and status(h)["fault"] == [0, 4]
        assert not h.node.stop_requested


def test_a_measurement_of_another_length_is_counted():
    with harness() as h:
        measured(h, [1.6, 0.0, 0.0], (0, 0, 0))
        assert h.node.counters["wrong_length_measurements"] == 1 and not h.node.stop_requested


def test_the_tolerance_decides_an_excess():
    with harness(current_tolerance_A=0.1, current_settle_s=0.2) as h:
        measured(h, [0.09, 0.0])
        assert not h.node.stop_requested
        measured(h, [0.15, 0.0])
        assert h.node.counters["brake_current_excess"] == 1 and h.node.stop_requested


def test_a_current_may_follow_a_command_for_the_settle_window_only():
    """Lockstep (device time = states): 1 A commanded, then 0 A; 0.9 A measured is the coil still falling
    within current_settle_s, an excess after it."""
    with harness("lockstep", current_settle_s=0.05, command_timeout_s=1.0, max_torque_N_m=[2.0]) as h:
        command(h, torque=(1.0, -1.0))
        command(h, torque=(0.0, 0.0))
        measured(h, [0.9, 0.0])
        assert not h.node.stop_requested
        for _ in range(51):
            state(h)
        measured(h, [0.9, 0.0])
        assert h.node.counters["brake_current_excess"] == 1


def test_a_deficit_is_an_event_and_a_warning_and_the_brakes_stay_on():
    with harness("lockstep", current_settle_s=0.01, command_timeout_s=1.0) as h:
        command(h, torque=(1.0, -1.0))
        for _ in range(12):
            state(h)
        measured(h, [1.0, 0.0])  # brake 1 has no current
        (event,) = events(h)
        assert event["name"] == "brake_current_deficit" and event["detail"] == "brake 1: current deficit"
        assert event["values"] == {"brake": 1.0, "measured_current_A": 0.0, "commanded_low_A": 1.0,
                                   "commanded_high_A": 1.0, "fault_bits": 0.0}
        assert h.node.info == "brake 1: 0.000 A measured, commanded ≥ 1.000 A"
        assert h.node.counters["brake_current_deficit"] == 1 and not h.node.stop_requested
        assert "watchdog_brake_fault" not in h.node.counters
        command(h, torque=(1.0, -1.0))
        assert drives(h)[-1] == [1.0, 1.0]


@pytest.mark.parametrize("stop_on_fault", [True, False])
def test_a_driver_fault_releases_latches_says_so_once_and_stops_the_run_if_asked(stop_on_fault):
    with harness(stop_on_fault=stop_on_fault) as h:
        command(h)
        commanded = drives(h)[-1][0]
        n_status = len(h.published("brake_status"))
        measured(h, [commanded, 0.3], (0, 0x40))
        (event,) = events(h)
        assert event["name"] == "brake_fault" and event["detail"] == "brake 1: driver fault"
        assert event["values"] == {"brake": 1.0, "measured_current_A": 0.3, "commanded_low_A": 0.0,
                                   "commanded_high_A": commanded, "fault_bits": 64.0}
        release = h.published("brake_drive")[-1]
        assert release["current_A"] == [0.0, 0.0] and release["source_stamp_ns"] == release["stamp_ns"]
        assert len(h.published("brake_status")) == n_status + 1
        assert status(h)["watchdog"] == "brake_fault" and status(h)["released"]
        end = ", stopping the run" if stop_on_fault else " to the end of the run"
        assert h.node.info == (f"brake 1: driver fault (0.300 A measured, ≤ {commanded:.3f} A commanded, fault bits "
                               f"0x40): brakes released{end}")
        assert h.node.counters["watchdog_brake_fault"] == 1 and h.node.counters["brake_driver_fault"] == 1
        assert h.node.stop_requested == stop_on_fault and h.node.exit_code == (1 if stop_on_fault else 0)
        n_drives = len(drives(h))
        measured(h, [0.0, 0.3], (0, 0x40))  # it reports on at 100 Hz: counted, nothing said again
        assert h.node.counters["brake_driver_fault"] == 2 and len(events(h)) == 1 and len(drives(h)) == n_drives
        assert h.node.counters["watchdog_brake_fault"] == 1
        command(h)
        assert drives(h)[-1] == [0.0, 0.0] and status(h)["watchdog"] == "brake_fault"


def test_a_current_excess_while_released_latches_the_release():
    with harness() as h:
        measured(h, [0.0, 1.0])
        (event,) = events(h)
        assert event["detail"] == "brake 1: current excess" and event["values"]["commanded_high_A"] == 0.0
        assert h.node.counters["watchdog_brake_fault"] == 1 and h.node.info.startswith("brake 1: current excess (1.000 A")


def test_the_active_power_alarm_is_an_event_a_release_and_a_status():
    with harness(velocity_noise_rad_s=0.5, stick_velocity_rad_s=0.02) as h:
        command(h)
        for _ in range(3):
            state(h, (0.4, -0.4))  # 0.4 W, within the noise allowance 1 N·m × 0.5 rad/s
        assert "active_power_alarms" not in h.node.counters
        state(h, (0.6, -0.6))
        state(h, (0.6, -0.6))
        tripping = state(h, (0.6, -0.6))
        (event,) = events(h)
        assert event["name"] == "active_power" and event["detail"] == "brake power above the sensors' noise"
        assert event["values"] == {"power_W": pytest.approx(0.6), "allowed_W": pytest.approx(0.5)}
        last = h.published("brake_drive")[-1]
        assert last["current_A"] == [0.0, 0.0] and last["source_stamp_ns"] == tripping
        assert status(h)["watchdog"] == "active_power" and status(h)["source_stamp_ns"] == status(h)["stamp_ns"]
        assert h.node.counters["active_power_alarms"] == 1 and h.node.counters["watchdog_active_power"] == 1
        assert h.node.info == "watchdog: active power, brakes released"


def test_active_power_ticks_is_the_alarms_count_of_states():
    with harness(active_power_ticks=2) as h:
        command(h)
        state(h, REVERSED)
        assert "active_power_alarms" not in h.node.counters
        state(h, REVERSED)
        assert h.node.counters["active_power_alarms"] == 1


# -- parameters -------------------------------------------------------------------------------------------------
def test_one_calibration_value_serves_every_brake_and_a_wrong_count_is_refused():
    with harness(gain_N_m_A=[0.5], offset_A=[0.1]) as h:
        command(h)
        assert drives(h)[-1] == pytest.approx([1.1, 1.1])
    with pytest.raises(ParameterError, match="gain_N_m_A"):
        Brake.check_params(Brake.params_of({"gain_N_m_A": [1.0, 1.0, 1.0]}))


def test_the_stick_band_is_the_nodes_parameter():
    """Inside δ = stick_velocity_rad_s a torque may hold along the (noise) velocity: 0.3 rad/s is in a 0.5 rad/s band."""
    with harness(stick_velocity_rad_s=0.5) as h:
        command(h, source=state(h, (0.3, -0.3)))
        assert drives(h)[-1] == [0.5, 0.5] and "sign_limited" not in h.node.counters


def test_the_drive_limit_is_the_calibrations_saturation_per_brake():
    p = Brake.params_of({"max_current_A": [1.5]})
    assert p.device_facts() == {"drive_max_current_A": ((1.5, 1.5), "max_current_A")}


def test_the_back_end_decides_the_ports_the_process_and_the_clock():
    from passive_haptics.errors import KeyedError
    from passive_haptics.graph.clock import LockstepClock, RealtimeClock

    sim, on_can = Brake.params_of({}), Brake.params_of({"output": "can", "can_interface": "socketcan", "can_channel": "can0"})
    assert "brake_measured" in Brake.ports_for(sim)[1] and "brake_measured" not in Brake.ports_for(on_can)[1]
    assert Brake.ports_for(on_can)[0].keys() == {"brake_drive", "brake_status", "brake_events"}
    assert Brake.runs_in_process(sim) and not Brake.runs_in_process(on_can)
    Brake.check_clock(sim, LockstepClock())
    Brake.check_clock(on_can, RealtimeClock())
    with pytest.raises(KeyedError):
        Brake.check_clock(on_can, LockstepClock())


# -- output can, on python-can's virtual bus --------------------------------------------------------------------
_channels = itertools.count()


class Wall:
    """The node's wall clock, moved by the test (``Clock.now_ns`` is injectable): the driver timeouts without
    waiting for them."""

    def __init__(self):
        self.ns = time.monotonic_ns()

    def __call__(self) -> int:
        return self.ns

    def advance(self, seconds: float) -> None:
        self.ns += int(seconds * 1e9)


@pytest.fixture
def on_can(tmp_path, request):
    """(node, boards' bus, codec, published): a brake node with output = can, realtime on a clock of the test's
    (``node.wall``), and the boards' end."""
    channel = f"phd-test-brake-node-{next(_channels)}"
    node = Brake(NodeConfig(name="brake", module="brake", run_dir=str(tmp_path), pub_endpoint=ipc_endpoint(str(tmp_path), "b"),
                            params={"output": "can", "can_interface": "virtual", "can_channel": channel,
                                    "command_timeout_s": 10.0, "state_timeout_s": 10.0, **getattr(request, "param", {})}))
    node.wall = node.clock.now_ns = Wall()
    boards = can.Bus(interface="virtual", channel=channel)
    node.setup()
    published = []
    node.publish = lambda port, msg, source_stamp_ns=None: published.append((port, msg)) or msg
    yield node, boards, DeviceCodec(joints=2), published
    boards.shutdown()
    node.teardown()
    node.close()


def frames(boards, codec, kind):
    return [d for d in (codec.decode(m) for m in drain(boards)) if d is not None and d.kind == kind]


def can_state(node, qdot=DISSIPATING):
    t = node.clock.now_ns()
    node.on_joint_state({"stamp_ns": t, "q_rad": [0.0, 0.0], "qdot_rad_s": list(qdot), "tau_h_N_m": [0.0, 0.0],
                         "valid": [True, True]})
    return t


def report(node, boards, codec, current_A, fault=(0, 0), counter=0, brakes=(0, 1)):
    """The status frames of ``brakes``, read by the node (the virtual bus's reader thread hands them over:
    bounded)."""
    for b in brakes:
        boards.send(codec.brake_status_frame(b, current_A[b], fault[b], counter))
    want = [pytest.approx(current_A[b], abs=2e-3) for b in brakes]
    end = time.monotonic() + 30
    while not ([node.measured[b] for b in brakes] == want and [node.fault[b] for b in brakes] == [fault[b] for b in brakes]):
        assert time.monotonic() < end, f"the status frames never came: {node.measured}"
        select.select([node.driver.rx], [], [], 0.02)
        node.read_reports()


def test_can_status_gives_the_measured_currents_and_fault_bits(on_can):
    node, boards, codec, published = on_can
    node.on_brake_command({"source_stamp_ns": can_state(node), "torque_N_m": list(TORQUE)})
    report(node, boards, codec, (0.45, 0.5), (0x04, 0))
    node.publish_brake_status()
    s = [m for p, m in published if p == "brake_status"][-1]
    assert s["current_A"] == [pytest.approx(0.45, abs=2e-3), pytest.approx(0.5, abs=2e-3)] and s["fault"] == [4, 0]


def test_can_status_before_any_report_is_no_current_and_no_fault(on_can):
    node, boards, codec, published = on_can
    node.publish_brake_status()
    s = [m for p, m in published if p == "brake_status"][-1]
    assert s["current_A"] == [0.0, 0.0] and s["fault"] == [0, 0] and s["watchdog"] == "command_timeout"


def test_can_the_loop_reads_reports_and_beats_through_what_the_node_registered(on_can):
    """The executor calls the reader registered for the bus and the heartbeat timer; nothing else reads them."""
    from passive_haptics.can.brake_driver import HEARTBEAT_PERIOD_S

    node, boards, codec, _ = on_can
    (read,) = [cb for source, cb in node.readers if source is node.driver.rx]
    boards.send(codec.brake_status_frame(1, 0.05, 0, 0))  # within the tolerance of the 0 A commanded
    end = time.monotonic() + 30
    while node.measured[1] != pytest.approx(0.05, abs=2e-3):
        assert time.monotonic() < end, "the registered reader never read the status frame"
        select.select([node.driver.rx], [], [], 0.02)
        read()
    (beat,) = [t for t in node.timers if t.period_ns == int(HEARTBEAT_PERIOD_S * 1e9)]
    beat.callback()
    node.on_brake_command({"source_stamp_ns": can_state(node), "torque_N_m": list(TORQUE)})
    beat.callback()
    beats = frames(boards, codec, "heartbeat")
    assert [int(d.values["state"]) for d in beats] == [BoardState.FAULT, BoardState.OPERATIONAL]


def test_can_the_look_keeps_its_period_while_commands_come(on_can):
    """Driver boards to watch: a command does not put the look off (it must see a board go quiet)."""
    node, boards, codec, _ = on_can
    node.watchdog_look.start(node.wall())
    due = node.watchdog_look.next_ns
    node.wall.advance(0.001)
    node.on_brake_command({"source_stamp_ns": can_state(node), "torque_N_m": list(TORQUE)})
    assert node.watchdog_look.next_ns == due


def test_can_a_released_look_repeats_zero_to_the_boards_once_commanded(on_can):
    node, boards, codec, _ = on_can
    node.check_watchdog()  # nothing commanded yet: the boards hear nothing
    assert frames(boards, codec, "brake_command") == []
    node.on_brake_command({"source_stamp_ns": can_state(node) + 10**9, "torque_N_m": list(TORQUE)})  # refused
    frames(boards, codec, "brake_command")
    node.check_watchdog()
    node.check_watchdog()
    assert [(d.index, d.values["current"]) for d in frames(boards, codec, "brake_command")] == [(0, 0.0), (1, 0.0)] * 2


def test_can_heartbeat_says_fault_while_released_and_operational_while_engaged(on_can):
    node, boards, codec, _ = on_can
    assert node.heartbeat_state() == BoardState.FAULT
    report(node, boards, codec, (0.0, 0.0))
    node.on_brake_command({"source_stamp_ns": can_state(node), "torque_N_m": list(TORQUE)})
    assert node.heartbeat_state() == BoardState.OPERATIONAL


def test_can_a_driver_never_reporting_is_lost_and_named(on_can, capfd):
    """Driver status timeout 50 ms: 10 of them after the first command for a board that never reported."""
    node, boards, codec, published = on_can
    node.on_brake_command({"source_stamp_ns": can_state(node), "torque_N_m": list(TORQUE)})
    node.check_watchdog()  # the first look after the first command: the grace starts
    node.wall.advance(0.5)
    node.check_watchdog()
    assert "driver_status_timeouts" not in node.counters and not node.watchdog.released
    lines(capfd)
    node.wall.advance(0.0011)
    node.check_watchdog()
    assert lines(capfd) == ["[brake] brake driver status frames stopped: brake 0, brake 1",
                            "[brake] watchdog: driver lost, brakes released"]
    assert [m for p, m in published if p == "brake_status"][-1]["watchdog"] == "driver_lost"
    assert node.counters["watchdog_driver_lost"] == 1 and node.counters["driver_status_timeouts"] == 1


def test_can_a_second_driver_loss_within_a_second_is_counted_not_said_again(on_can, capfd):
    node, boards, codec, published = on_can
    report(node, boards, codec, (0.05, 0.05))  # (each report's currents new: the node has read it)
    node.on_brake_command({"source_stamp_ns": can_state(node), "torque_N_m": list(TORQUE)})
    node.wall.advance(0.06)  # both silent for 60 ms
    node.check_watchdog()
    assert node.counters["driver_status_timeouts"] == 1
    report(node, boards, codec, (0.08, 0.08), counter=1)  # both back
    node.check_watchdog()
    node.on_brake_command({"source_stamp_ns": can_state(node), "torque_N_m": list(TORQUE)})
    assert not node.watchdog.released
    node.wall.advance(0.03)
    report(node, boards, codec, (0.08, 0.5), counter=2, brakes=(1,))  # brake 1 goes on reporting, brake 0 stops
    lines(capfd)
    node.wall.advance(0.03)
    node.check_watchdog()
    assert node.counters["driver_status_timeouts"] == 2 and node.watchdog.reason == "driver_lost"
    assert node.info == "watchdog: driver lost, brakes released"
    assert lines(capfd) == []  # within a second of the first loss: its line stands for this one


def test_can_a_send_that_fails_is_counted_said_and_recorded(on_can):
    node, boards, codec, published = on_can
    inner = node.driver.bus.bus

    class Full:
        def send(self, msg, timeout=None):
            raise can.CanOperationError("transmit buffer full")

    node.driver.bus.bus = Full()
    try:
        node.on_brake_command({"source_stamp_ns": can_state(node), "torque_N_m": list(TORQUE)})
    finally:
        node.driver.bus.bus = inner
    assert node.counters["can_send_errors"] == 1 and node.info == "CAN send failed: transmit buffer full"
    assert [m for p, m in published if p == "brake_drive"][-1]["current_A"][0] > 0  # the record of what was commanded


def test_can_a_lost_bus_stops_the_node_and_says_that_nothing_carries_the_release(on_can):
    node, boards, codec, _ = on_can
    inner = node.driver.bus.bus

    class Gone:
        def send(self, msg, timeout=None):
            raise BrokenPipeError("server gone")

    node.driver.bus.bus = Gone()
    try:
        node.on_brake_command({"source_stamp_ns": can_state(node), "torque_N_m": list(TORQUE)})
    finally:
        node.driver.bus.bus = inner
    assert node.counters["can_bus_lost"] == 1 and node.exit_code == 1 and node.stop_requested
    assert node.info.endswith("; " + NO_BUS_RELEASE)


def test_can_teardown_zeroes_the_drivers_and_closes_the_bus(on_can):
    node, boards, codec, _ = on_can
    node.on_brake_command({"source_stamp_ns": can_state(node), "torque_N_m": list(TORQUE)})
    frames(boards, codec, "brake_command")
    node.teardown()
    assert [d.values["current"] for d in frames(boards, codec, "brake_command")] == [0.0, 0.0]
    assert node.driver.bus._is_shutdown


def test_a_bus_that_does_not_open_names_the_node_and_teardown_has_nothing_to_zero(tmp_path):
    node = Brake(NodeConfig(name="brake_left", module="brake", run_dir=str(tmp_path), pub_endpoint=ipc_endpoint(str(tmp_path), "b"),
                            params={"output": "can", "can_interface": "remote", "can_channel": "ws://127.0.0.1:9/",
                                    "can_connect_timeout_s": 0.0}))
    try:
        with pytest.raises(RuntimeError, match=r"^brake_left: cannot open CAN bus interface=remote"):
            node.setup()
        node.teardown()
    finally:
        node.close()


# -- what goes to stderr: each warning's key limits it to one line a second, whatever its text ---------------------
def lines(capfd):
    return [ln for ln in capfd.readouterr().err.splitlines() if ln.startswith("[brake] ")]


def test_wrong_length_commands_are_one_line_a_second(capfd):
    with harness() as h:
        lines(capfd)
        command(h, torque=(0.5, 0.5, 0.5))
        command(h, torque=(0.5, 0.5, 0.5, 0.5))
        assert lines(capfd) == ["[brake] brake_command for 3 brakes, this node drives 2: ignored"]
        h.advance(1.0)
        command(h, torque=(0.5,))
        assert lines(capfd) == ["[brake] brake_command for 1 brakes, this node drives 2: ignored"]


def test_watchdog_releases_are_one_line_a_second_whatever_the_reason(capfd):
    with harness(state_timeout_s=0.5) as h:
        old = state(h, DISSIPATING)
        h.advance(1.0)
        lines(capfd)
        command(h, source=old)  # stale
        command(h, source=h.time.now_ns + 10**9)  # from the future
        assert lines(capfd) == ["[brake] watchdog: stale state, brakes released"]
        assert h.node.info == "watchdog: future stamp, brakes released"


def test_deficits_are_one_line_a_second_whatever_the_brake(capfd):
    with harness("lockstep", current_settle_s=0.01, command_timeout_s=1.0) as h:
        command(h, torque=(1.0, -1.0))
        for _ in range(12):
            state(h)
        lines(capfd)
        measured(h, [0.0, 0.0])  # both brakes short: two deficits
        assert h.node.counters["brake_current_deficit"] == 2
        assert lines(capfd) == ["[brake] brake 0: 0.000 A measured, commanded ≥ 1.000 A"]


def test_can_failed_sends_are_one_line_a_second_whatever_the_error(on_can, capfd):
    node, boards, codec, _ = on_can
    inner = node.driver.bus.bus
    errors = iter(["transmit buffer full", "bus off"])

    class Refusing:
        def send(self, msg, timeout=None):
            raise can.CanOperationError(next(errors))

    node.driver.bus.bus = Refusing()
    try:
        lines(capfd)
        node.drive([0.0, 0.0], None)
        node.drive([0.0, 0.0], None)
    finally:
        node.driver.bus.bus = inner
    assert lines(capfd) == ["[brake] CAN send failed: transmit buffer full"] and node.counters["can_send_errors"] == 2


def test_the_wait_for_a_commands_state_asks_for_state_wait_s_and_ends_at_its_deadline():
    """The wait is state_wait_s long: the node asks its inbox for the whole of it at first, and once the
    clock reaches the deadline it stops waiting (nothing came) and judges without the state."""
    with harness(state_wait_s=1.0) as h:
        state(h)
        start, asked = h.time.now_ns, []

        def read_quiet(timeout_s=0.0):
            asked.append(timeout_s)
            assert len(asked) == 1, f"asked again at the deadline: {asked}"
            h.time.advance(start + 1_000_000_000)  # the whole wait passes, nothing comes
            return True

        h.node.read_quiet = read_quiet
        assert h.node.velocity_for(start + 1_000) is None
        assert asked == [1.0] and h.node.counters["state_waits"] == 1
