"""The brake drivers behind the brake node: one small interface, one implementation per back-end.

In python-can's ``BusABC`` mould: :class:`BrakeDriver` says what every back-end does (send the currents
and enables, poll what the drivers report, a heartbeat, close), :class:`SimBrakeDriver` is the simulated
drivers (the ``brake_drive`` topic to ``sim_device``, its ``brake_measured`` topic back) and
``passive_haptics.can.brake_driver.CanBrakeDriver`` the driver boards on a CAN bus. The brake node picks
one at setup (``DRIVERS`` there) and its step never asks which.

A driver imports no node: what it needs of the node's loop (a reader for a descriptor, a timer) comes in
:meth:`BrakeDriver.attach`, its counters through the ``count`` callable it is given.
"""

from __future__ import annotations

import abc
from collections.abc import Callable
from typing import ClassVar, NamedTuple, Protocol


class DriverReport(NamedTuple):
    """What one message of the drivers says: a CAN status frame one driver's, a simulated drivers' message
    every driver's. ``brakes[k]`` measured ``current_A[k]`` (A) with fault bits ``fault[k]``
    (``passive_haptics.can.BrakeFault``); ``counter_ok``: its rolling counter followed the previous one."""
    brakes: tuple[int, ...]
    current_A: tuple[float, ...]
    fault: tuple[int, ...]
    counter_ok: bool = True


class DriverLoop(Protocol):
    """What a driver may ask of the loop it runs in (a node has both)."""

    def add_reader(self, source, callback: Callable[[], None]) -> None: ...

    def add_timer(self, period_s: float, callback: Callable[[], None], precise: bool = False, gated: bool = True): ...


def _uncounted(name: str, n: int = 1) -> None:
    pass


class BrakeDriver(abc.ABC):
    """The brake drivers of ``n`` brakes.

    ``boards``: how many driver boards sit on a wire of their own (0: none). Such boards report there,
    so the node's watchdog times out their silence, and drop a set-point they stop hearing, so a release
    is said again at the watchdog's rate. ``measures_current``: ``brake_status`` gives the drivers'
    measured current (else the commanded one). ``report_ports``: the node's topics the reports come on
    (handed to :meth:`receive`). ``runs_in_process``: the driver needs no process of its own.
    """

    runs_in_process: ClassVar[bool] = True
    measures_current: ClassVar[bool] = False
    report_ports: ClassVar[tuple[str, ...]] = ()

    def __init__(self, n: int, count: Callable[..., None] = _uncounted):
        self.n = n
        self.count = count
        self.boards = 0

    @classmethod
    def from_params(cls, p, n: int, who: str, count: Callable[..., None] = _uncounted,
                    on_lost: Callable[[str], None] | None = None) -> BrakeDriver:
        """The driver of node parameters ``p`` for ``n`` brakes; ``who`` names the node in errors, ``on_lost``
        is called once when the driver's wire goes away."""
        return cls(n, count)

    @classmethod
    def check_clock(cls, p, clock) -> None:
        """KeyedError when this back-end cannot run on ``clock`` (default: every clock)."""

    def attach(self, loop: DriverLoop, on_reports: Callable[[], None], heartbeat_state: Callable[[], int]) -> None:
        """Wire the driver into ``loop``: ``on_reports`` when a report waits for :meth:`poll` (a descriptor
        readable), :meth:`heartbeat` with ``heartbeat_state()`` at its rate. Default: nothing to wire."""

    @abc.abstractmethod
    def send(self, current_A: list[float], enable: list[bool]) -> None:
        """Set-points to every driver. Raises when the wire refuses them (a full or broken bus)."""

    @abc.abstractmethod
    def poll(self) -> list[DriverReport]:
        """Every report come since the last poll, in order; never blocks."""

    def receive(self, port: str, msg: dict) -> None:
        """A message of one of ``report_ports`` (default: none is read)."""

    def heartbeat(self, state: int) -> None:
        """Say the host is alive in ``state`` (``passive_haptics.can.BoardState``); default: no heartbeat."""

    def close(self) -> None:
        """Release what the driver holds (its bus); default: nothing."""


class SimBrakeDriver(BrakeDriver):
    """The simulated drivers of ``sim_device``: their input is the node's ``brake_drive`` topic (which the
    node publishes for every back-end, as the record of what was commanded), their reports its
    ``brake_measured`` topic (``BrakeMeasurement``: every driver's current and fault bits at 100 Hz)."""

    report_ports = ("brake_measured",)

    def __init__(self, n: int, count: Callable[..., None] = _uncounted):
        super().__init__(n, count)
        self._reports: list[DriverReport] = []

    def send(self, current_A: list[float], enable: list[bool]) -> None:
        pass  # the brake_drive topic carries them

    def receive(self, port: str, msg: dict) -> None:
        if len(msg["current_A"]) != self.n or len(msg["fault"]) != self.n:
            self.count("wrong_length_measurements")
            return
        self._reports.append(DriverReport(tuple(range(self.n)), tuple(msg["current_A"]), tuple(msg["fault"])))

    def poll(self) -> list[DriverReport]:
        out, self._reports = self._reports, []
        return out
