"""Eqs. 3-4 joint by joint, against the rule written out per joint, at the edges the suite missed: the stick
band's edge (|θ̇| = δ), the breakaway tie (|τ_H| = |τ_Cd|), zero torques and velocities, and batches
(`make mutate` found these untested)."""

import numpy as np
from hypothesis import example, given
from hypothesis import strategies as st

from passive_haptics import mechanism as mech

DELTA = 0.25  # exact in binary, so ±δ is exactly on the edge


def sign(x: float) -> int:
    return (x > 0) - (x < 0)


def eq_3_4(qdot: float, tau_cd: float, tau_h: float, delta: float) -> tuple[float, int, float]:
    """(τ_C, mode, capacity) of one joint, as Section 4 states it."""
    if tau_cd == 0.0:
        return 0.0, mech.FREE, 0.0  # nothing asked of this brake
    if abs(qdot) >= delta and qdot != 0.0:  # slip (Eq. 3): moving, at or outside the band's edge
        if sign(qdot) != sign(tau_cd):
            return tau_cd, mech.SLIP, abs(tau_cd)
        return 0.0, mech.RELEASED, 0.0  # it would push along the motion
    if sign(tau_h) != sign(tau_cd):  # stick (Eq. 4): holds against the push
        if abs(tau_h) > abs(tau_cd):
            return tau_cd, mech.SLIP, abs(tau_cd)  # beyond the capacity: breaks away
        return -tau_h, mech.STICK, abs(tau_cd)  # up to and at the capacity: held
    return 0.0, mech.RELEASED, 0.0  # the pullback release


EDGE = st.sampled_from([0.0, DELTA, -DELTA, DELTA / 2, -DELTA / 2, 2 * DELTA, -2 * DELTA, 1e-300])
TORQUE = st.one_of(st.sampled_from([0.0, 0.5, -0.5, 0.25, -0.25]), st.floats(-2.0, 2.0))
JOINT = st.tuples(st.one_of(EDGE, st.floats(-1.0, 1.0)), TORQUE, TORQUE)


@given(st.lists(JOINT, min_size=1, max_size=4), st.sampled_from([DELTA, 0.0]))
@example([(DELTA, -0.5, 0.0), (-DELTA, 0.5, 0.0)], DELTA)  # on the band's edge: slip
@example([(DELTA / 2, 0.5, -0.5), (0.0, -0.5, 0.5)], DELTA)  # the breakaway tie: held at the capacity
@example([(0.0, 0.5, 0.0), (0.0, 0.0, 0.5)], 0.0)  # at rest with no band, no push; nothing asked
def test_each_joint_follows_eqs_3_4(joints, delta):
    qdot, tau_cd, tau_h = (list(c) for c in zip(*joints))
    pc = mech.passive_constraint(qdot, tau_cd, tau_h, delta)
    want = [eq_3_4(v, d, h, delta) for v, d, h in joints]
    assert pc.torque.tolist() == [w[0] for w in want]
    assert pc.mode.tolist() == [w[1] for w in want]
    assert pc.capacity.tolist() == [w[2] for w in want]
    assert mech.velocity_pattern(qdot, delta).dtype == np.int8
    assert mech.velocity_pattern(qdot, delta).tolist() == [sign(v) if abs(v) >= delta and v != 0 else 0 for v in qdot]


def test_a_batch_is_each_row_on_its_own():
    rng = np.random.default_rng(3)
    qdot = rng.choice([0.0, DELTA, -DELTA, 0.1, -1.0], size=(5, 3))
    tau_cd = rng.choice([0.0, 0.5, -0.5], size=(5, 3))
    tau_h = rng.choice([0.0, 0.5, -0.5, 0.7], size=(5, 3))
    pc = mech.passive_constraint(qdot, tau_cd, tau_h, DELTA)
    assert pc.mode.shape == (5, 3) and pc.mode.dtype == np.int8
    for k in range(5):
        row = mech.passive_constraint(qdot[k], tau_cd[k], tau_h[k], DELTA)
        assert np.array_equal(row.torque, pc.torque[k]) and np.array_equal(row.mode, pc.mode[k])
        assert np.array_equal(row.capacity, pc.capacity[k])


def test_one_velocity_and_one_human_torque_broadcast_over_the_joints():
    """The desired torques set the shape; a one-element velocity and human torque stand for every joint."""
    for v, h in ((0.0, 0.0), (1.0, 0.0), (0.0, 0.7)):
        pc = mech.passive_constraint([v], [0.5, -0.5], [h], DELTA)
        want = [eq_3_4(v, d, h, DELTA) for d in (0.5, -0.5)]
        assert pc.mode.tolist() == [w[1] for w in want] and pc.torque.tolist() == [w[0] for w in want]


def test_without_a_stick_band_any_motion_is_motion():
    """The default δ is 0: a joint moving at 0.5 rad/s, or at 1e-9 rad/s, slips (Eq. 3), it does not stick."""
    pc = mech.passive_constraint([0.5, -1e-9], [-0.3, 0.3], [0.0, 0.0])
    assert pc.mode.tolist() == [mech.SLIP, mech.SLIP] and pc.torque.tolist() == [-0.3, 0.3]
