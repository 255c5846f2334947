"""The graph's clock without nodes or sockets: deadlines, staleness, throttles and the pacer on both clocks,
the wall clock injected."""

import pytest

from passive_haptics.graph.clock import CLOCKS, LockstepClock, RealtimeClock, make_clock


class FakeTime:
    def __init__(self, t_ns=10**12):
        self.t_ns = t_ns

    def __call__(self):
        return self.t_ns

    def advance_s(self, s):
        self.t_ns += int(round(s * 1e9))


class Host:
    """What a clock asks of its node: timers it can fire by hand, counters."""

    def __init__(self):
        self.timers, self.counters, self.warnings = [], {}, []

    def add_timer(self, period_s, callback, precise=False, gated=True):
        self.timers.append((period_s, callback, precise, gated))

    def count(self, name, n=1):
        self.counters[name] = self.counters.get(name, 0) + n

    def warn(self, text, key=None):
        self.warnings.append(text)

    def fire(self):
        for _, callback, _, _ in self.timers:
            callback()


def clocks(kind, rate_hz=1000.0, lockstep_timeout_s=0.5):
    t, host = FakeTime(), Host()
    return make_clock(kind, rate_hz, lockstep_timeout_s, host=host, time_ns=t), t, host


def paced(kind="lockstep", simulated=False):
    """A started pacer (1 kHz, lockstep_timeout_s 0.5) and its ticks, wall clock and host."""
    t, host = FakeTime(), Host()
    clock = make_clock(kind, 1000.0, 0.5, host=host, time_ns=t, simulated=simulated)
    ticks = []
    pacer = clock.pacer(lambda: ticks.append(1))
    pacer.start()
    return pacer, ticks, t, host


def test_make_clock_names_and_rejects():
    assert [make_clock(k).name for k in CLOCKS] == ["realtime", "lockstep"]
    assert isinstance(make_clock("realtime"), RealtimeClock) and isinstance(make_clock("lockstep"), LockstepClock)
    assert make_clock("lockstep").emulated_only and not make_clock("realtime").emulated_only
    with pytest.raises(ValueError, match="unknown clock"):
        make_clock("simulated")
    with pytest.raises(ValueError, match="> 0 Hz"):
        make_clock("realtime", 0.0)


@pytest.mark.parametrize("kind", CLOCKS)
def test_a_deadline_is_expired_until_its_first_restart(kind):
    clock, _, _ = clocks(kind)
    d = clock.deadline(0.01)
    assert d.expired()
    d.restart()
    assert not d.expired()


def test_realtime_deadline_expires_on_wall_time_only():
    clock, t, _ = clocks("realtime")
    d = clock.deadline(0.01)
    d.restart()
    for _ in range(100):
        clock.on_sample()  # samples are no time on the realtime clock
    t.advance_s(0.01)
    assert not d.expired()  # exactly the timeout: not yet
    t.advance_s(1e-9)
    assert d.expired()
    d.restart()
    assert not d.expired()


def test_lockstep_deadline_expires_after_exactly_n_samples_whatever_the_wall_clock():
    clock, t, _ = clocks("lockstep")
    d = clock.deadline(0.01)  # 10 samples at 1 kHz
    d.restart()
    t.advance_s(60.0)  # a stalled machine: no device time
    for _ in range(10):
        clock.on_sample()
        assert not d.expired()
    clock.on_sample()  # the 11th: more than 10 ms of device time
    assert d.expired()
    d.restart()
    assert not d.expired()


def test_a_lockstep_deadline_never_expires_on_the_wall_clock():
    """An answer late on the wall clock is the machine's load: only samples expire a lockstep deadline (an
    ask of can_sensing's once expired it 0.5 s after a brake frame, so a stalled emulator changed the run)."""
    clock, t, _ = clocks("lockstep", lockstep_timeout_s=0.5)
    d = clock.deadline(0.005)
    d.restart()
    t.advance_s(3600.0)
    assert not d.expired() and not hasattr(d, "asked")
    for _ in range(6):
        clock.on_sample()
    assert d.expired()


@pytest.mark.parametrize("simulated", [False, True])
def test_only_a_lockstep_clock_of_processes_waits_for_a_message_on_its_way_as_long_as_it_takes(simulated):
    import math

    rt = make_clock("realtime", simulated=simulated)
    ls = make_clock("lockstep", simulated=simulated)
    assert rt.answer_wait_s(0.002) == 0.002
    assert ls.answer_wait_s(0.002) == (0.002 if simulated else math.inf)  # in one process nothing comes meanwhile
    assert ls.waits_for_graph and not rt.waits_for_graph


def test_staleness():
    rt, t, _ = clocks("realtime")
    stamp = t()
    t.advance_s(0.005)
    assert not rt.is_stale(stamp, 0.005)
    t.advance_s(1e-9)
    assert rt.is_stale(stamp, 0.005)
    ls, t, _ = clocks("lockstep")
    stamp = t()
    t.advance_s(100.0)
    assert not ls.is_stale(stamp, 0.005)  # the device waited: no device time passed
    assert not ls.is_stale(0, 0.0)


def test_lockstep_throttle_counts_calls():
    clock, t, _ = clocks("lockstep", rate_hz=1000.0)
    th = clock.throttle(100.0)
    due = [k for k in range(35) if th.due()]
    assert due == [0, 10, 20, 30]  # by samples, not by the wall clock (which stands still here)
    assert not any(clock.throttle(0.0).due() for _ in range(5))


def test_realtime_throttle_on_wall_time():
    clock, t, _ = clocks("realtime")
    th = clock.throttle(50.0)
    assert th.due() and not th.due()
    t.advance_s(0.0199)
    assert not th.due()
    t.advance_s(0.0002)
    assert th.due() and not th.due()


def test_realtime_pacer_ticks_on_a_precise_timer_and_takes_every_answer():
    clock, t, host = clocks("realtime", rate_hz=500.0)
    ticks = []
    pacer = clock.pacer(lambda: ticks.append(t()))
    pacer.start()
    assert [(p, precise) for p, _, precise, _ in host.timers] == [(1 / 500.0, True)]
    pacer.wait_for([123])
    assert pacer.expects(999) and pacer.expects(123)  # realtime: the node holds the newest answer
    pacer.answered(123)
    assert ticks == []  # answers never tick: the timer does
    host.fire()
    assert len(ticks) == 1


def test_lockstep_pacer_ticks_on_the_last_answer():
    clock, t, host = clocks("lockstep")
    ticks = []
    pacer = clock.pacer(lambda: ticks.append(1))
    pacer.wait_for(range(2))  # one answer per brake
    pacer.start()
    assert not pacer.expects(5) and pacer.expects(0)
    pacer.answered(5)  # not awaited
    pacer.answered(0)
    assert ticks == []
    pacer.answered(1)
    assert ticks == [1] and pacer.awaiting is None
    pacer.answered(1)  # not waiting: nothing
    assert ticks == [1] and not pacer.expects(1)


def test_lockstep_pacer_waits_for_its_answer_however_late_and_says_so_once():
    pacer, ticks, t, host = paced()
    pacer.wait_for([42])
    t.advance_s(0.5)
    host.fire()
    assert host.counters == {} and host.warnings == []
    for _ in range(100):  # a peer stopped for a minute: the tick waits on (it went on after 0.5 s before)
        t.advance_s(0.6)
        host.fire()
    assert ticks == [] and host.counters == {"lockstep_long_waits": 1} and len(host.warnings) == 1
    pacer.answered(42)
    assert ticks == [1] and host.counters == {"lockstep_long_waits": 1}


def test_lockstep_pacer_goes_on_without_the_answers_of_a_lost_peer_until_one_comes():
    pacer, ticks, t, host = paced()
    pacer.wait_for([1])
    pacer.peer_lost()
    t.advance_s(0.0009)
    host.fire()
    assert ticks == []  # a tick lasts one period at least
    t.advance_s(0.0001)
    host.fire()
    assert ticks == [1] and host.counters == {"lockstep_timeouts": 1}
    pacer.wait_for([2])
    t.advance_s(0.001)
    host.fire()
    assert ticks == [1, 1] and host.counters == {"lockstep_timeouts": 2}
    pacer.wait_for([3])
    pacer.answered(3)  # it is back (a respawned peer): the waits are whole again
    pacer.wait_for([4])
    t.advance_s(0.1)
    host.fire()
    assert ticks == [1, 1, 1] and host.counters == {"lockstep_timeouts": 2}


def test_a_lost_peer_changes_nothing_on_the_realtime_clock():
    pacer, _, _, host = paced("realtime")
    pacer.wait_for([1])
    pacer.peer_lost()
    assert pacer.expects(1) and host.counters == {}


def test_on_simulated_time_an_unanswered_lockstep_tick_goes_on_after_the_timeout():
    """In one process a wait is on simulated time, the same in every run: there the timeout ends it."""
    pacer, ticks, t, host = paced(simulated=True)
    pacer.wait_for([42])
    t.advance_s(0.5)
    host.fire()
    assert ticks == []
    t.advance_s(0.001)
    host.fire()
    assert ticks == [1] and host.counters == {"lockstep_timeouts": 1}


def test_lockstep_silent_tick_lasts_one_period_uncounted():
    clock, t, host = clocks("lockstep", rate_hz=1000.0)
    ticks = []
    pacer = clock.pacer(lambda: ticks.append(1))
    pacer.start()
    pacer.wait_for(())  # nothing sent, nothing answers
    pacer.answered(0)
    t.advance_s(0.0009)
    host.fire()
    assert ticks == []
    t.advance_s(0.0001)
    host.fire()
    assert ticks == [1] and host.counters == {}


def test_supervision_runs_on_the_realtime_clock_only():
    rt, _, host = clocks("realtime")
    rt.supervise(0.002, lambda: None)
    assert [(p, gated) for p, _, _, gated in host.timers] == [(0.002, False)]  # from the first moment
    ls, _, host = clocks("lockstep")
    ls.supervise(0.002, lambda: None)
    assert host.timers == []


@pytest.mark.parametrize("kind", CLOCKS)
def test_a_stamp_from_the_future_is_stale_on_both_clocks(kind):
    """A stamp later than now beyond the tolerance is invalid, never fresh (an injected 2⁶³−1 was fresh before)."""
    from passive_haptics.graph.clock import FUTURE_TOLERANCE_NS

    clock, t, _ = clocks(kind)
    now = t()
    assert clock.is_stale(2**63 - 1, 0.005) and clock.is_future(2**63 - 1)
    assert clock.is_stale(now + FUTURE_TOLERANCE_NS + 1, 10.0)
    assert not clock.is_stale(now + FUTURE_TOLERANCE_NS, 10.0) and not clock.is_future(now + FUTURE_TOLERANCE_NS)
    assert not clock.is_stale(now, 0.005) and not clock.is_future(now - 10**9)


def test_device_time_is_wall_time_realtime_and_samples_lockstep():
    rt, t, _ = clocks("realtime")
    before = rt.device_time_s()
    t.advance_s(0.25)
    assert rt.device_time_s() - before == pytest.approx(0.25)
    ls, t, _ = clocks("lockstep", rate_hz=1000.0)
    t.advance_s(100.0)
    assert ls.device_time_s() == 0.0
    for _ in range(30):
        ls.on_sample()
    assert ls.device_time_s() == pytest.approx(0.030)


def test_sample_timeline_places_messages_on_the_experiments_time():
    from passive_haptics.graph.clock import SampleTimeline

    tl = make_clock("lockstep", rate_hz=1000.0).timeline(epoch_offset_ns=10**18, start_epoch_ns=5 * 10**18)
    assert isinstance(tl, SampleTimeline) and tl.clock == "simulated"
    # a message before the first sample waits; the samples (wall-clock stamps 7 ms apart: a slow machine)
    # each count one period; a message read before the sample it followed is held until a later sample
    assert tl.place([(100, "event")], 0) == []
    for _k, stamp in enumerate((1000, 8000, 15000)):
        tl.sample(stamp)
    placed = tl.place([(1000, "js0"), (8500, "cmd1"), (15000, "js2"), (15500, "cmd2")], 0)
    assert [(t - 5 * 10**18, item[1]) for t, pub, item in placed] == [(0, "event"), (0, "js0"), (10**6, "cmd1"),
                                                                       (2 * 10**6, "js2")]
    assert all(t == pub for t, pub, _ in placed)  # both MCAP times on the one clock
    assert tl.place([], 0) == []  # cmd2 still waits: its sample's successor may come later
    tl.sample(22000)
    assert [(t - 5 * 10**18, item[1]) for t, _, item in tl.place([], 0)] == [(2 * 10**6, "cmd2")]
    tl.place([(30000, "last")], 0)
    assert [(t - 5 * 10**18, item[1]) for t, _, item in tl.finish()] == [(3 * 10**6, "last")]


def test_receipt_timeline_puts_receipt_and_stamp_on_the_epoch():
    tl = make_clock("realtime").timeline(epoch_offset_ns=1000, start_epoch_ns=0)
    assert tl.clock == "epoch" and tl.place([(50, "m")], 70) == [(1070, 1050, (50, "m"))]
