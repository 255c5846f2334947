"""BusReceiver: a poll descriptor for every python-can interface, threaded where the bus has none."""

import select
import uuid

import can
import pytest

from passive_haptics.can import BusReceiver, bus_fileno


def _wait_readable(fd, timeout_s=2.0):
    return bool(select.select([fd], [], [], timeout_s)[0])


def test_bus_without_a_descriptor_is_read_by_a_thread_through_a_pipe():
    channel = f"rx-{uuid.uuid4().hex}"
    rx_bus = can.Bus(interface="virtual", channel=channel)
    tx_bus = can.Bus(interface="virtual", channel=channel)
    assert bus_fileno(rx_bus) is None  # python-can's virtual bus has no fileno: the case to cover
    rx = BusReceiver(rx_bus, recv_timeout_s=0.05)
    try:
        assert rx.threaded
        assert not _wait_readable(rx.fileno(), 0.1)  # nothing sent: the descriptor stays quiet (no busy loop)
        for k in range(20):
            tx_bus.send(can.Message(arbitration_id=0x100 + k, data=bytes([k]), is_extended_id=False))
        got = []
        while len(got) < 20 and _wait_readable(rx.fileno()):
            got += rx.drain()
        assert [m.arbitration_id for m in got] == [0x100 + k for k in range(20)]  # all, in order
        assert rx.drain() == []
    finally:
        rx.close()
        rx_bus.shutdown()
        tx_bus.shutdown()
    assert not rx.threaded  # the thread is gone


def test_an_error_in_the_reader_thread_reaches_drain():
    class Broken(can.BusABC):
        def __init__(self):
            super().__init__(channel="broken")

        def send(self, msg, timeout=None):
            pass

        def _recv_internal(self, timeout):
            raise can.CanOperationError("adapter unplugged")

    bus = Broken()
    rx = BusReceiver(bus, recv_timeout_s=0.01)
    try:
        assert _wait_readable(rx.fileno())
        with pytest.raises(can.CanOperationError, match="unplugged"):
            rx.drain()
    finally:
        rx.close()
        bus.shutdown()
