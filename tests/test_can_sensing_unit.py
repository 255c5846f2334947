"""can_sensing and the brake node on python-can's in-process virtual bus: a state never pairs one joint's
sample with another's, whatever frames are lost, repeated or mis-counted (the rules themselves, without a
bus: test_can_cycle.py), and a driver board that stops reporting releases the brakes."""

import math
import select
import uuid

import can
import pytest

from passive_haptics.can import DeviceCodec
from passive_haptics.graph.bus import ipc_endpoint
from passive_haptics.graph.node import NodeConfig
from passive_haptics.nodes.can_sensing import CanSensing

CPR = 10000


@pytest.fixture
def sensing(tmp_path, request):
    channel = f"cs-{uuid.uuid4().hex}"
    params = {"can_interface": "virtual", "can_channel": channel, "record_file": "", "frame_timeout_s": 10.0,
              "device": {"counts_per_rev": CPR}, **getattr(request, "param", {})}  # (indirect parametrisation)
    node = CanSensing(NodeConfig(name="can_sensing", module="can_sensing", run_dir=str(tmp_path),
                                 pub_endpoint=ipc_endpoint(str(tmp_path), "cs"), params=params))
    node.setup()
    states = []

    def publish(topic, msg, **kw):  # the states as published, without a transport
        assert topic == "joint_state"
        states.append(msg)

    node.publish = publish
    board = can.Bus(interface="virtual", channel=channel)
    yield node, board, states
    board.shutdown()
    node.teardown()
    node.close()


def counts_of(tick: int, joint: int) -> int:
    return 100 * tick + 10 * joint  # a state's ticks can be read back from its angles


def send_tick(node, board, codec, tick, skip=(), counter=None, enc_counter=None):
    """One sample from the joint board, in its frame order; ``skip``: (kind, joint) frames lost."""
    c = tick % 16 if counter is None else counter
    for j in range(2):
        if ("encoder", j) not in skip:
            cc = enc_counter.get(j, c) if enc_counter else c
            board.send(codec.encoder_frame(j, counts_of(tick, j), cc))
        if ("torque", j) not in skip:
            board.send(codec.torque_frame(j, 0.1 * j, c))
    deliver(node)


def deliver(node, read=None, rx=None):
    for k in range(50):  # the reader thread hands frames over through its pipe
        if not select.select([(rx or node.rx).fileno()], [], [], 0.5 if k == 0 else 0.02)[0]:
            break
        (read or node.read)()


def ticks_in(state):
    return [round(q * CPR / (2 * math.pi) - 10 * j) / 100 for j, q in enumerate(state["q_rad"])]


def assert_never_mixed(states):
    for s in states:
        if all(s["valid"]):
            t = ticks_in(s)
            assert t[0] == t[1], f"a valid state mixes samples {t}"


def test_a_lost_frame_costs_its_cycle_and_never_skews_the_next(sensing):
    node, board, states = sensing
    codec = DeviceCodec(joints=2)
    for t in range(1, 4):
        send_tick(node, board, codec, t)
    send_tick(node, board, codec, 4, skip={("encoder", 0)})  # joint 0's encoder frame of sample 4 is lost
    for t in range(5, 12):
        send_tick(node, board, codec, t)
    assert_never_mixed(states)
    valid = [ticks_in(s)[0] for s in states if all(s["valid"])]
    assert valid[-6:] == [6, 7, 8, 9, 10, 11]  # back in step: every later sample published, valid, on time
    assert node.counters["incomplete_cycles"] == 1
    assert 4 not in valid and 5 not in valid  # the broken cycle, and the next whose counter skipped, are invalid
    # never a velocity differenced across the lost sample: the true rate is 100 counts per period, and the
    # estimate (low-pass, restarted after the loss) may only approach it from below
    true_rate = 100 * 2 * math.pi / CPR / 0.001
    assert all(abs(v) <= true_rate * (1 + 1e-9) for s in states if all(s["valid"]) for v in s["qdot_rad_s"])


def test_a_lost_torque_frame_and_a_lost_last_frame(sensing):
    node, board, states = sensing
    codec = DeviceCodec(joints=2)
    for t in range(1, 3):
        send_tick(node, board, codec, t)
    send_tick(node, board, codec, 3, skip={("torque", 1)})  # the last frame of a sample
    send_tick(node, board, codec, 4, skip={("torque", 0)})
    for t in range(5, 10):
        send_tick(node, board, codec, t)
    assert_never_mixed(states)
    assert [ticks_in(s)[0] for s in states if all(s["valid"])][-4:] == [6, 7, 8, 9]


def test_a_frozen_board_and_a_counter_glitch_make_the_joint_invalid_not_skewed(sensing):
    node, board, states = sensing
    codec = DeviceCodec(joints=2)
    for t in range(1, 4):
        send_tick(node, board, codec, t)
    send_tick(node, board, codec, 4, enc_counter={0: 6})  # joint 0's counter jumps once
    for t in range(5, 9):
        send_tick(node, board, codec, t)
    assert_never_mixed(states)
    assert [ticks_in(s)[0] for s in states if all(s["valid"])][-2:] == [7, 8]
    assert node.counters["bad_counter"] >= 1
    n = len(states)
    frozen = codec.encoder_frame(1, counts_of(8, 1), 8 % 16)
    for t in range(9, 14):  # joint 1's encoder board repeats its last frame verbatim
        c = t % 16
        board.send(codec.encoder_frame(0, counts_of(t, 0), c))
        board.send(codec.torque_frame(0, 0.0, c))
        board.send(frozen)
        board.send(codec.torque_frame(1, 0.1, c))
        deliver(node)
    later = states[n:]
    # one state per sample (the newest still being assembled), each invalid
    assert len(later) >= 4 and not any(all(s["valid"]) for s in later)


def test_brake_releases_while_a_driver_stops_reporting(tmp_path):
    """output = can: the driver boards' BRAKE_STATUS frames are watched; while one board is silent the
    brakes are released (its commands may not be obeyed either), and commands apply again once it reports."""
    import time

    from passive_haptics.nodes.brake import Brake

    channel = f"br-{uuid.uuid4().hex}"
    node = Brake(NodeConfig(name="brake", module="brake", run_dir=str(tmp_path), pub_endpoint=ipc_endpoint(str(tmp_path), "br"),
                            params={"output": "can", "can_interface": "virtual", "can_channel": channel,
                                    "driver_status_timeout_s": 0.05, "command_timeout_s": 10.0, "state_timeout_s": 10.0}))
    node.setup()
    node.publish = lambda topic, msg, **kw: None
    driver = can.Bus(interface="virtual", channel=channel)
    codec = DeviceCodec(joints=2)
    try:
        def report(k):
            for b in range(2):
                driver.send(codec.brake_status_frame(b, 0.0, 0, k % 16))
            deliver(node, node.read_reports, node.driver.rx)

        def command():
            t = time.monotonic_ns()
            node.on_joint_state({"stamp_ns": t, "q_rad": [0.0, 0.0], "qdot_rad_s": [0.0, 0.0], "tau_h_N_m": [0.0, 0.0],
                                 "valid": [True, True]})
            node.on_brake_command({"source_stamp_ns": t, "torque_N_m": [0.5, 0.5]})

        report(0)
        command()
        assert not node.watchdog.released and node.current[0] > 0
        # the driver board goes quiet: its status timeout (50 ms) passes, whatever the machine's load
        end = time.monotonic() + 10.0
        while not node.watchdog.released and time.monotonic() < end:
            time.sleep(0.005)
            node.check_watchdog()
        assert node.watchdog.released and node.watchdog.reason == "driver_lost" and node.counters["driver_status_timeouts"] == 1
        command()
        assert node.watchdog.released and node.current == [0.0, 0.0]  # no command applies while it is silent
        report(1)
        node.check_watchdog()
        command()
        assert not node.watchdog.released and node.current[0] > 0
        report(3)  # a skipped status counter is counted
        assert node.counters["status_bad_counter"] == 2  # one per driver
    finally:
        driver.shutdown()
        node.teardown()
        node.close()


@pytest.mark.parametrize("sensing", [{"frame_timeout_s": 0.5}], indirect=True)
@pytest.mark.parametrize("stopped, joints", [("encoder", (1,)), ("torque", (1,)), ("torque", (0, 1))])
def test_a_joint_is_late_when_either_of_its_frames_is_late(sensing, stopped, joints):
    """Joint 1's encoder (or torque sensor) stops while its other frame and joint 0's keep coming: past
    frame_timeout_s the joint is late, one invalid state goes out and the warning names joint 1 alone."""
    import time

    node, board, states = sensing
    codec = DeviceCodec(joints=2)
    for t in range(1, 4):
        send_tick(node, board, codec, t)
    n = len(states)
    node.check_timeouts()  # every frame just came: nothing is late
    assert len(states) == n and "frame_timeouts" not in node.counters and all(states[-1]["valid"])
    t, deadline = 4, time.monotonic() + 60
    skip = {(stopped, j) for j in joints}
    while not all(node.frames_due[stopped, j].expired() for j in joints):  # the other frames keep coming meanwhile
        assert time.monotonic() < deadline, f"the deadlines of joints {joints} never expired"
        send_tick(node, board, codec, t, skip=skip)
        t += 1
        time.sleep(0.02)  # the pacing of the frames
    send_tick(node, board, codec, t, skip=skip)  # every frame but the stopped ones fresh
    n = len(states)
    node.check_timeouts()
    assert len(states) == n + 1 and not any(states[-1]["valid"])
    assert node.counters["frame_timeouts"] == 1
    assert node.info == "joint frames missing: " + ", ".join(f"joint {j}" for j in joints) + "; marking invalid"
    assert "timeout" in node._last_warn  # rate-limited under one key, whichever joints are late


@pytest.mark.parametrize("sensing", [{"record_file": "can.asc"}], indirect=True)
def test_unknown_and_bad_frames_are_counted_recorded_and_survived(sensing, tmp_path):
    """Frames that are no joint sample (an unknown ID, a wrong DLC, the brake node's command, a board's
    heartbeat) are counted or passed over; the cycles go on; the record holds every frame as it came."""
    node, board, states = sensing
    codec = DeviceCodec(joints=2)
    for t in range(1, 3):
        send_tick(node, board, codec, t)
    board.send(can.Message(arbitration_id=0x123, is_extended_id=False, data=bytes(8)))
    board.send(can.Message(arbitration_id=0x100, is_extended_id=False, data=bytes(4)))
    board.send(codec.brake_command_frame(0, 1.0, True, 3))
    board.send(codec.heartbeat_frame(0, 1, 3))
    deliver(node)
    board.send(codec.encoder_frame(0, counts_of(3, 0), 3))  # another heartbeat amid a sample's frames
    board.send(codec.heartbeat_frame(1, 1, 4))
    send_tick(node, board, codec, 3, skip={("encoder", 0)})
    assert node.counters["unknown_id"] == 1 and node.counters["wrong_dlc"] == 1
    assert [ticks_in(s)[0] for s in states] == [1, 2, 3] and all(all(s["valid"]) for s in states)
    node.teardown()
    node.teardown = lambda: None  # the fixture's: done
    text = (tmp_path / "can.asc").read_text()
    assert " 123 " in text and text.count("Rx") == 4 * 3 + 5  # 4 joint frames a tick, and the 5 others


def test_a_lost_bus_stops_the_node_once_and_says_what_follows(sensing):
    """The bus's connection gone (here its send fails with BrokenPipeError, as python-can-remote's does when
    the server died): counted once, the node stops with exit code 1 and says the brake node releases."""
    node, board, states = sensing
    inner = node.bus.bus

    class Gone:
        def send(self, msg, timeout=None):
            raise BrokenPipeError("server gone")

        def recv(self, timeout=None):
            return inner.recv(timeout)

    node.bus.bus = Gone()
    try:
        node.bus.send(DeviceCodec(joints=2).brake_command_frame(0, 0.0, False, 0))
        node.bus.send(DeviceCodec(joints=2).brake_command_frame(0, 0.0, False, 1))
    finally:
        node.bus.bus = inner
    assert node.counters["can_bus_lost"] == 1 and node.exit_code == 1 and node.bus.unsent == 2
    assert "CAN bus lost" in node.info and node.info.endswith("; no joint frames: the brake node releases on stale states")


def test_teardown_closes_the_bus(sensing):
    node, board, states = sensing
    bus = node.bus.bus
    node.teardown()
    node.teardown = lambda: None  # the fixture's: done
    assert bus._is_shutdown  # python-can's flag


@pytest.mark.parametrize("sensing", [{"device": {"counts_per_rev": 4096, "velocity_cutoff_Hz": math.inf}}], indirect=True)
def test_the_devices_encoder_resolution_and_velocity_filter_are_the_sensings(sensing):
    """counts_per_rev and velocity_cutoff_Hz come from the device table (the simulated device's constants):
    4096 counts a turn, no low-pass (f_c = ∞): the estimate is the finite difference itself."""
    node, board, states = sensing
    codec = DeviceCodec(joints=2)
    for t in range(1, 4):
        send_tick(node, board, codec, t)
    rad = 2 * math.pi / 4096
    assert states[-1]["q_rad"] == pytest.approx([counts_of(3, j) * rad for j in range(2)], rel=1e-12)
    assert states[-1]["qdot_rad_s"] == pytest.approx([100 * rad / 0.001] * 2, rel=1e-9)  # 100 counts a period
    assert states[-1]["tau_h_N_m"] == pytest.approx([0.0, 0.1]) and states[-1]["valid"] == [True, True]


@pytest.mark.parametrize("sensing, period_s", [({"frame_timeout_s": 0.04}, 0.02), ({"frame_timeout_s": 0.0}, 0.001),
                                               ({"record_file": "can.blf"}, 5.0)], indirect=["sensing"])
def test_the_node_loop_reads_the_bus_and_checks_the_deadlines_at_half_the_timeout(sensing, period_s):
    """The wiring of the node's loop (the other tests call read and check_timeouts themselves): the bus is a
    reader; the deadlines are checked every frame_timeout_s / 2 once the graph is wired (so a late joint is
    found within 1.5 timeouts; 1 ms for a timeout of 0); the CAN record is flushed every 0.5 s from the start."""
    node, board, states = sensing
    assert (node.rx, node.read) in node.readers
    timers = {t.callback: t for t in node.timers}
    assert timers[node.check_timeouts].period_ns == round(period_s * 1e9) and timers[node.check_timeouts] in node._gated_timers
    if node.recorder is None:
        assert not any(getattr(t.callback, "__name__", "") == "flush" for t in node.timers)
    else:
        flush = timers[node.recorder.flush]
        assert flush.period_ns == 500_000_000 and flush not in node._gated_timers


def test_on_the_lockstep_clock_a_joint_is_never_late_on_the_wall_clock(tmp_path):
    """The boards answer the brake node's command frames; on the lockstep clock device time stands still until
    they do, so a frame late on the wall clock is the machine's load: no joint is marked invalid for it, however
    long after a brake command (it once was 0.5 s after one: a stalled emulator changed the run)."""
    channel = f"cs-{uuid.uuid4().hex}"
    node = CanSensing(NodeConfig(name="can_sensing", module="can_sensing", run_dir=str(tmp_path), clock="lockstep",
                                 pub_endpoint=ipc_endpoint(str(tmp_path), "cs"),
                                 params={"can_interface": "virtual", "can_channel": channel, "record_file": "",
                                         "device": {"counts_per_rev": CPR}}))
    node.setup()
    states = []
    node.publish = lambda topic, msg, **kw: states.append(msg)
    wall = [node.clock.now_ns()]
    node.clock.now_ns = lambda: wall[0]
    board = can.Bus(interface="virtual", channel=channel)
    try:
        codec = DeviceCodec(joints=2)
        send_tick(node, board, codec, 1)
        board.send(codec.brake_command_frame(0, 1.0, True, 2))
        deliver(node)
        wall[0] += 3600 * 10**9
        node.check_timeouts()
        assert len(states) == 1 and all(states[0]["valid"])
        send_tick(node, board, codec, 2)
        assert len(states) == 2 and all(states[1]["valid"]) and "frame_timeouts" not in node.counters
    finally:
        board.shutdown()
        node.teardown()
        node.close()


def test_the_lockstep_clock_runs_only_on_a_software_bus():
    """Lockstep switches off the wall-clock frame timeouts that guard a real device: refused on a hardware bus
    (KeyedError 'clock', a launch error), fine on the emulated one; the realtime clock runs on either."""
    from passive_haptics.errors import KeyedError
    from passive_haptics.graph.clock import make_clock

    lockstep, realtime = make_clock("lockstep", 1000.0, 0.5), make_clock("realtime", 1000.0, 0.5)
    CanSensing.check_clock(CanSensing.params_of({"can_interface": "virtual"}), lockstep)
    with pytest.raises(KeyedError) as info:
        CanSensing.check_clock(CanSensing.params_of({"can_interface": "socketcan"}), lockstep)
    assert info.value.key == "clock" and "'socketcan'" in str(info.value)
    CanSensing.check_clock(CanSensing.params_of({"can_interface": "socketcan"}), realtime)


def test_a_bus_that_cannot_be_opened_is_named_with_the_node(tmp_path):
    """No python-can-remote server on the channel: after can_connect_timeout_s, a RuntimeError naming the node,
    the interface and the channel (the launcher reports it as the node's start-up error)."""
    import socket

    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    node = CanSensing(NodeConfig(name="can_sensing", module="can_sensing", run_dir=str(tmp_path),
                                 pub_endpoint=ipc_endpoint(str(tmp_path), "cs"),
                                 params={"can_channel": f"ws://127.0.0.1:{port}/", "can_connect_timeout_s": 0.0,
                                         "record_file": ""}))
    try:
        with pytest.raises(RuntimeError) as info:
            node.setup()
        assert str(info.value).startswith(f"can_sensing: cannot open CAN bus interface=remote channel=ws://127.0.0.1:{port}/: ")
    finally:
        node.close()
