"""CAN cycle assembly at its edges: the velocity estimate's exact values, frames without a status, each status
bit, the angles of an invalid sample, the half-way counter, a late frame right after a new cycle began
(`make mutate` found each of these untested)."""

import math

import pytest

from passive_haptics.can import EncoderStatus, TorqueStatus
from passive_haptics.can.cycle import CycleAssembler
from passive_haptics.device import VelocityEstimator
from test_can_cycle import RAD, assembler, counts_of, send, ticks_in


def test_the_velocity_is_the_firmwares_estimate_restarted_at_rest():
    a = assembler()
    ref = VelocityEstimator(2, 20.0)
    first = send(a, 1)[0]
    ref.reset(first.q_rad, [0.0, 0.0])
    for tick in (2, 3, 5):
        s = send(a, tick)[0]
        if tick == 5:  # a lost sample: restarted from here at rest, not differenced
            assert s.qdot_rad_s == [0.0, 0.0] and not any(s.valid)
            ref.reset(s.q_rad, [0.0, 0.0])
        else:
            assert s.qdot_rad_s == pytest.approx(list(ref.update(s.q_rad, 0.001)), rel=1e-12)
    s = send(a, 6)[0]
    assert s.qdot_rad_s == pytest.approx(list(ref.update(s.q_rad, 0.001)), rel=1e-12)
    assert s.qdot_rad_s[0] == pytest.approx(-math.expm1(-2 * math.pi * 20.0 * 0.001) * 100 * RAD / 0.001)


def test_frames_without_a_status_are_good_readings():
    a = CycleAssembler(1, RAD, 0.001, 20.0)
    a.frame("encoder", 0, 1, {"counts": 7})
    used, out = a.frame("torque", 0, 1, {"tau_h": 0.25})
    assert used and out[0].valid == [True] and out[0].q_rad == [7 * RAD] and out[0].tau_h_N_m == [0.25]
    assert not a.counts


@pytest.mark.parametrize("kind, status, valid, counter", [
    ("encoder", EncoderStatus.SIGNAL_LOST, False, "encoder_status_faults"),
    ("encoder", EncoderStatus.COUNT_ERROR, False, "encoder_status_faults"),
    ("encoder", EncoderStatus.NOT_HOMED, True, None),  # relative angles still right
    ("torque", TorqueStatus.SENSOR_FAULT, False, "torque_status_faults"),
    ("torque", TorqueStatus.SATURATED, True, None),  # a reading at the limit is still a reading
    ("torque", TorqueStatus.NOT_ZEROED, True, None),
])
def test_each_status_bit_and_what_it_does_to_the_joint(kind, status, valid, counter):
    a = CycleAssembler(2, RAD, 0.001, 20.0)
    for j in range(2):
        a.frame("encoder", j, 1, {"counts": 10 * j, "status": int(status) if (kind, j) == ("encoder", 1) else 0})
        out = a.frame("torque", j, 1, {"tau_h": 0.5, "status": int(status) if (kind, j) == ("torque", 1) else 0})[1]
    assert out[0].valid == [True, valid]
    assert dict(a.counts) == ({counter: 1} if counter else {})
    # the next good reading of that signal clears it
    for j in range(2):
        a.frame("encoder", j, 2, {"counts": 10 * j, "status": 0})
        out = a.frame("torque", j, 2, {"tau_h": 0.5, "status": 0})[1]
    assert out[0].valid == [True, True]


def test_an_invalid_sample_holds_the_newest_angles_and_no_motion_or_torque():
    a = CycleAssembler(2, RAD, 0.001, 20.0)
    for j, counts in enumerate((0, 250)):
        a.frame("encoder", j, 1, {"counts": counts, "status": 0})
        a.frame("torque", j, 1, {"tau_h": 0.5, "status": 0})
    a.frame("encoder", 1, 2, {"counts": 300, "status": 0})  # cycle 2 begun, then the frames stop
    s = a.frames_missing()
    assert s.q_rad == [0.0, 300 * RAD] and s.qdot_rad_s == [0.0, 0.0] and s.tau_h_N_m == [0.0, 0.0]
    assert s.valid == [False, False]


def test_a_counter_half_way_round_is_older_and_just_below_it_newer():
    a = assembler()
    for t in (1, 2):
        send(a, t)
    a.frame("encoder", 0, 3, {"counts": counts_of(3, 0), "status": 0})  # cycle 3 begun
    used, out = a.frame("torque", 1, 3 + 8, {"tau_h": 0.0, "status": 0})  # 8 of 16 ahead: taken as 8 behind
    assert not used and out == [] and a.counts["late_frames"] == 1
    used, out = a.frame("torque", 1, 3 + 5, {"tau_h": 0.0, "status": 0})  # 5 ahead: newer, samples were lost
    assert used and len(out) == 1 and not any(out[0].valid) and a.counts["incomplete_cycles"] == 1


def test_a_late_frame_right_after_a_newer_cycle_began_is_not_used():
    a = assembler()
    for t in (1, 2):
        send(a, t)
    send(a, 3, skip={("torque", 1)})
    used, out = a.frame("encoder", 0, 4, {"counts": counts_of(4, 0), "status": 0})  # ends cycle 3
    assert used and len(out) == 1 and not any(out[0].valid)
    used, late = a.frame("torque", 1, 3, {"tau_h": 5.0, "status": 0})
    assert not used and late == [] and a.counts["late_frames"] == 1
    rest = send(a, 4, skip={("encoder", 0)})
    assert len(rest) == 1 and ticks_in(rest[0]) == [4, 4] and rest[0].tau_h_N_m[1] == pytest.approx(0.1)
