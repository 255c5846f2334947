"""CAN cycle assembly as a pure class: frames of one sample counter to one state, whatever is lost, repeated or late."""

import math

import pytest

from passive_haptics.can import EncoderStatus
from passive_haptics.can.cycle import CycleAssembler

CPR = 10000
RAD = 2 * math.pi / CPR


def assembler():
    return CycleAssembler(2, RAD, 0.001, 20.0)


def counts_of(tick, joint):
    return 100 * tick + 10 * joint  # a state's tick can be read back from its angles


def ticks_in(s):
    return [round((q / RAD - 10 * j) / 100) for j, q in enumerate(s.q_rad)]


def send(a, tick, skip=(), counter=None, enc_counter=None):
    """One sample of the joint board in its frame order; the samples it made the assembler publish."""
    c = tick % 16 if counter is None else counter
    out = []
    for j in range(2):
        if ("encoder", j) not in skip:
            cc = (enc_counter or {}).get(j, c)
            out += a.frame("encoder", j, cc, {"counts": counts_of(tick, j), "status": 0})[1]
        if ("torque", j) not in skip:
            out += a.frame("torque", j, c, {"tau_h": 0.1 * j, "status": 0})[1]
    return out


def test_a_complete_cycle_is_one_valid_sample_and_the_first_restarts_the_estimate():
    a = assembler()
    first = send(a, 1)
    assert len(first) == 1 and all(first[0].valid) and first[0].qdot_rad_s == [0.0, 0.0]
    assert ticks_in(first[0]) == [1, 1] and first[0].tau_h_N_m == pytest.approx([0.0, 0.1])
    second = send(a, 2)
    assert len(second) == 1 and all(second[0].valid) and second[0].qdot_rad_s[0] > 0  # differenced, one period
    assert not a.counts


def test_a_lost_frame_makes_its_cycle_invalid_and_the_next_is_on_time():
    a = assembler()
    for t in (1, 2, 3):
        send(a, t)
    assert send(a, 4, skip={("encoder", 0)}) == []  # incomplete: waits
    out = send(a, 5)  # its first frame ends cycle 4
    assert [all(s.valid) for s in out] == [False, False]  # 4 given up; 5 on time but after a loss, not acted on
    assert ticks_in(out[1]) == [5, 5] and out[1].qdot_rad_s == [0.0, 0.0]  # estimate restarted, not differenced
    assert a.counts["incomplete_cycles"] == 1 and a.counts["bad_counter"] == 1  # joint 0's encoder skipped 4
    nxt = send(a, 6)
    assert len(nxt) == 1 and all(nxt[0].valid) and ticks_in(nxt[0]) == [6, 6]


def test_a_skipped_counter_makes_the_cycle_invalid_and_restarts_the_estimator():
    a = assembler()
    for t in (1, 2, 3):
        send(a, t)
    out = send(a, 5)  # a whole sample lost: every counter skips one value
    assert len(out) == 1 and not any(out[0].valid) and out[0].qdot_rad_s == [0.0, 0.0]
    assert a.counts["bad_counter"] == 4 and not a.counts["incomplete_cycles"]
    nxt = send(a, 6)[0]
    assert all(nxt.valid)
    # differenced from 5 (restarted there), never across the loss: below one period's rate
    assert 0 < nxt.qdot_rad_s[0] <= 100 * RAD / 0.001


def test_a_repeated_frame_is_dropped_unused():
    a = assembler()
    for t in (1, 2):
        send(a, t)
    used, out = a.frame("encoder", 0, 2, {"counts": 9999, "status": 0})  # a frozen board repeats sample 2
    assert not used and out == []
    assert a.counts["repeated_frames"] == 1 and a.counts["bad_counter"] == 1
    s = send(a, 3)
    assert len(s) == 1 and all(s[0].valid) and ticks_in(s[0]) == [3, 3]


def test_a_late_frame_of_a_given_up_cycle_is_not_used():
    a = assembler()
    for t in (1, 2):
        send(a, t)
    send(a, 3, skip={("torque", 1)})
    out = send(a, 4, skip={("torque", 1)})
    assert len(out) == 1 and not all(out[0].valid)  # cycle 3 given up when cycle 4 began
    used, late = a.frame("torque", 1, 3, {"tau_h": 5.0, "status": 0})  # its missing frame, too late
    assert not used and late == [] and a.counts["late_frames"] == 1
    used, done = a.frame("torque", 1, 4, {"tau_h": 0.1, "status": 0})  # cycle 4's own comes in
    assert used and len(done) == 1 and ticks_in(done[0]) == [4, 4] and done[0].tau_h_N_m[1] == pytest.approx(0.1)


def test_a_status_fault_makes_the_joint_invalid():
    a = assembler()
    send(a, 1)
    a.frame("encoder", 0, 2, {"counts": counts_of(2, 0), "status": int(EncoderStatus.SIGNAL_LOST)})
    a.frame("torque", 0, 2, {"tau_h": 0.0, "status": 0})
    a.frame("encoder", 1, 2, {"counts": counts_of(2, 1), "status": 0})
    s = a.frame("torque", 1, 2, {"tau_h": 0.1, "status": 0})[1][0]
    assert s.valid == [False, True] and a.counts["encoder_status_faults"] == 1


def test_frames_missing():
    a = assembler()
    assert a.frames_missing() is None  # before the first cycle nothing is missing yet
    send(a, 1)
    s = a.frames_missing()
    assert not any(s.valid) and a.timed_out and a.counts["frame_timeouts"] == 1
    a.frames_missing()
    assert a.counts["frame_timeouts"] == 1  # one outage, counted once
    after = send(a, 2)[0]
    assert not any(after.valid) and not a.timed_out  # after an outage the first cycle is not trusted


def test_count_callback():
    seen = []
    a = CycleAssembler(1, RAD, 0.001, 20.0, count=seen.append)
    a.frame("encoder", 0, 1, {"counts": 1, "status": 0})
    a.frame("encoder", 0, 1, {"counts": 1, "status": 0})
    assert seen == ["bad_counter", "repeated_frames"] and not a.counts
