"""Periodic callbacks on absolute deadlines (:class:`Timer`): what a node's ``add_timer`` makes and an
executor runs when due (``Node.run_timers``), on the node's clock (wall-clock or simulated time)."""

from __future__ import annotations

import time
from typing import Callable


class Timer:
    """A periodic callback on absolute deadlines: start + k·period, never drifting.

    A deadline missed by more than a period is skipped and counted in ``overruns``.
    ``precise`` timers sleep the last fraction of a millisecond (poll has 1 ms resolution).
    """

    def __init__(self, period_s: float, callback: Callable[[], None], precise: bool = False,
                 time_ns: Callable[[], int] = time.monotonic_ns):
        if not period_s > 0:
            raise ValueError("timer period must be > 0 s")
        self.period_ns = int(round(period_s * 1e9))
        self.callback = callback
        self.precise = precise
        self._time_ns = time_ns  # the node's clock (Clock.now_ns): wall clock, or an executor's simulated time
        self.next_ns = 0
        self.ticks = 0
        self.overruns = 0
        self.active = False

    def start(self, now_ns: int | None = None) -> None:
        self.next_ns = (self._time_ns() if now_ns is None else now_ns) + self.period_ns
        self.active = True

    def stop(self) -> None:
        self.active = False

    def postpone(self, now_ns: int | None = None) -> None:
        """The next deadline one period from now (a watchdog's look, put off while what it guards arrives):
        a timer that only checks a deadline need not wake the node while the deadline keeps being met."""
        if self.active:
            self.next_ns = (self._time_ns() if now_ns is None else now_ns) + self.period_ns

    def due(self, now_ns: int) -> bool:
        """True when a deadline has passed; moves to the next deadline on the grid start + k·period."""
        if not self.active or now_ns < self.next_ns:
            return False
        late = (now_ns - self.next_ns) // self.period_ns
        self.overruns += late
        self.next_ns += (late + 1) * self.period_ns
        self.ticks += 1
        return True
