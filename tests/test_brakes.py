"""Brake calibration and the watchdog as pure classes, on both clocks with an injected wall clock."""

import math

import pytest

from passive_haptics.device.brakes import BrakeCalibration, StateRing, Watchdog, lookup_tables, torque_to_current
from passive_haptics.errors import KeyedError
from passive_haptics.graph.clock import make_clock


# -- calibration ----------------------------------------------------------------------------------
def cal(**kw):
    args = dict(joints=2, gain_N_m_A=[1.0, 0.5], offset_A=[0.1, 0.0], max_current_A=[2.0, 2.0],
                max_torque_N_m=[2.0, 2.0], stick_velocity_rad_s=0.02)
    args.update(kw)
    return BrakeCalibration.of(**args)


def test_linear_with_offset_and_zero_torque_is_zero_current():
    assert torque_to_current(0.5, 1.0, 0.1, 2.0) == pytest.approx(0.6)
    assert torque_to_current(-0.5, 0.5, 0.0, 2.0) == pytest.approx(1.0)  # the magnitude
    assert torque_to_current(0.0, 1.0, 0.1, 2.0) == 0.0  # no remanence offset without a command


def test_saturation():
    assert torque_to_current(10.0, 1.0, 0.1, 2.0) == 2.0
    assert cal(max_torque_N_m=[50.0, 50.0]).currents([10.0, 0.0], [0.0, 0.0]).current_A == [2.0, 0.0]


def test_shared_and_per_brake_tables():
    shared = cal(lut_torque_N_m=[0.0, 1.0, 2.0], lut_current_A=[0.0, 0.2, 1.0])
    assert shared.currents([1.5, -0.5], [0.0, 0.0]).current_A == pytest.approx([0.6, 0.1])
    per = cal(lut_torque_N_m=[[0.0, 1.0, 2.0], []], lut_current_A=[[0.0, 0.2, 1.0], []])
    assert per.currents([1.5, -0.5], [0.0, 0.0]).current_A == pytest.approx([0.6, 1.0])  # brake 1 linear


def test_sign_limit_with_a_moving_joint():
    c = cal()
    out = c.currents([0.5, 0.5], [0.5, -0.5])  # brake 0 would push along its joint's motion
    assert out.current_A[0] == 0.0 and out.current_A[1] > 0 and out.sign_limited == 1
    inside = c.currents([0.5, 0.5], [0.01, 0.0])  # inside the stick band: holding, not pushing
    assert inside.current_A[0] > 0 and inside.sign_limited == 0


def test_magnitude_limit():
    out = cal(max_torque_N_m=[1.0, 1.0]).currents([1.5, -3.0], [0.0, 0.0])
    assert out.torque_limited == 2 and out.current_A == pytest.approx([1.1, 2.0])


@pytest.mark.parametrize("kw, key, fragment", [
    ({"gain_N_m_A": [1.0]}, "gain_N_m_A", "expected 2 values (joints = 2), got 1"),
    ({"max_torque_N_m": [1.0, 1.0, 1.0]}, "max_torque_N_m", "expected 2 values"),
    ({"gain_N_m_A": [1.0, 0.0]}, "gain_N_m_A", "every gain must be > 0"),
    ({"lut_torque_N_m": [[0.0, 1.0], [0.0]], "lut_current_A": [[0.0, 1.0], [0.0, 1.0]]}, "lut_torque_N_m", "brake 1"),
    ({"lut_torque_N_m": [[0.0, 1.0]], "lut_current_A": [[0.0, 1.0]]}, "lut_torque_N_m", "list of 2 lists"),
    ({"lut_torque_N_m": [0.0, 2.0, 1.0], "lut_current_A": [0.0, 1.0, 2.0]}, "lut_torque_N_m", "must increase"),
    ({"lut_torque_N_m": [0.0, -1.0], "lut_current_A": [0.0, 1.0]}, "lut_torque_N_m", "finite numbers ≥ 0"),
])
def test_calibration_mistakes_name_their_argument(kw, key, fragment):
    with pytest.raises(KeyedError) as exc:
        cal(**kw)
    assert exc.value.key == key and fragment in exc.value.reason


def test_lookup_tables_shape():
    assert lookup_tables(2, [], []) == [([], []), ([], [])]


# -- the watchdog --------------------------------------------------------------------------------
class FakeTime:
    def __init__(self):
        self.t_ns = 10**12

    def __call__(self):
        return self.t_ns

    def advance_s(self, s):
        self.t_ns += int(round(s * 1e9))


def watchdog(kind, drivers=0, driver_timeout_s=0.0):
    t = FakeTime()
    clock = make_clock(kind, 1000.0, time_ns=t)
    return Watchdog(clock, 0.01, 0.01, drivers=drivers, driver_status_timeout_s=driver_timeout_s), t


def engage(wd, t):
    assert wd.state(True) is None
    assert wd.command(t()) is None
    wd.engage()
    assert not wd.released and wd.reason == "ok"


def test_nothing_commanded_yet_is_released():
    wd, _ = watchdog("realtime")
    assert wd.released and wd.reason == "command_timeout" and not wd.commanded and wd.check() is None


def test_realtime_command_timeout():
    wd, t = watchdog("realtime")
    engage(wd, t)
    t.advance_s(0.009)
    wd.state(True)
    assert wd.check() is None
    t.advance_s(0.002)
    assert wd.check() == "command_timeout"
    assert wd.release("command_timeout") and not wd.release("command_timeout")  # a new reason once


def test_realtime_stale_state():
    wd, t = watchdog("realtime")
    engage(wd, t)
    for _ in range(2):
        t.advance_s(0.004)
        wd.state(False)  # invalid states do not keep the stale-state watchdog quiet
        assert wd.command(t()) is None  # commands keep coming
    t.advance_s(0.004)
    assert wd.check() == "stale_state"
    assert wd.command(t()) == "stale_state"  # no fresh state: a command is refused
    wd.state(True)
    assert wd.command(t() - 20_000_000) == "stale_state"  # a command from an old state
    assert wd.command(t()) is None


def test_lockstep_counts_every_state_and_trips_on_the_eleventh():
    wd, t = watchdog("lockstep")
    engage(wd, t)
    t.advance_s(30.0)  # a stalled machine: no device time, nothing stale
    assert wd.check() is None and wd.command(t() - 10**10) is None
    wd.engage()
    for _ in range(10):
        assert wd.state(False) is None  # valid or not, each state is a sample
    assert wd.state(True) == "command_timeout"  # answering the state that tripped it
    wd.release("command_timeout")
    assert wd.state(True) is None  # released: nothing more to trip (no repeats)
    assert wd.command(t()) is None  # a command counts from zero again


def test_driver_lost_and_regained():
    wd, t = watchdog("realtime", drivers=2, driver_timeout_s=0.05)
    assert wd.check_drivers() is None  # not watched before the first command
    wd.driver_status(0)
    wd.driver_status(1)
    engage(wd, t)
    assert wd.check_drivers() is None
    t.advance_s(0.03)
    wd.driver_status(0)
    t.advance_s(0.03)
    assert wd.check_drivers() == "driver_lost" and wd.lost == [1]
    assert wd.check_drivers() is None  # reported once
    assert wd.command(t()) == "driver_lost"  # no command applies while it is silent
    wd.driver_status(1)
    wd.driver_status(0)
    assert wd.check_drivers() is None and not wd.driver_lost
    wd.state(True)
    assert wd.command(t()) is None


def test_a_driver_that_never_reports_gets_a_grace_period():
    wd, t = watchdog("realtime", drivers=2, driver_timeout_s=0.05)
    wd.driver_status(0)
    engage(wd, t)
    assert wd.check_drivers() is None  # the grace starts at the first look after the first command
    t.advance_s(0.4)
    wd.driver_status(0)
    assert wd.check_drivers() is None
    t.advance_s(0.11)
    wd.driver_status(0)
    assert wd.check_drivers() == "driver_lost" and wd.lost == [1]


# -- future stamps and the latch ------------------------------------------------------------------
@pytest.mark.parametrize("kind", ["realtime", "lockstep"])
def test_a_command_from_a_future_stamp_is_refused_on_both_clocks(kind):
    wd, t = watchdog(kind)
    engage(wd, t)
    assert wd.command(2**63 - 1) == "future_stamp"
    assert wd.command(t() + 5_000_000) == "future_stamp"  # 5 ms ahead: beyond the 1 ms tolerance
    assert wd.command(t()) is None


def test_a_latched_release_refuses_every_later_command():
    wd, t = watchdog("realtime")
    engage(wd, t)
    assert wd.latch("brake_fault") and wd.released and wd.reason == "brake_fault"
    wd.state(True)
    assert wd.command(t()) == "brake_fault"
    assert not wd.latch("active_power") and wd.reason == "brake_fault"  # the first latched reason stays


# -- brake supervision -----------------------------------------------------------------------------
from passive_haptics.can import BrakeFault  # noqa: E402
from passive_haptics.device.brakes import DRIVER_TIMEOUT_BIT, BrakeSupervisor  # noqa: E402


def supervisor():
    return BrakeSupervisor(2, tolerance_A=0.1, settle_s=0.05)


def test_driver_timeout_bit_is_the_codecs():
    assert DRIVER_TIMEOUT_BIT == int(BrakeFault.COMMAND_TIMEOUT)


def test_current_while_commanding_zero_is_an_excess_that_stops():
    s = supervisor()
    for k in range(100):
        s.commanded(k * 0.001, [0.0, 0.0])
    assert s.report(0.1, 1, 0.05, 0) is None  # noise within the tolerance
    f = s.report(0.1, 0, 1.6, 0)  # the red-team case: 1.6 A measured, 0 A commanded
    assert f.fault == "current_excess" and f.stops and f.brake == 0 and f.commanded_high_A == 0.0


def test_a_lagging_current_after_a_release_is_no_fault_within_the_settle_window():
    s = supervisor()
    s.commanded(0.0, [2.0, 0.0])
    s.commanded(0.1, [0.0, 0.0])  # released at 100 ms: the coil current decays with τ = 10 ms
    assert s.report(0.12, 0, 2.0 * 0.135, 0) is None  # 20 ms later 0.27 A: still in the window
    assert s.report(0.149, 0, 0.05, 0) is None
    f = s.report(0.151, 0, 0.5, 0)  # 51 ms after the release 0.5 A: nothing commanded it
    assert f.fault == "current_excess"


def test_any_fault_bit_but_the_drivers_timeout_is_a_driver_fault():
    s = supervisor()
    s.commanded(0.0, [0.0, 0.0])
    f = s.report(0.01, 1, 0.0, int(BrakeFault.BAD_COUNTER))
    assert f.fault == "driver_fault" and f.stops and f.fault_bits == 0x20
    assert s.report(0.01, 0, 0.0, int(BrakeFault.COMMAND_TIMEOUT)) is None and s.driver_timeouts == 1
    assert s.report(0.01, 0, 0.0, int(BrakeFault.COMMAND_TIMEOUT | BrakeFault.OPEN_COIL)).fault == "driver_fault"


def test_a_deficit_is_reported_once_and_does_not_stop():
    s = supervisor()
    s.commanded(0.0, [1.0, 1.0])
    assert s.report(0.06, 0, 0.95, 0) is None
    f = s.report(0.07, 0, 0.2, 0)
    assert f.fault == "current_deficit" and not f.stops
    assert s.report(0.08, 0, 0.2, 0) is None  # once, when it starts
    assert s.report(0.09, 0, 1.0, 0) is None and s.report(0.10, 0, 0.2, 0).fault == "current_deficit"
    assert s.report(0.11, 1, 0.0, int(BrakeFault.COMMAND_TIMEOUT)) is None  # the driver said why


def test_history_stays_bounded_without_reports():
    s = supervisor()
    for k in range(10_000):
        s.commanded(k * 0.001, [float(k % 7), 0.0])
    assert len(s.history[0]) <= 52 and s.envelope(0, 9.999) == (0.0, 6.0)


# -- the passivity monitor -------------------------------------------------------------------------
from passive_haptics.device.brakes import PassivityMonitor, velocity_noise_bound_rad_s  # noqa: E402


def test_velocity_noise_bound_from_the_encoder_and_the_filter():
    assert velocity_noise_bound_rad_s(10000, math.inf, 1000.0) == pytest.approx(2 * math.pi / 10000 * 1000)
    assert velocity_noise_bound_rad_s(10000, 50.0, 1000.0) == pytest.approx(0.1694, abs=1e-4)


def test_the_bound_holds_for_the_sensings_estimator_on_a_quantised_ramp():
    """The estimator of the simulated sensing, fed quantised angles of a smooth motion: its error after the
    filter's transient stays within α·Δ/T."""
    import numpy as np

    from passive_haptics.device.sensors import Encoder, VelocityEstimator

    enc, est = Encoder(10000), VelocityEstimator(1, 50.0)
    bound = velocity_noise_bound_rad_s(10000, 50.0, 1000.0)
    t = np.arange(3000) * 1e-3
    q = 0.3 * np.sin(2 * np.pi * 0.5 * t) + 0.05 * t
    quantised = [est.update([enc.angle(qk)], 1e-3)[0] for qk in q]
    ref = VelocityEstimator(1, 50.0)  # the same filter on the exact angles: the difference is the quantisation's
    exact = [ref.update([qk], 1e-3)[0] for qk in q]
    diff = np.abs(np.array(quantised) - np.array(exact))[10:]
    assert diff.max() <= bound + 1e-12 and diff.max() > 0.3 * bound


def test_a_torque_along_the_motion_for_three_states_is_the_alarm():
    m = PassivityMonitor(velocity_noise_rad_s=0.17, stick_velocity_rad_s=0.02, ticks=3)
    m.applied([0.5, -0.5])
    assert m.state([-1.0, 1.0]) is None  # opposing the motion: dissipating
    assert m.state([0.1, 0.0]) is None  # along it but inside the noise: 0.05 W ≤ 1.0 × 0.17
    assert m.state([1.0, 0.0]) is None and m.state([1.0, 0.0]) is None  # a reversal the next command answers
    power, allowed = m.state([1.0, 0.0])  # the third in a row
    assert power == pytest.approx(0.5) and allowed == pytest.approx(0.17)
    assert m.state([1.0, 0.0]) is None  # reported once per episode
    m.applied([0.0, 0.0])
    assert m.state([5.0, 5.0]) is None and m.above == 0  # released: nothing to push with
    assert m.power_max_W == pytest.approx(0.5)


# -- the sign limit's state: the one the command was computed from ------------------------------------
def test_state_ring_gives_the_source_state_not_the_newest():
    ring = StateRing()
    ring.add(1_000, [0.5, 0.0])
    ring.add(2_000, [-0.5, 0.0])  # a newer state overtook the command computed from the first
    assert ring.velocity_for(1_000) == [0.5, 0.0]
    assert ring.velocity_for(2_000) == [-0.5, 0.0]


def test_state_ring_without_the_source_takes_the_newest_valid_state_no_older_than_it():
    ring = StateRing()
    ring.add(1_000, [0.1])
    ring.add(2_000, None)  # the source, invalid: its velocity is not trusted
    ring.add(3_000, [0.3])
    ring.add(4_000, [0.4])
    ring.add(5_000, None)
    assert ring.velocity_for(2_000) == [0.4]
    assert ring.velocity_for(1_500) == [0.4]  # a source never seen (dropped), older than what is here
    assert ring.arrived(5_000) and ring.velocity_for(5_000) is None  # nothing valid as new: released


def test_state_ring_source_not_come_yet():
    ring = StateRing()
    assert not ring.arrived(1_000) and ring.velocity_for(1_000) is None  # empty
    ring.add(1_000, [0.1])
    assert not ring.arrived(2_000) and ring.velocity_for(2_000) is None  # the older state is no judge
    ring.add(2_000, [0.2])
    assert ring.arrived(2_000) and ring.velocity_for(2_000) == [0.2]


def test_state_ring_is_bounded():
    ring = StateRing(size=3)
    for k in range(1, 6):
        ring.add(k, [float(k)])
    assert len(ring.states) == 3
    assert ring.velocity_for(1) == [5.0]  # the source fell out: the newest state decides
    with pytest.raises(KeyedError) as exc:
        StateRing(size=0)
    assert exc.value.key == "size"


def test_state_ring_holds_64_states_by_default_and_at_least_one():
    """The default ring keeps the last 64 states (the 65th pushes the first out: its source is then judged
    by the newest state); a ring of one is allowed, of none refused with its key and size."""
    ring = StateRing()
    for k in range(65):
        ring.add(1_000 * (k + 1), [float(k)])
    assert ring.velocity_for(1_000) == [64.0] and ring.velocity_for(2_000) == [1.0]
    one = StateRing(1)
    one.add(1_000, [0.5])
    assert one.velocity_for(1_000) == [0.5]
    with pytest.raises(KeyedError) as err:
        StateRing(0)
    assert err.value.key == "size" and "got 0" in str(err.value)
