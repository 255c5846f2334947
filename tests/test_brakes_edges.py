"""The brake limits, watchdog and supervisor at their edges: ties, bounds, counts and full findings
(`make mutate` found each of these untested: a flipped comparison or a lost count passed the suite)."""

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from passive_haptics.device.brakes import (DRIVER_TIMEOUT_BIT, BrakeCalibration, BrakeFinding, BrakeSupervisor,
                                           PassivityMonitor, Watchdog, lookup_tables, velocity_noise_bound_rad_s)
from passive_haptics.errors import KeyedError
from passive_haptics.graph.clock import make_clock
from test_brakes import FakeTime, cal, engage, watchdog


# -- calibration: the sign limit's band edge and the magnitude limit's tie ---------------------------------
def test_the_stick_band_edge_is_outside_the_band():
    """|θ̇| = δ is motion (Eqs. 3-4): a torque along it is zeroed; just inside the band it holds."""
    c = cal(stick_velocity_rad_s=0.25)
    edge = c.currents([0.5, -0.5], [0.25, -0.25])
    assert edge.current_A == [0.0, 0.0] and edge.sign_limited == 2 and edge.torque_N_m == [0.0, 0.0]
    inside = c.currents([0.5, -0.5], [0.125, -0.125])
    assert inside.sign_limited == 0 and inside.torque_N_m == [0.5, -0.5] and min(inside.current_A) > 0


def test_a_joint_at_rest_is_braked_whatever_the_sign_with_no_stick_band():
    c = cal(stick_velocity_rad_s=0.0)
    out = c.currents([0.5, -0.5], [0.0, 0.0])  # τ·θ̇ = 0: nothing is pushed along a motion
    assert out.sign_limited == 0 and out.torque_N_m == [0.5, -0.5] and out.current_A == pytest.approx([0.6, 1.0])
    against = c.currents([0.5, -0.5], [-1.0, 1.0])  # against the motion: the brake's job
    assert against.sign_limited == 0 and against.torque_N_m == [0.5, -0.5]


def test_a_torque_at_the_limit_is_not_limited_and_beyond_it_is_clipped_with_its_sign():
    c = cal(max_torque_N_m=[1.0, 1.0])
    tie = c.currents([1.0, -1.0], [0.0, 0.0])
    assert tie.torque_limited == 0 and tie.torque_N_m == [1.0, -1.0]
    beyond = c.currents([-1.5, 3.0], [0.0, 0.0])
    assert beyond.torque_limited == 2 and beyond.torque_N_m == [-1.0, 1.0]
    assert beyond.current_A == pytest.approx([1.1, 2.0])


@given(st.lists(st.floats(-5, 5), min_size=2, max_size=2), st.lists(st.floats(-2, 2), min_size=2, max_size=2))
def test_no_current_ever_stands_for_a_torque_along_the_motion(tau, qdot):
    c = cal(stick_velocity_rad_s=0.02)
    out = c.currents(tau, qdot)
    for t, v, i, limit in zip(out.torque_N_m, qdot, out.current_A, c.max_torque_N_m):
        assert not (t * v > 0.0 and abs(v) >= 0.02) and abs(t) <= limit
        assert (i == 0.0) == (t == 0.0)
    assert out.sign_limited == sum(1 for t, v in zip(tau, qdot) if t * v > 0.0 and abs(v) >= 0.02)


# -- the watchdog: command age, drivers before the first command, an index out of range ---------------------
def test_the_command_age_is_seconds_since_the_last_command():
    wd, t = watchdog("realtime")
    assert wd.command_age_s() == 1e9  # no command yet
    engage(wd, t)
    t.advance_s(0.25)
    assert wd.command_age_s() == 0.25


def test_drivers_are_not_watched_before_the_first_command():
    wd, t = watchdog("realtime", drivers=2, driver_timeout_s=0.02)
    for _ in range(3):
        t.advance_s(1.0)  # far past every timeout and the grace period, but nothing commanded
        assert wd.check_drivers() is None and wd.driver_lost is False and wd.lost == []
    engage(wd, t)  # the grace period starts with the first look after a command, not before it
    assert wd.check_drivers() is None
    t.advance_s(0.19)
    assert wd.check_drivers() is None
    t.advance_s(0.02)  # 10 timeouts of 20 ms after it
    assert wd.check_drivers() == "driver_lost" and wd.lost == [0, 1]


@pytest.mark.parametrize("kw", [dict(driver_status_timeout_s=0.02), dict(drivers=2), dict(drivers=2, driver_status_timeout_s=0.0)])
def test_drivers_are_supervised_only_with_a_count_and_a_timeout(kw):
    t = FakeTime()
    wd = Watchdog(make_clock("realtime", 1000.0, time_ns=t), 10.0, 10.0, **kw)
    assert wd.drivers_due == []
    engage(wd, t)
    t.advance_s(5.0)
    assert wd.check_drivers() is None and not wd.driver_lost


def test_a_command_before_any_state_is_from_no_fresh_state():
    wd, t = watchdog("realtime")
    assert wd.command(t()) == "stale_state"


def test_a_driver_regained_clears_the_loss_to_false():
    wd, t = watchdog("realtime", drivers=1, driver_timeout_s=0.02)
    wd.driver_status(0)
    engage(wd, t)
    t.advance_s(0.03)
    assert wd.check_drivers() == "driver_lost" and wd.driver_lost is True
    wd.driver_status(0)
    assert wd.check_drivers() is None and wd.driver_lost is False


def test_a_status_from_a_driver_not_supervised_is_ignored():
    wd, _ = watchdog("realtime", drivers=2, driver_timeout_s=0.02)
    wd.driver_status(2)  # one past the last board
    wd.driver_status(7)
    assert wd.reported == [False, False]


# -- the supervisor: ties at the tolerance, counts, the whole finding ----------------------------------
def supervisor():
    s = BrakeSupervisor(2, tolerance_A=0.25, settle_s=0.05)
    s.commanded(0.0, [1.0, 1.0])
    return s


def test_a_current_exactly_at_the_tolerance_is_no_fault():
    s = supervisor()  # 0.25 A and 1.0 A: the sums are exact in binary
    assert s.report(0.1, 0, 1.25, 0) is None  # high + tolerance: not above
    assert s.report(0.1, 1, 0.75, 0) is None  # low − tolerance: not below
    assert s.report(0.1, 0, 1.5, 0) == BrakeFinding(0, "current_excess", 1.5, 1.0, 1.0, 0)
    assert s.report(0.1, 1, 0.5, 0) == BrakeFinding(1, "current_deficit", 0.5, 1.0, 1.0, 0)


def test_a_driver_fault_finding_carries_the_envelope_and_the_bits():
    s = supervisor()
    s.commanded(0.08, [0.5, 1.0])
    bits = 0x20 | DRIVER_TIMEOUT_BIT
    assert s.report(0.1, 0, 0.7, bits) == BrakeFinding(0, "driver_fault", 0.7, 0.5, 1.0, bits)
    assert s.report(0.2, 0, 0.5, 0x20) == BrakeFinding(0, "driver_fault", 0.5, 0.5, 0.5, 0x20)


def test_every_driver_timeout_is_counted():
    s = supervisor()
    for k in range(3):
        assert s.report(0.1 + k * 0.001, 1, 1.0, DRIVER_TIMEOUT_BIT) is None
    assert s.driver_timeouts == 3


# -- the velocity noise bound -------------------------------------------------------------------------
def test_without_a_filter_the_bound_is_one_count_per_period():
    assert velocity_noise_bound_rad_s(1000, math.inf, 500.0) == pytest.approx(2 * math.pi / 1000 * 500.0)
    assert velocity_noise_bound_rad_s(1000, 50.0, 1000.0) == pytest.approx(
        (1 - math.exp(-2 * math.pi * 50.0 / 1000.0)) * 2 * math.pi / 1000 * 1000.0)


# -- calibration checks: each argument named, the tables' own mistakes --------------------------------
def test_the_stick_band_defaults_to_none():
    c = BrakeCalibration.of(1, [1.0], [0.0], [2.0], [2.0])
    assert c.stick_velocity_rad_s == 0.0
    assert c.currents([0.5], [1e-6]).sign_limited == 1  # any motion along the torque: zeroed


@pytest.mark.parametrize("name", ["gain_N_m_A", "offset_A", "max_current_A", "max_torque_N_m"])
def test_a_wrong_count_names_its_argument(name):
    with pytest.raises(KeyedError) as info:
        cal(**{name: [1.0]})
    assert info.value.key == name and info.value.reason == "expected 2 values (joints = 2), got 1"


def test_the_gain_and_table_texts():
    with pytest.raises(KeyedError) as info:
        cal(gain_N_m_A=[1.0, -1.0])
    assert info.value.reason == "every gain must be > 0 N·m/A"
    with pytest.raises(KeyedError) as info:
        lookup_tables(2, [0.0, 1.0, 1.0], [0.0, 1.0, 2.0])  # a repeated torque: not increasing
    assert info.value.reason == "must increase and have as many entries as lut_current_A"
    with pytest.raises(KeyedError) as info:
        lookup_tables(2, [0.0, -1.0], [0.0, 1.0])
    assert info.value.reason == "torques and currents must be finite numbers ≥ 0"


@pytest.mark.parametrize("torques, currents", [
    ([[0.0, 1.0]], [[0.0, 1.0], [0.0, 1.0]]),  # one list of torques for two brakes
    ([[0.0, 1.0], [0.0, 1.0]], [[0.0, 1.0]]),
    ([[0.0, 1.0], [0.0, 1.0]], [[0.0, 1.0], 1.0]),  # a number where a brake's list belongs
])
def test_per_brake_tables_need_a_list_per_brake_in_both(torques, currents):
    with pytest.raises(KeyedError) as info:
        lookup_tables(2, torques, currents)
    assert info.value.key == "lut_torque_N_m" and "per-brake tables need a list of 2 lists" in info.value.reason


# -- supervisor: the window's edge, a deficit from the start --------------------------------------------
def test_a_change_exactly_at_the_windows_start_is_the_value_in_force():
    s = BrakeSupervisor(1, tolerance_A=0.25, settle_s=0.0625)  # binary-exact times
    s.commanded(0.0, [1.0])
    s.commanded(0.0625, [2.0])
    assert s.envelope(0, 0.125) == (2.0, 2.0)  # the 1 A before the window's start no longer counts
    assert s.report(0.125, 0, 1.5, 0) == BrakeFinding(0, "current_deficit", 1.5, 2.0, 2.0, 0)


def test_a_deficit_on_the_first_report_is_reported():
    s = BrakeSupervisor(1, tolerance_A=0.1, settle_s=0.05)
    s.commanded(0.0, [1.0])
    assert s.report(0.1, 0, 0.0, 0) == BrakeFinding(0, "current_deficit", 0.0, 1.0, 1.0, 0)


# -- the passivity monitor: its default, before a command, the allowance ---------------------------------
def test_three_states_in_a_row_by_default_and_nothing_before_a_command():
    m = PassivityMonitor(0.1, 0.0)
    assert m.state([1.0, 1.0]) is None  # no torque applied yet
    m.applied([1.0, 0.0])
    assert [m.state([1.0, 0.0]) for _ in range(3)] == [None, None, (1.0, pytest.approx(0.1))]


@pytest.mark.parametrize("torque, velocity, alarm", [
    ([2.0], [0.08], False),  # 0.16 W against 2 N·m · 0.1 rad/s = 0.2 W allowed
    ([0.5], [0.3], True),  # 0.15 W against 0.05 W
])
def test_the_allowance_is_the_torques_times_the_band(torque, velocity, alarm):
    m = PassivityMonitor(0.1, 0.05, ticks=1)
    m.applied(torque)
    got = m.state(velocity)
    assert (got is not None) is alarm
    assert m.power_max_W == pytest.approx(torque[0] * velocity[0])
