"""The locking guard of Section 5 as a pure state machine: when it locks, which brake it releases, how long it holds."""

import math
from types import SimpleNamespace

import numpy as np
import pytest

from passive_haptics.mechanism import FREE, STICK, endpoint_and_jacobian
from passive_haptics.mechanism.guard import LockingGuard, hand_force_N, lock_verdict, tangential_push_N

LINKS = [0.3, 0.3]
Q = [math.pi / 4, math.pi / 2]  # the paper's configuration
_, J = endpoint_and_jacobian(LINKS, Q, None)
J = np.asarray(J)
NORMAL_A = [0.0, 1.0]  # Fig. 7(a): the wall below, normal along reference force A
TAU_H = [0.5, 0.3]  # τ_H1 > 0, τ_H2 > 0: the hand pushes down-left
STUCK = [STICK, STICK]


def verdict(possible, along):
    """A Fig. 9 verdict whose signed tangents have ``along`` as their components along NORMAL_A."""
    return SimpleNamespace(possible=possible, signed_tangents=np.array([[0.3, a] for a in along]))


@pytest.mark.parametrize("q, tau", [(Q, TAU_H), ([0.3, 1.2], [-0.2, 0.7]), ([1.0, -0.8], [0.0, 1.0])])
def test_hand_force_solves_jt_f_equals_tau(q, tau):
    _, Jq = endpoint_and_jacobian(LINKS, q, None)
    assert hand_force_N(Jq, tau) == pytest.approx(np.linalg.solve(np.asarray(Jq).T, tau))


def test_hand_force_singular_and_not_two_brakes():
    _, stretched = endpoint_and_jacobian(LINKS, [0.3, 0.0], None)
    assert hand_force_N([[1.0, 2.0], [2.0, 4.0]], [1.0, 1.0]) == (0.0, 0.0)
    assert hand_force_N([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]], [1.0, 1.0, 1.0]) is None
    assert tangential_push_N([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]], [1.0, 1.0, 1.0], NORMAL_A) == math.inf
    assert np.isfinite(tangential_push_N(stretched, [0.1, 0.1], NORMAL_A))


def test_tangential_push_is_the_hand_force_along_the_wall():
    f = np.linalg.solve(J.T, TAU_H)
    assert tangential_push_N(J, TAU_H, NORMAL_A) == pytest.approx(abs(f[0]))  # tangent of +y is ∓x
    assert tangential_push_N(J, TAU_H, [1.0, 0.0]) == pytest.approx(abs(f[1]))


def test_the_real_verdict_of_fig7a_is_impossible_and_releases_brake_0():
    v = lock_verdict(LINKS, Q, None, J, NORMAL_A, TAU_H)
    assert not v.possible
    guard = LockingGuard(hold_samples=3, min_tangential_N=0.1)
    assert [guard.update(STUCK, 0.002, NORMAL_A, J, TAU_H, v) for _ in range(3)] == [None, None, 0]
    assert guard.activated


def test_locks_after_hold_samples_of_every_condition():
    guard = LockingGuard(hold_samples=4, min_tangential_N=0.1)
    v = verdict(False, [-0.2, -0.7])
    out = [guard.update(STUCK, 0.002, NORMAL_A, J, TAU_H, v) for _ in range(4)]
    assert out == [None, None, None, 0] and guard.activated and guard.brake == 0
    assert guard.update(STUCK, 0.002, NORMAL_A, J, TAU_H, v) == 0 and not guard.activated  # engaged once, held


@pytest.mark.parametrize("broken", ["not_stuck", "not_penetrating", "possible", "no_push", "no_verdict"])
def test_any_condition_missing_restarts_the_count(broken):
    guard = LockingGuard(hold_samples=3, min_tangential_N=0.1)
    v = verdict(False, [-0.2, -0.7])
    for _ in range(2):
        assert guard.update(STUCK, 0.002, NORMAL_A, J, TAU_H, v) is None
    args = dict(modes=STUCK, penetration_m=0.002, tau=TAU_H, verdict=v)
    if broken == "not_stuck":
        args["modes"] = [STICK, FREE]
    elif broken == "not_penetrating":
        args["penetration_m"] = 0.0
    elif broken == "possible":
        args["verdict"] = verdict(True, [-0.2, 0.7])
    elif broken == "no_push":
        args["tau"] = list(J.T @ [0.0, -1.0])  # pressing straight into the wall: no push along it
    else:
        args["verdict"] = None
    assert guard.update(args["modes"], args["penetration_m"], NORMAL_A, J, args["tau"], args["verdict"]) is None
    assert guard.locked_samples == 0
    assert [guard.update(STUCK, 0.002, NORMAL_A, J, TAU_H, v) for _ in range(3)] == [None, None, 0]


def test_releases_the_brake_whose_sdof_tangent_is_least_inward():
    guard = LockingGuard(hold_samples=1, min_tangential_N=0.1)
    assert guard.update(STUCK, 0.002, NORMAL_A, J, TAU_H, verdict(False, [-0.9, -0.1])) == 1


def test_holds_until_the_verdict_turns_possible():
    guard = LockingGuard(hold_samples=1, min_tangential_N=0.1)
    assert guard.update(STUCK, 0.002, NORMAL_A, J, TAU_H, verdict(False, [-0.2, -0.7])) == 0
    assert guard.needs_verdict([FREE, FREE])  # engaged: the verdict is needed whatever the modes
    assert guard.update([FREE, STICK], 0.0, NORMAL_A, J, TAU_H, verdict(False, [-0.2, -0.7])) == 0  # held
    assert guard.update([FREE, STICK], 0.0, NORMAL_A, J, TAU_H, verdict(True, [0.2, -0.7])) is None
    assert guard.brake is None and not guard.needs_verdict([FREE, STICK]) and guard.needs_verdict(STUCK)


def test_holds_until_the_push_stops():
    guard = LockingGuard(hold_samples=1, min_tangential_N=0.1)
    v = verdict(False, [-0.2, -0.7])
    guard.update(STUCK, 0.002, NORMAL_A, J, TAU_H, v)
    assert guard.update(STUCK, 0.002, NORMAL_A, J, list(J.T @ [0.0, -1.0]), v) is None


def test_reset_out_of_contact():
    guard = LockingGuard(hold_samples=2, min_tangential_N=0.1)
    v = verdict(False, [-0.2, -0.7])
    guard.update(STUCK, 0.002, NORMAL_A, J, TAU_H, v)
    guard.reset()
    assert guard.locked_samples == 0 and guard.brake is None
    assert guard.update(STUCK, 0.002, NORMAL_A, J, TAU_H, v) is None  # the count starts again


# -- any mechanism through its description (mechanism.description): the five-bar ---------------------------------
def fivebar_at_design_pose(brakes):
    from passive_haptics.device.designs import design
    from passive_haptics.mechanism import fivebar

    d = design("fivebar", 1.0, [], 0.0, ",".join(map(str, brakes)))
    fb = d.geometry()
    theta = fivebar.forward_kinematics(fb, np.array(d.q0_rad)).theta
    return fivebar.require_regular(fb, theta, brakes), fivebar.sdof_curvature(fb, theta, brakes)


def test_the_fivebar_guard_releases_where_the_serial_one_would():
    """Brakes on the five-bar's base joints only: v = K⁻¹ β̇, so it is the serial arm of Jacobian J = K⁻¹. Pressed
    into the wall below (n_s = +y) and pushing along it, the guard given the five-bar's description (I, K) counts,
    engages and releases exactly as the guard given that serial Jacobian, on the same sensed torques."""
    from passive_haptics.mechanism import guidance_verdict

    desc, bend = fivebar_at_design_pose([0, 1])
    K = np.asarray(desc.brakes)
    J_serial = np.linalg.inv(K)
    tau = np.linalg.solve(K.T, [1.0, -3.0])  # the hand: 3 N down into the wall, 1 N along it
    serial = guidance_verdict(J_serial, NORMAL_A, tau, bend)
    closed = guidance_verdict(desc, NORMAL_A, K.T @ tau, bend)
    assert not serial.possible and not closed.possible
    assert tangential_push_N(desc, tau, NORMAL_A) == pytest.approx(tangential_push_N(J_serial, tau, NORMAL_A)) == pytest.approx(1.0)
    guards = [LockingGuard(hold_samples=3, min_tangential_N=0.5) for _ in range(2)]
    out = [[g.update(STUCK, 0.002, NORMAL_A, jac, tau, v) for _ in range(4)]
           for g, jac, v in zip(guards, (J_serial, desc), (serial, closed))]
    assert out[0] == out[1] and out[0][:2] == [None, None] and out[0][2] is not None
    assert guards[0].released == guards[1].released == (out[0][2],)


def test_a_redundant_fivebar_guard_keeps_only_the_chosen_lines_brake():
    """Brakes 0-3: SDOF line ℓ is brake ℓ alone locked (the endpoint ⊥ g_ℓ); released are the other three."""
    from passive_haptics.mechanism import guidance_verdict

    desc, bend = fivebar_at_design_pose([0, 1, 2, 3])
    K = np.asarray(desc.brakes)
    normal = [1.0, 0.0]  # the wall to the left, pushed into and down along (a locked case at this pose)
    tau = np.linalg.lstsq(K.T, [-3.0, 1.0], rcond=None)[0]
    v = guidance_verdict(desc, normal, K.T @ tau, bend)
    assert not v.possible
    guard = LockingGuard(hold_samples=1, min_tangential_N=0.5)
    line = guard.update([STICK] * 4, 0.002, normal, desc, tau, v)
    assert line == int(np.argmax(v.signed_tangents @ normal)) and guard.activated
    assert guard.released == tuple(i for i in range(4) if i != line)
    guard.reset()
    assert guard.released == () and guard.brake is None
