"""The brake drivers without a node: ``CanBrakeDriver`` on python-can's ``virtual`` bus (a second virtual
bus on the same channel is the driver boards' side), ``SimBrakeDriver`` fed brake_measured messages."""

import itertools

import pytest

from passive_haptics.can import COUNTER_MODULO, BoardState, BrakeFault, DeviceCodec, drain, open_bus
from passive_haptics.can.brake_driver import HEARTBEAT_PERIOD_S, CanBrakeDriver
from passive_haptics.device.drivers import BrakeDriver, DriverReport, SimBrakeDriver

_channels = itertools.count()


@pytest.fixture
def wire():
    """(driver, boards' bus, codec, counted): a CanBrakeDriver for 2 brakes and the other end of its bus."""
    channel = f"phd-test-brake-driver-{next(_channels)}"
    codec = DeviceCodec(joints=2)
    counted = []
    boards = open_bus("virtual", channel)
    driver = CanBrakeDriver(open_bus("virtual", channel), codec, 2, lambda name, n=1: counted.append(name))
    yield driver, boards, codec, counted
    driver.close()
    boards.shutdown()


def received(bus, codec, kind):
    return [d for d in (codec.decode(m) for m in drain(bus)) if d is not None and d.kind == kind]


def test_the_can_driver_is_a_brake_driver_of_boards_on_a_wire(wire):
    driver = wire[0]
    assert isinstance(driver, BrakeDriver)
    assert driver.boards == 2 and driver.measures_current and not driver.runs_in_process


def test_send_puts_one_brake_command_frame_per_brake_with_current_enable_and_a_rolling_counter(wire):
    driver, boards, codec, _ = wire
    for _ in range(COUNTER_MODULO + 1):
        driver.send([0.5, 0.0], [True, False])
    frames = received(boards, codec, "brake_command")
    assert len(frames) == 2 * (COUNTER_MODULO + 1)
    for i in (0, 1):
        mine = [d for d in frames if d.index == i]
        assert [d.counter for d in mine] == [k % COUNTER_MODULO for k in range(COUNTER_MODULO + 1)]  # wraps
    first = {d.index: d.values for d in frames[:2]}
    assert first[0]["current"] == pytest.approx(0.5, abs=1e-3) and int(first[0]["enable"]) == 1
    assert first[1]["current"] == 0.0 and int(first[1]["enable"]) == 0


def test_heartbeat_frames_carry_the_hosts_state_and_counter(wire):
    driver, boards, codec, _ = wire
    driver.heartbeat(BoardState.OPERATIONAL)
    driver.heartbeat(BoardState.FAULT)
    beats = received(boards, codec, "heartbeat")
    assert [(d.index, int(d.values["state"]), d.counter) for d in beats] == [(2, 1, 0), (2, 2, 1)]


def poll_until(driver, count, tries=2000):
    """The reports of ``count`` frames (the virtual bus delivers through a reader thread: bounded retries)."""
    import select

    out = []
    for _ in range(tries):
        out += driver.poll()
        if len(out) >= count:
            return out
        select.select([driver.rx], [], [], 0.01)
    return out


def test_a_status_frame_is_polled_back_into_a_report_with_its_fault_bits_and_counter_state(wire):
    driver, boards, codec, counted = wire
    boards.send(codec.brake_status_frame(1, 0.75, 0, 0))
    boards.send(codec.brake_status_frame(1, 0.25, int(BrakeFault.OVERCURRENT), 1))
    boards.send(codec.brake_status_frame(1, 0.25, 0, 3))  # counter 2 lost
    boards.send(codec.brake_status_frame(0, 0.0, int(BrakeFault.OPEN_COIL), 0))
    reports = poll_until(driver, 4)
    assert [r.brakes for r in reports] == [(1,), (1,), (1,), (0,)]
    assert reports[0].current_A[0] == pytest.approx(0.75, abs=1e-3) and reports[0].fault == (0,)
    assert reports[1].fault == (int(BrakeFault.OVERCURRENT),)
    assert [r.counter_ok for r in reports] == [True, True, False, True]
    assert reports[3].fault == (int(BrakeFault.OPEN_COIL),)
    assert driver.poll() == [] and counted == []


def test_frames_not_the_drivers_are_skipped_and_a_bad_frame_is_counted(wire):
    import can

    driver, boards, codec, counted = wire
    boards.send(codec.brake_command_frame(0, 1.0, True, 0))  # another kind
    boards.send(can.Message(arbitration_id=0x7AB, data=b"\0"))  # no frame of the set
    boards.send(can.Message(arbitration_id=codec.ids("brake_status")[0], data=b"\0", is_remote_frame=True))
    boards.send(codec.brake_status_frame(0, 0.5, 0, 0))
    reports = poll_until(driver, 1)
    assert [r.brakes for r in reports] == [(0,)]
    assert counted == ["bus_remote_frame"]


def test_close_shuts_the_bus_down(wire):
    driver = wire[0]
    driver.close()
    assert driver.bus._is_shutdown
    driver.close()  # twice is harmless


class Loop:
    def __init__(self):
        self.readers, self.timers = [], []

    def add_reader(self, source, callback):
        self.readers.append((source, callback))

    def add_timer(self, period_s, callback, precise=False, gated=True):
        self.timers.append((period_s, callback, gated))


def test_attach_wires_the_bus_reader_and_the_heartbeat_timer(wire):
    driver, boards, codec, _ = wire
    loop = Loop()
    driver.attach(loop, on_reports=lambda: None, heartbeat_state=lambda: BoardState.FAULT)
    assert [s for s, _ in loop.readers] == [driver.rx]
    (period_s, beat, gated), = loop.timers
    assert period_s == HEARTBEAT_PERIOD_S and not gated  # beats on, whatever the graph's state
    beat()
    assert [int(d.values["state"]) for d in received(boards, codec, "heartbeat")] == [2]


def test_the_sim_driver_reports_every_brake_of_one_message_and_counts_a_wrong_length():
    counted = []
    driver = SimBrakeDriver(2, lambda name, n=1: counted.append(name))
    assert driver.boards == 0 and not driver.measures_current and driver.report_ports == ("brake_measured",)
    driver.send([1.0, 0.0], [True, False])  # the node's brake_drive topic carries them
    driver.receive("brake_measured", {"current_A": [0.5, 0.25], "fault": [0, 4]})
    driver.receive("brake_measured", {"current_A": [0.5], "fault": [0]})
    assert driver.poll() == [DriverReport((0, 1), (0.5, 0.25), (0, 4), True)]
    assert driver.poll() == [] and counted == ["wrong_length_measurements"]
    loop = Loop()
    driver.attach(loop, lambda: None, lambda: 1)
    assert loop.readers == loop.timers == []


def open_fds():
    import os

    return set(os.listdir("/proc/self/fd"))


@pytest.mark.parametrize("failure", ["no file descriptor", "no thread"])
def test_a_driver_whose_receiver_cannot_start_closes_its_bus_and_leaves_nothing_open(monkeypatch, failure):
    """A virtual bus has no descriptor, so the receiver reads it from a thread through a pipe: when the process
    has no descriptor left for the pipe (EMFILE), or no thread to spare, the construction fails and the bus it
    opened is shut down (off python-can's virtual channel), and no pipe end is left behind."""
    import errno
    import os
    import threading

    from can.interfaces import virtual

    from passive_haptics.nodes.brake import Brake

    channel = f"phd-test-brake-driver-{next(_channels)}"
    p = Brake.params_of({"output": "can", "can_interface": "virtual", "can_channel": channel})
    before = open_fds()
    if failure == "no file descriptor":
        def pipe():
            raise OSError(errno.EMFILE, os.strerror(errno.EMFILE))
        monkeypatch.setattr(os, "pipe", pipe)
    else:
        def start(self):
            raise RuntimeError("can't start new thread")
        monkeypatch.setattr(threading.Thread, "start", start)
    with pytest.raises((OSError, RuntimeError)) as failed:
        CanBrakeDriver.from_params(p, 2, "brake")
    monkeypatch.undo()
    # the error's traceback keeps what the construction made alive (as a node's error report does until it is
    # written): the bus must be shut down by the failure itself, not by a later garbage collection
    assert failed.traceback and not virtual.channels.get(channel), "the bus of a driver that never started is open"
    assert open_fds() == before


def test_a_driver_whose_loop_refuses_it_closes_its_receiver_and_its_bus(wire):
    """attach fails (the loop cannot take its timer): the driver stops its receiver thread and shuts its bus."""
    driver = wire[0]

    class FullLoop(Loop):
        def add_timer(self, period_s, callback, precise=False, gated=True):
            raise RuntimeError("no timer left")

    with pytest.raises(RuntimeError):
        driver.attach(FullLoop(), lambda: None, lambda: BoardState.OPERATIONAL)
    assert driver.bus._is_shutdown and not driver.rx.threaded
