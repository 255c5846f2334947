"""The locking guard at its edges: the push threshold's tie, a slanted wall, the SDOF curvature deciding a
tangent along the wall (Fig. 7(b)), a transmission, and the state it starts and restarts from
(`make mutate` found each of these untested)."""

import math
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from passive_haptics.mechanism import endpoint_and_jacobian
from passive_haptics.mechanism.guard import LockingGuard, hand_force_N, lock_verdict, tangential_push_N
from passive_haptics.mechanism.guidance import guidance_verdict
from passive_haptics.mechanism.kinematics import joint_angles, sdof_acceleration
from test_guard import J, LINKS, NORMAL_A, Q, STUCK, TAU_H, verdict


@given(st.floats(0.0, 2 * math.pi), st.lists(st.floats(-2.0, 2.0), min_size=2, max_size=2))
def test_the_push_is_the_hand_force_along_any_walls_tangent(angle, tau):
    n = [math.cos(angle), math.sin(angle)]
    f = np.linalg.solve(J.T, tau)
    tangent = np.array([-n[1], n[0]])
    assert tangential_push_N(J, tau, n) == pytest.approx(abs(tangent @ f), abs=1e-9)
    assert hand_force_N(J, tau) == pytest.approx(f.tolist(), abs=1e-9)


def test_a_push_exactly_at_the_threshold_locks_and_holds():
    push = tangential_push_N(J, TAU_H, NORMAL_A)
    guard = LockingGuard(hold_samples=1, min_tangential_N=push)
    v = verdict(False, [-0.2, -0.7])
    assert guard.update(STUCK, 0.002, NORMAL_A, J, TAU_H, v) == 0  # push ≥ threshold: locked
    assert guard.update(STUCK, 0.002, NORMAL_A, J, TAU_H, v) == 0  # not below it: still held


def test_the_released_brake_is_the_least_inward_along_the_walls_normal():
    """Both components of the signed tangents count: along (0, 1), tangent 1 is the least inward."""
    guard = LockingGuard(hold_samples=1, min_tangential_N=0.1)
    v = SimpleNamespace(possible=False, signed_tangents=np.array([[0.9, -0.5], [-0.9, -0.3]]))
    assert guard.update(STUCK, 0.002, NORMAL_A, J, TAU_H, v) == 1
    side = SimpleNamespace(possible=False, signed_tangents=np.array([[-0.5, 0.9], [-0.3, -0.9]]))
    guard = LockingGuard(hold_samples=1, min_tangential_N=0.0)
    assert guard.update(STUCK, 0.002, [1.0, 0.0], J, TAU_H, side) == 1


def test_after_a_release_the_count_starts_from_zero():
    guard = LockingGuard(hold_samples=2, min_tangential_N=0.1)
    locked = verdict(False, [-0.2, -0.7])
    assert [guard.update(STUCK, 0.002, NORMAL_A, J, TAU_H, locked) for _ in range(2)] == [None, 0]
    assert guard.locked_samples == 0
    assert guard.update(STUCK, 0.002, NORMAL_A, J, TAU_H, verdict(True, [0.2, -0.7])) is None  # let go
    assert [guard.update(STUCK, 0.002, NORMAL_A, J, TAU_H, locked) for _ in range(2)] == [None, 0]


def test_activated_is_false_unless_this_update_engaged_the_guard():
    guard = LockingGuard(hold_samples=1, min_tangential_N=0.1)
    assert guard.activated is False
    guard.update(STUCK, 0.002, NORMAL_A, J, TAU_H, None)
    assert guard.activated is False
    guard.update(STUCK, 0.002, NORMAL_A, J, TAU_H, verdict(False, [-0.2, -0.7]))
    assert guard.activated is True
    guard.reset()
    assert guard.activated is False and guard.brake is None and guard.locked_samples == 0


def test_a_wall_the_stick_circle_bends_away_from_is_no_lock():
    """Fig. 7(b): the wall above P (n_s = −y), the stick-mode circle tangent to it and bending out of it:
    the curvature at the device's configuration makes guidance possible, so the guard never engages."""
    tau = [0.5, -0.3]
    v = lock_verdict(LINKS, Q, None, J, [0.0, -1.0], tau)
    assert v.possible
    assert not guidance_verdict(J, [0.0, -1.0], tau).possible  # without the curvature it would lock
    guard = LockingGuard(hold_samples=1, min_tangential_N=0.0)
    assert guard.update(STUCK, 0.002, [0.0, -1.0], J, tau, v) is None


def test_the_verdict_uses_the_joint_angles_through_the_transmission():
    T = [[1.0, 0.0], [1.0, 1.0]]  # θ = T β: brake 2 drives the second joint relative to the first
    beta = [math.pi / 4, math.pi / 4]  # θ = (45°, 90°)
    _, Jb = endpoint_and_jacobian(LINKS, beta, T)
    for n, tau in (([0.0, -1.0], [0.5, -0.3]), ([0.0, 1.0], TAU_H), ([0.6, 0.8], [-0.2, 0.4])):
        got = lock_verdict(LINKS, beta, T, Jb, n, tau)
        want = guidance_verdict(Jb, n, tau, sdof_acceleration(LINKS, joint_angles(beta, T), T))
        assert bool(got.possible) == bool(want.possible)
        assert np.array_equal(got.outward, want.outward) and np.allclose(got.signed_tangents, want.signed_tangents)
    bent = sdof_acceleration(LINKS, joint_angles(beta, T), T)
    assert not np.allclose(bent, sdof_acceleration(LINKS, beta, None))  # the transmission matters here


@pytest.mark.parametrize("T, beta, line, possible", [
    ([[1.0, -1.0], [1.0, 1.0]], [0.9151644994350292, 1.3910126185349125], 1, False),
    ([[1.0, -1.0], [0.5, 1.0]], [1.451249787819863, -1.4917585571920076], 0, True),
])
def test_on_a_wall_along_an_sdof_line_the_curvature_in_brake_coordinates_decides(T, beta, line, possible):
    """The wall runs along SDOF line ``line`` (its normal ⟂ that column of J_β): which side the line bends to is
    d²x/dβ², through the transmission at the joint angles θ = T β; either one wrong flips the verdict here."""
    links, tau = [0.3, 0.25], [0.5, 0.3]
    _, Jb = endpoint_and_jacobian(links, beta, T)
    Jb = np.asarray(Jb)
    n = np.array([-Jb[1][line], Jb[0][line]]) / np.hypot(Jb[0][line], Jb[1][line])
    assert bool(lock_verdict(links, beta, T, Jb, n.tolist(), tau).possible) is possible
    theta = joint_angles(beta, T)
    wrong = (sdof_acceleration(links, theta, None), sdof_acceleration(links, np.asarray(beta), T))
    assert any(bool(guidance_verdict(Jb, n, tau, c).possible) is not possible for c in wrong)


def test_a_fresh_guard_holds_nothing_released():
    """Before any update the guard is not acting: ``released`` is the empty tuple a caller may iterate."""
    assert LockingGuard(3, 1.0).released == ()


@pytest.mark.parametrize("links, q", [(LINKS, (*Q, 0.3)), ((*LINKS, 1.0), Q)])
def test_lock_verdict_refuses_links_and_angles_of_different_lengths(links, q):
    """The two-brake fast path is taken only for 2 links and 2 angles: a mismatched mechanism goes to the
    general path, which refuses it, instead of a verdict of its first two joints."""
    with pytest.raises(ValueError):
        lock_verdict(links, q, None, J, NORMAL_A, TAU_H)
