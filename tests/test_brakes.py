"""Brake calibration and the watchdog as pure classes, on both clocks with an injected wall clock."""

import pytest

from passive_haptics.device.brakes import BrakeCalibration, Watchdog, lookup_tables, torque_to_current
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
