"""The graph's clock: one time service for every node, realtime or lockstep.

The launcher reads the graph's clock from the top launch file's ``[launch]``
table (``clock``, ``rate_hz``, ``lockstep_timeout_s``) and hands it to every
node in its config, as ROS hands ``use_sim_time`` to every node; the node base
builds ``self.clock`` from it. A node asks the clock, it never asks which clock
it is::

    self.command_due = self.clock.deadline(0.01)   # nothing for 10 ms of device time
    self.clock.is_stale(msg["stamp_ns"], 0.005)    # too old to act on
    self.pacer = self.clock.pacer(self.tick)       # a device node's ticks

Device time is what the clocks disagree on, and the reason there are two:

- ``realtime``: device time is wall-clock time (``time.monotonic_ns``, or an
  injected source in tests). Deadlines expire on it, stamps age on it, a device
  ticks on a precise timer at ``rate_hz``.
- ``lockstep``: the (emulated) device waits for each tick's answer, so device
  time stands still while the graph computes, however loaded the machine.
  Wall-clock ages say nothing there (releasing the brakes on them made runs
  irreproducible), so device time is counted in the samples a node sees
  (:meth:`Clock.on_sample`): a deadline of 10 ms at 1 kHz expires on the 11th
  sample without a restart, and no stamp is ever stale. Nothing the graph
  computes depends on the wall clock, so a loaded machine makes a run slower,
  never different: a device tick waits for its answer however long it takes
  (after ``lockstep_timeout_s`` the device says it still waits, counted
  ``lockstep_long_waits``); it goes on without it only when the answer cannot
  come, its publisher gone (:meth:`Pacer.peer_lost`, counted
  ``lockstep_timeouts``: such a run is no longer reproducible), and a node
  waiting for a message already on its way waits for it
  (:meth:`Clock.answer_wait_s`). A peer that stops for good is its exit: the
  launcher stops the graph when a required node ends.

Header stamps are wall-clock on both clocks (``now_ns``): latencies stay
measurable. ``name`` is for records (an event's detail), never for a branch:
what differs between the clocks is here, once.

Lockstep is a clock of emulated devices only (``emulated_only``): a real
device's time cannot wait, and lockstep switches off the wall-clock watchdogs
that guard it (see ``passive_haptics.can.require_software_bus``).

Timers of the pacer and of :meth:`Clock.supervise` are the node's (the ``host``:
anything with ``add_timer(period_s, callback, precise=False, gated=True)``,
``count(name)`` and ``warn(text, key)``), so they run in the node's one loop; the deadlines, the stale
check and the throttle need no host and no socket.
"""

from __future__ import annotations

import bisect
import math
import time
from typing import Callable, Hashable, Iterable

CLOCKS = ("realtime", "lockstep")
DEFAULT_RATE_HZ = 1000.0
DEFAULT_LOCKSTEP_TIMEOUT_S = 0.5  # a wait this long is said (a stalled machine or peer), never cut short
LOCKSTEP_CHECK_S = 0.001  # how often a lockstep pacer looks at its wait (wall clock)
# A stamp later than now by more than this is from the future: invalid, never fresh. Every stamp of a graph
# on one host is CLOCK_MONOTONIC read before the message was sent, so a true one is never later than its
# reader's now; the tolerance only covers a peer's clock read a little after ours (an external publisher).
FUTURE_TOLERANCE_NS = 1_000_000


class Clock:
    """The time service of one node (the base of :class:`RealtimeClock` and :class:`LockstepClock`).

    ``rate_hz``: the device's sample rate; ``lockstep_timeout_s``: on the lockstep clock, the wait for an
    answer after which the node says it still waits (on simulated time: the longest wait); ``host``: the
    node whose timers pace and supervise; ``time_ns``: the wall clock (monotonic ns), injectable: for tests, and for an executor that simulates the graph's time
    (``simulated``: the in-process executor, ``passive_haptics.graph.inproc``, where time passes only when
    the executor moves it on, so waiting costs nothing).
    """

    name = ""
    emulated_only = False  # True: only an emulated device can keep this clock
    paced_by_answers = False  # True: a device ticks when its answers come, so they must wake it
    waits_for_graph = False  # True: a run starts only with every node ready (the launcher), however long that takes

    def __init__(self, rate_hz: float = DEFAULT_RATE_HZ, lockstep_timeout_s: float = DEFAULT_LOCKSTEP_TIMEOUT_S,
                 host=None, time_ns: Callable[[], int] = time.monotonic_ns, simulated: bool = False):
        if not rate_hz > 0:
            raise ValueError(f"clock rate must be > 0 Hz, got {rate_hz!r}")
        self.rate_hz = float(rate_hz)
        self.period_s = 1.0 / self.rate_hz
        self.lockstep_timeout_s = float(lockstep_timeout_s)
        self.host = host
        # now_ns(): wall-clock monotonic ns, header stamps and latencies (the same on both clocks); the source
        # itself rather than a method calling it, a Python call less per look (timers, stamps, ages)
        self.now_ns = time_ns
        self.simulated = simulated
        self.samples = 0  # device samples this node has seen (on_sample)

    def on_sample(self) -> None:
        """A device sample went by (a node saw one state of its device). Lockstep counts device time in these."""
        self.samples += 1

    def deadline(self, timeout_s: float) -> "Deadline":
        """A deadline ``timeout_s`` of device time after its last ``restart()`` (expired until the first)."""
        return Deadline(self, timeout_s)

    def is_stale(self, stamp_ns: int, max_age_s: float) -> bool:
        """True when a wall-clock stamp is older than ``max_age_s`` of device time, or from the future
        (:meth:`is_future`): a stamp later than now is invalid, never fresh."""
        raise NotImplementedError

    def is_future(self, stamp_ns: int) -> bool:
        """True when a wall-clock stamp is later than now by more than :data:`FUTURE_TOLERANCE_NS` (on both
        clocks: header stamps are wall-clock on both)."""
        return stamp_ns - self.now_ns() > FUTURE_TOLERANCE_NS

    def device_time_s(self) -> float:
        """Device time in seconds since an arbitrary origin: realtime the wall clock, lockstep the samples seen."""
        raise NotImplementedError

    def answer_wait_s(self, wait_s: float) -> float:
        """How long a node may wait, within one wake-up, for a message already on its way (the state a command
        was computed from): realtime ``wait_s`` (it ages meanwhile); lockstep as long as it takes (``math.inf``:
        no device time passes, so a late message is the machine's load, and acting without it would make the
        run differ), except on simulated time, where nothing comes while a node runs."""
        return wait_s

    def throttle(self, rate_hz: float) -> "Throttle":
        """``due()`` at most ``rate_hz`` times per second of device time, for a node calling it once per sample."""
        return Throttle(self, rate_hz)

    def pacer(self, on_tick: Callable[[], None]) -> "Pacer":
        """The ticks of a device node, each calling ``on_tick``; see :class:`Pacer`."""
        raise NotImplementedError

    def timeline(self, epoch_offset_ns: int, start_epoch_ns: int) -> "Timeline":
        """Where a recorder puts each message on its log's time axis (epoch ns): see :class:`Timeline`.
        ``epoch_offset_ns``: the recorder's ``time.time_ns() - time.monotonic_ns()``; ``start_epoch_ns``: the
        run's start on the epoch clock."""
        raise NotImplementedError

    def supervise(self, period_s: float, callback: Callable[[], None]):
        """Run ``callback`` every ``period_s`` of wall-clock time, from the node's first moment: the
        supervision of wall-clock-timed hardware (drivers that must go on reporting, set-points they
        must go on hearing). Realtime only: a lockstep device is emulated (``emulated_only``) and its
        time stands still between samples, so there is nothing to supervise on the wall clock, and a
        repeated set-point would read as the answer to the next tick. Returns the node's timer (None on
        the lockstep clock), which the node may ``postpone`` while what it supervises keeps arriving."""
        return None

    # -- what Deadline, Throttle and Pacer ask of their clock -------------
    def _expired(self, d: "Deadline") -> bool:
        raise NotImplementedError

    def _due(self, t: "Throttle") -> bool:
        raise NotImplementedError


class RealtimeClock(Clock):
    """Device time is wall-clock time."""

    name = "realtime"

    def is_stale(self, stamp_ns: int, max_age_s: float) -> bool:
        age_ns = self.now_ns() - stamp_ns
        return age_ns > max_age_s * 1e9 or age_ns < -FUTURE_TOLERANCE_NS

    def device_time_s(self) -> float:
        return self.now_ns() / 1e9

    def pacer(self, on_tick: Callable[[], None]) -> "Pacer":
        return RealtimePacer(self, on_tick)

    def timeline(self, epoch_offset_ns: int, start_epoch_ns: int) -> "Timeline":
        return ReceiptTimeline(epoch_offset_ns, start_epoch_ns)

    def supervise(self, period_s: float, callback: Callable[[], None]):
        return self.host.add_timer(period_s, callback, gated=False)

    def _expired(self, d: "Deadline") -> bool:
        return self.now_ns() - d.start_ns > d.timeout_s * 1e9

    def _due(self, t: "Throttle") -> bool:
        now = self.now_ns()
        if now < t.next_ns:
            return False
        t.next_ns = now + t.period_ns
        return True


class LockstepClock(Clock):
    """Device time is the samples a node has seen; only the wait for an answer runs on the wall clock."""

    name = "lockstep"
    emulated_only = True
    paced_by_answers = True
    waits_for_graph = True

    def is_stale(self, stamp_ns: int, max_age_s: float) -> bool:
        # the device waits for the graph: no device time passes between a sample and its answer; a stamp
        # from the future is still no sample of this device
        return self.is_future(stamp_ns)

    def device_time_s(self) -> float:
        return self.samples * self.period_s

    def answer_wait_s(self, wait_s: float) -> float:
        return wait_s if self.simulated else math.inf

    def pacer(self, on_tick: Callable[[], None]) -> "Pacer":
        return LockstepPacer(self, on_tick)

    def timeline(self, epoch_offset_ns: int, start_epoch_ns: int) -> "Timeline":
        return SampleTimeline(epoch_offset_ns, start_epoch_ns, self.period_s)

    def _expired(self, d: "Deadline") -> bool:
        # samples only: an answer late on the wall clock is the machine's load, never device time
        return self.samples - d.start_samples > d.timeout_s * self.rate_hz

    def _due(self, t: "Throttle") -> bool:
        return (t.calls - 1) % max(1, round(self.rate_hz / t.rate_hz)) == 0


def clock_class(kind: str) -> type[Clock]:
    """The class of the clock named ``kind`` (one of :data:`CLOCKS`): what a launcher asks of a graph's clock."""
    classes = {"realtime": RealtimeClock, "lockstep": LockstepClock}
    if kind not in classes:
        raise ValueError(f"unknown clock {kind!r} (one of: {', '.join(CLOCKS)})")
    return classes[kind]


def make_clock(kind: str = "realtime", rate_hz: float = DEFAULT_RATE_HZ,
               lockstep_timeout_s: float = DEFAULT_LOCKSTEP_TIMEOUT_S, host=None,
               time_ns: Callable[[], int] = time.monotonic_ns, simulated: bool = False) -> Clock:
    """The clock named ``kind`` (one of :data:`CLOCKS`)."""
    return clock_class(kind)(rate_hz, lockstep_timeout_s, host, time_ns, simulated)


class Timeline:
    """The time axis of a log: a recorder gives it the stamp of every device sample it sees
    (:meth:`sample`) and the messages it records (:meth:`place`), and writes each with the MCAP
    ``log_time`` and ``publish_time`` it returns, both on one clock: the epoch (ns), as rosbag2 writes them.
    ``clock`` names that clock in the log's ``clock`` metadata; ``counts_samples``: :meth:`sample` matters.
    """

    clock = ""
    counts_samples = False

    def __init__(self, epoch_offset_ns: int, start_epoch_ns: int):
        self.epoch_offset_ns = int(epoch_offset_ns)
        self.start_epoch_ns = int(start_epoch_ns)

    def sample(self, stamp_ns: int) -> None:
        """A device sample stamped ``stamp_ns`` was seen."""

    def place(self, items: list, receipt_ns: int) -> list:
        """``items`` (tuples, the stamp first), received at ``receipt_ns`` (the recorder's
        ``time.monotonic_ns()``): those whose place is known now (of these and of the ones held back
        before) as ``(log_time, publish_time, item)``; the others are held until it is (:meth:`finish`)."""
        raise NotImplementedError

    def finish(self) -> list:
        """What is still held back, placed as well as it can be (the recording ends)."""
        return []


class ReceiptTimeline(Timeline):
    """Realtime: log time = receipt, publish time = the stamp, each moved onto the epoch by the offset."""

    clock = "epoch"

    def place(self, items: list, receipt_ns: int) -> list:
        log_t, off = receipt_ns + self.epoch_offset_ns, self.epoch_offset_ns
        return [(log_t, item[0] + off, item) for item in items]


class SampleTimeline(Timeline):
    """Lockstep: the experiment's time, counted in device samples. A message stamped at or after the
    k-th sample's stamp (k = 0, 1, ...) and before the next one's was computed from that sample or while
    the device waited on it: both its times are ``start + k · period`` (before the first sample, the start).
    So a 5.5 s experiment spans 5.5 s of the log however long the machine took, and a 1 kHz topic shows
    1 kHz. Stamps stay wall-clock in the messages (latencies); this is only where the log puts them.

    A recorder reads its publishers' queues in turn, so a message may come long before the sample it
    followed (the device's queue behind the others'): a message stamped after the newest sample seen is
    held back until a later sample comes (the device's samples come in order), at most ``hold`` of them
    (then placed as they are: a graph whose device stopped or that has none)."""

    clock = "simulated"
    counts_samples = True
    keep = 1 << 16  # sample stamps kept for placing a late message (65 s at 1 kHz); the earlier ones counted
    hold = 200_000

    def __init__(self, epoch_offset_ns: int, start_epoch_ns: int, period_s: float):
        super().__init__(epoch_offset_ns, start_epoch_ns)
        self.period_ns = round(period_s * 1e9)
        self.stamps: list[int] = []
        self.dropped = 0  # samples before the first kept stamp
        self.held: list = []

    def sample(self, stamp_ns: int) -> None:
        stamps = self.stamps
        if not stamps or stamp_ns > stamps[-1]:
            stamps.append(stamp_ns)
        elif stamp_ns != stamps[-1]:
            i = bisect.bisect_left(stamps, stamp_ns)
            if i == len(stamps) or stamps[i] != stamp_ns:
                stamps.insert(i, stamp_ns)
        if len(stamps) > 2 * self.keep:
            self.dropped += len(stamps) - self.keep
            del stamps[:len(stamps) - self.keep]

    def _time(self, stamp_ns: int) -> int:
        k = self.dropped + bisect.bisect_right(self.stamps, stamp_ns) - 1
        return self.start_epoch_ns + max(k, 0) * self.period_ns

    def place(self, items: list, receipt_ns: int) -> list:
        held = self.held
        held.extend(items)
        if not self.stamps:
            return self.finish() if len(held) > self.hold else []
        newest = self.stamps[-1]
        if len(held) > self.hold:
            newest = max(item[0] for item in held)
        out, keep = [], []
        time_of = self._time
        for item in held:
            if item[0] <= newest:
                t = time_of(item[0])
                out.append((t, t, item))
            else:
                keep.append(item)
        self.held = keep
        return out

    def finish(self) -> list:
        out = [(t, t, item) for item in self.held for t in (self._time(item[0]),)]
        self.held = []
        return out


class Deadline:
    """Expires ``timeout_s`` of device time after the last :meth:`restart` (the awaited thing came).

    Realtime: wall-clock time. Lockstep: more than ``timeout_s · rate_hz`` samples (``clock.on_sample``)
    since the restart. Expired until the first restart: nothing has come yet.
    """

    def __init__(self, clock: Clock, timeout_s: float):
        self.clock = clock
        self.timeout_s = float(timeout_s)
        self.restarted = False
        self.start_ns = 0  # wall clock of the last restart
        self.start_samples = 0  # device samples at the last restart

    def restart(self) -> None:
        self.restarted = True
        self.start_ns = self.clock.now_ns()
        self.start_samples = self.clock.samples

    def expired(self) -> bool:
        return not self.restarted or self.clock._expired(self)


class Throttle:
    """``due()`` at most ``rate_hz`` times per second of device time (``rate_hz`` 0: never).

    Realtime: when ``1/rate_hz`` of wall-clock time passed since the last due call. Lockstep: on the
    first call and every ``round(clock_rate / rate_hz)``-th after it, each call being one sample, so
    what a throttled output holds is the same in every run.
    """

    def __init__(self, clock: Clock, rate_hz: float):
        self.clock = clock
        self.rate_hz = float(rate_hz)
        self.period_ns = int(1e9 / rate_hz) if rate_hz > 0 else 0
        self.calls = 0
        self.next_ns = 0  # realtime: wall clock of the next due call

    def due(self) -> bool:
        if not self.rate_hz:
            return False
        self.calls += 1
        return self.clock._due(self)


class Pacer:
    """The ticks of a device node. The node says what answers a tick; the clock says when the next one runs.

    Realtime: ``on_tick`` runs on a precise timer at ``rate_hz`` (absolute deadlines, no drift); answers
    are held by the node for the next tick. Lockstep: after a tick's output the node calls
    :meth:`wait_for` with the answers that end the tick (the stamp of the sample it published, or one
    key per brake); the next tick runs as soon as the last of them came (:meth:`answered`), however late
    (a wait longer than ``lockstep_timeout_s`` is said once, counted ``lockstep_long_waits``); without
    them only once the node said their publisher is gone (:meth:`peer_lost`: the tick, and each tick
    after it until an answer comes again, goes on after one period, counted ``lockstep_timeouts``). A
    tick that awaits nothing (a silent device: nothing was sent, so nothing comes back) lasts one period
    of wall-clock time.
    On simulated time (``Clock.simulated``) a tick lasts one period at least: an answered tick waits for the
    next period as a silent one does (waiting costs nothing there), so simulated time is device time and the
    graph's other timers (heartbeats, status, a moving wall) run on it; there a tick not answered within
    ``lockstep_timeout_s`` of simulated time goes on (counted ``lockstep_timeouts``): nothing else could
    end the wait, and simulated time does not depend on the machine.
    Call :meth:`start` when the graph starts (on_start), after the first sample went out.
    """

    def __init__(self, clock: Clock, on_tick: Callable[[], None]):
        self.clock = clock
        self.on_tick = on_tick
        self.awaiting: set | None = None  # None: not waiting (before the first tick's output, or stopped)
        self.since_ns = 0
        self.lost = False  # the answers' publisher is gone (peer_lost) and no answer has come since
        self.said = False  # this wait's length was said (lockstep_long_waits)

    def start(self) -> None:
        raise NotImplementedError

    def wait_for(self, answers: Iterable[Hashable]) -> None:
        """The tick's output went out; these answers end it (lockstep)."""

    def expects(self, answer: Hashable) -> bool:
        """True when ``answer`` is one the node should act on: realtime every one, lockstep the tick's own."""
        return True

    def answered(self, answer: Hashable) -> None:
        """An answer came (after the node acted on it); the tick's last one runs the next tick at once (lockstep)."""

    def peer_lost(self) -> None:
        """The publisher of this node's answers is gone (its connection dropped: ``Node.on_publisher_lost``):
        lockstep, the ticks go on without its answers until one comes again; realtime, nothing (the ticks
        never waited)."""

    def _tick(self) -> None:
        self.awaiting = None
        self.on_tick()


class RealtimePacer(Pacer):
    def start(self) -> None:
        self.clock.host.add_timer(self.clock.period_s, self._tick, precise=True)


class LockstepPacer(Pacer):
    def start(self) -> None:
        self.clock.host.add_timer(self.clock.period_s if self.clock.simulated else LOCKSTEP_CHECK_S, self._check)

    def wait_for(self, answers: Iterable[Hashable]) -> None:
        self.awaiting = set(answers)
        self.since_ns = self.clock.now_ns()
        self.said = False

    def expects(self, answer: Hashable) -> bool:
        return self.awaiting is not None and answer in self.awaiting

    def answered(self, answer: Hashable) -> None:
        if self.awaiting and answer in self.awaiting:
            self.lost = False
            self.awaiting.discard(answer)
            if not self.awaiting and not self.clock.simulated:
                self._tick()

    def peer_lost(self) -> None:
        self.lost = True

    def _check(self) -> None:
        if self.awaiting is None:
            return
        clock = self.clock
        waited_ns = clock.now_ns() - self.since_ns
        period_ns = round(clock.period_s * 1e9)  # the period as a timer counts it
        if not self.awaiting:  # a silent tick: nothing will answer it
            if waited_ns >= period_ns:
                self._tick()
        elif self.lost and waited_ns >= period_ns:  # nothing left to answer it
            clock.host.count("lockstep_timeouts")
            self._tick()
        elif waited_ns > clock.lockstep_timeout_s * 1e9:
            if clock.simulated:
                clock.host.count("lockstep_timeouts")
                self._tick()
            elif not self.said:
                self.said = True
                clock.host.count("lockstep_long_waits")
                clock.host.warn(f"lockstep: a tick waits for its answer for more than {clock.lockstep_timeout_s:g} s "
                                f"(a loaded or stopped peer; the run waits on)", key="lockstep_wait")


# ---------------------------------------------------------------------------------------------------------
# Stamps of another host. Every stamp of a graph is its host's CLOCK_MONOTONIC, which starts at that host's
# boot: a peer's stamps compared with our clock say nothing. An [[external]] peer declares how its stamps
# are taken (``clock`` in the launch file), and the receiving node translates them into its own clock before
# any handler sees the message, so every staleness check of the stack (is_stale, the brake's watchdog) judges
# them as local stamps:
#   same_host  the peer is on this host: its stamps are ours (the default; nothing is translated);
#   offset     stamps + the estimated offset of the peer's clock (PeerClockOffset below);
#   arrival    the local receive time replaces both stamps: a message is as fresh as its arrival.
PEER_CLOCKS = ("same_host", "offset", "arrival")
DEFAULT_OFFSET_WINDOW = 200
# A peer's clock does not jump: a sample that would move the offset down by more than this (a stamp from
# that far in the peer's future) is implausible, is not taken into the estimate, and its message is
# judged with the offset as it was (a stamp from the future: stale).
MAX_OFFSET_STEP_NS = 1_000_000_000


class PeerClockOffset:
    """The offset of a peer's clock from ours, ``min(receive_ns - stamp_ns)`` over the last ``window``
    messages (the smallest delay seen is the closest to the clocks' difference: transport delays only
    add), so that ``stamp_ns + offset_ns`` is a stamp on our clock, early by at most the transport's
    least delay. A sliding minimum: O(1) per message (amortised), ``window`` values at most.

    ``sample(receive_ns, stamp_ns)`` returns the offset to translate that message with; a sample that
    would lower the offset by more than ``max_step_ns`` is counted in ``implausible`` and not used.
    """

    def __init__(self, window: int = DEFAULT_OFFSET_WINDOW, max_step_ns: int = MAX_OFFSET_STEP_NS):
        if window < 1:
            raise ValueError(f"window: expected at least 1 message, got {window}")
        self.window = window
        self.max_step_ns = max_step_ns
        self._mins: list[tuple[int, int]] = []  # (index, delay): increasing delays, the window's minimum first
        self._head = 0
        self.count = 0
        self.implausible = 0
        self.offset_ns: int | None = None

    def sample(self, receive_ns: int, stamp_ns: int) -> int:
        delay = receive_ns - stamp_ns
        if self.offset_ns is not None and delay < self.offset_ns - self.max_step_ns:
            self.implausible += 1
            return self.offset_ns
        i = self.count
        self.count += 1
        mins = self._mins
        while len(mins) > self._head and mins[-1][1] >= delay:
            mins.pop()
        mins.append((i, delay))
        if mins[self._head][0] <= i - self.window:
            self._head += 1
        if self._head > 64 and self._head * 2 > len(mins):  # keep the list short
            del mins[:self._head]
            self._head = 0
        self.offset_ns = mins[self._head][1]
        return self.offset_ns


class PeerClock:
    """One [[external]] topic's stamps translated into this node's clock (see PEER_CLOCKS)."""

    def __init__(self, mode: str, window: int = DEFAULT_OFFSET_WINDOW):
        if mode not in PEER_CLOCKS:
            raise ValueError(f"clock: expected one of {list(PEER_CLOCKS)}, got {mode!r}")
        self.mode = mode
        self.offset = PeerClockOffset(window) if mode == "offset" else None

    def translate(self, msg: dict, receive_ns: int) -> None:
        """Rewrite ``msg``'s ``stamp_ns`` and ``source_stamp_ns`` into this host's clock, in place."""
        if self.mode == "arrival":
            msg["stamp_ns"] = msg["source_stamp_ns"] = receive_ns
        elif self.offset is not None:
            off = self.offset.sample(receive_ns, msg["stamp_ns"])
            msg["stamp_ns"] += off
            msg["source_stamp_ns"] += off
