"""The brake driver boards on a CAN bus: a ``BrakeDriver`` (``passive_haptics.device.drivers``) of frames.

Set-points go out as ``BRAKE_CMD_i`` frames (current, enable, a rolling counter per brake), the host's
heartbeat as ``HEARTBEAT_2`` frames (state, counter) at 10 Hz; the boards' ``BRAKE_STATUS_i`` frames
(measured current, fault bits, counter) are polled back as ``DriverReport`` s. Frames through
``DeviceCodec`` (``device.dbc``); the bus is any python-can bus (``connect_bus``: the node's CAN parameters).
"""

from __future__ import annotations

from collections.abc import Callable

from passive_haptics.can.bus import BusReceiver, close_bus
from passive_haptics.can.codec import BOARD_HOST, DeviceCodec, FrameError, counter_ok, next_counter
from passive_haptics.can.host import connect_bus, make_codec, require_software_bus
from passive_haptics.device.drivers import BrakeDriver, DriverLoop, DriverReport, _uncounted

HEARTBEAT_PERIOD_S = 0.1  # the host's heartbeat frames (docs/can.md)


class CanBrakeDriver(BrakeDriver):
    """The driver boards of ``n`` brakes on ``bus`` (a python-can bus), framed by ``codec``.

    ``count`` is called with ``bus_<reason>`` for a frame the codec refuses (``FrameError``: the frame is
    skipped, the bus survives). :meth:`close` closes the bus too."""

    runs_in_process = False  # a CAN bus is a device of its own
    measures_current = True

    def __init__(self, bus, codec: DeviceCodec, n: int, count: Callable[..., None] = _uncounted):
        super().__init__(n, count)
        self.boards = n
        self.bus = bus
        self.codec = codec
        self.rx = BusReceiver(bus)  # a poll descriptor on every interface
        self.cmd_counter = [0] * n
        self.hb_counter = 0
        self.status_counter: list[int | None] = [None] * n

    @classmethod
    def from_params(cls, p, n: int, who: str, count: Callable[..., None] = _uncounted,
                    on_lost: Callable[[str], None] | None = None) -> CanBrakeDriver:
        codec = make_codec(p, n)
        # the drivers' status frames only: the 4 k/s sensor frames are can_sensing's (which records the whole bus)
        bus = connect_bus(p, who, codec.filters("brake_status"), on_lost=on_lost)
        try:
            return cls(bus, codec, n, count)
        except BaseException:  # its receiver did not start: the node has no driver to close, so close the bus here
            close_bus(bus)
            raise

    @classmethod
    def check_clock(cls, p, clock) -> None:
        require_software_bus(clock, p.can_interface)

    def attach(self, loop: DriverLoop, on_reports: Callable[[], None], heartbeat_state: Callable[[], int]) -> None:
        try:
            loop.add_reader(self.rx, on_reports)
            loop.add_timer(HEARTBEAT_PERIOD_S, lambda: self.heartbeat(heartbeat_state()), gated=False)
        except BaseException:  # not started: the receiver's thread and the bus go with it
            self.close()
            raise

    def send(self, current_A: list[float], enable: list[bool]) -> None:
        for i, c in enumerate(current_A):
            self.bus.send(self.codec.brake_command_frame(i, c, enable[i], self.cmd_counter[i]))
            self.cmd_counter[i] = next_counter(self.cmd_counter[i])

    def poll(self) -> list[DriverReport]:
        out = []
        for msg in self.rx.drain():
            try:
                d = self.codec.decode(msg)
            except FrameError as exc:
                self.count("bus_" + exc.reason)
                continue
            if d is None or d.kind != "brake_status" or d.index >= self.n:
                continue
            i = d.index
            ok = counter_ok(self.status_counter[i], d.counter)
            self.status_counter[i] = d.counter
            out.append(DriverReport((i,), (float(d.values["current"]),), (int(d.values["fault"]),), ok))
        return out

    def heartbeat(self, state: int) -> None:
        self.bus.send(self.codec.heartbeat_frame(BOARD_HOST, state, self.hb_counter))
        self.hb_counter = next_counter(self.hb_counter)

    def close(self) -> None:
        self.rx.close()
        close_bus(self.bus)
