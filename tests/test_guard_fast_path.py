"""The locking guard's verdict: the general path for a transmission or three brakes; the two-brake kernel's edge cases
(tests/test_kernels.py checks the kernel against the general path over random configurations)."""

import math

import numpy as np
from passive_haptics.mechanism import endpoint_and_jacobian
from passive_haptics.mechanism.guard import lock_verdict
from passive_haptics.mechanism.kernels import BOUND
from passive_haptics.mechanism.guidance import guidance_verdict
from passive_haptics.mechanism.kinematics import joint_angles, sdof_acceleration

def general(links, q, J, normal, tau_h):
    return guidance_verdict(J, normal, tau_h, sdof_acceleration(links, joint_angles(q, None), None))


def assert_same(fast, slow):
    """Field by field within kernels.BOUND (the kernels' contract, tests/test_kernels.py); booleans equal."""
    assert fast._fields == slow._fields
    for name, a, b in zip(fast._fields, fast, slow):
        a, b = np.asarray(a), np.asarray(b)
        assert a.dtype == b.dtype and a.shape == b.shape, name
        if a.dtype.kind == "f":
            np.testing.assert_allclose(a, b, rtol=0, atol=BOUND, equal_nan=True, err_msg=name)
        else:
            assert np.array_equal(a, b), (name, a, b)


def test_a_transmission_or_three_brakes_take_the_general_path():
    links, q, T = [0.3, 0.3], [0.4, 1.2], [[1.0, 0.0], [-0.8, 0.8]]
    _, J = endpoint_and_jacobian(links, q, T)
    want = guidance_verdict(J, [0.0, -1.0], [1.0, -0.5], sdof_acceleration(links, joint_angles(q, T), T))
    assert_same(lock_verdict(links, q, T, J, [0.0, -1.0], [1.0, -0.5]), want)
    links3, q3 = [0.2, 0.2, 0.2], [0.4, 1.3, 0.6]
    _, J3 = endpoint_and_jacobian(links3, q3)
    assert_same(lock_verdict(links3, q3, None, J3, [0.0, -1.0], [1.0, -0.5, 0.2]), general(links3, q3, J3, [0.0, -1.0], [1.0, -0.5, 0.2]))


def test_an_exact_zero_column_of_J_is_a_nan_tangent_on_both_paths():
    """A column of J exactly zero (the endpoint on the base of an arm of equal links, J as the planner passes
    it: lists of floats): its tangent is NaN and its signed tangent 0 (nan_to_num) on the fast path as on the
    general one, whatever the push and the wall."""
    links, q = [0.3, 0.3], [0.3, math.pi]
    J = [[0.0, 0.3 * math.sin(0.3)], [0.0, -0.3 * math.cos(0.3)]]
    for tau_h in ([1.0, -1.0], [1.0, 1.0], [-1.0, 0.0], [0.0, 1.0]):
        for wall_angle in (0.0, math.pi / 2, -math.pi / 2, 2.0, math.pi):
            normal = [math.cos(wall_angle), math.sin(wall_angle)]
            fast = lock_verdict(links, q, None, J, normal, tau_h)
            assert_same(fast, general(links, q, J, normal, tau_h))
            assert np.isnan(fast.tangents[0]).all() and (fast.signed_tangents[0] == 0.0).all()


def test_a_tangent_exactly_at_the_tolerance_is_a_tie_on_both_paths():
    """A signed tangent whose component along the wall normal is exactly TANGENT_TOL (1e-9: the column
    (1e-9, 1) has norm 1.0 in floats) is the tie |a| ≤ tol of Fig. 9: outward when its stick circle bends
    outward (bend ≥ 0 here), on the kernel as on the general path."""
    from passive_haptics.mechanism.guidance import TANGENT_TOL

    links, q = [0.3, 0.3], [math.pi, 0.0]
    J = [[TANGENT_TOL, 0.3], [1.0, 0.5]]
    fast = lock_verdict(links, q, None, J, [1.0, 0.0], [1.0, 0.0])
    assert fast.signed_tangents[0] @ [1.0, 0.0] == TANGENT_TOL and fast.bend[0] > 0.0
    assert bool(fast.outward[0])
    assert_same(fast, general(links, q, J, [1.0, 0.0], [1.0, 0.0]))


def test_a_tangent_along_the_wall_with_a_flat_stick_circle_is_outward_on_both_paths():
    """The tie (a = 0) with the stick circle's bend within ±TANGENT_TOL of 0 (here −3.7e-17: cos(π/2) in floats)
    counts as outward: bend ≥ −tol, not ≥ +tol."""
    links, q = [0.3, 0.3], [math.pi / 2, 0.0]
    J = [[0.0, 0.3], [1.0, 0.5]]
    fast = lock_verdict(links, q, None, J, [1.0, 0.0], [1.0, 0.0])
    assert fast.signed_tangents[0] @ [1.0, 0.0] == 0.0 and abs(fast.bend[0]) < 1e-15 and bool(fast.outward[0])
    assert_same(fast, general(links, q, J, [1.0, 0.0], [1.0, 0.0]))
