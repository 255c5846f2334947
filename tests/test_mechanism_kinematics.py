"""Kinematics, Jacobians, transmissions and the FME (Section 3, Eqs. 5-6, 10)."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from passive_haptics import mechanism as mech

ANGLES = st.floats(-np.pi, np.pi, allow_nan=False)


def arm(n_min=2, n_max=3):
    return st.integers(n_min, n_max).flatmap(lambda n: st.tuples(
        st.lists(st.floats(0.2, 2.0), min_size=n, max_size=n),
        st.lists(ANGLES, min_size=n, max_size=n)))


def test_two_link_matches_the_paper_formulas():
    l1, l2, t1, t2 = 0.7, 0.4, 0.3, 1.1
    x = mech.forward_kinematics([l1, l2], [t1, t2])
    assert np.allclose(x, [l1 * np.cos(t1) + l2 * np.cos(t1 + t2), l1 * np.sin(t1) + l2 * np.sin(t1 + t2)])
    J = mech.jacobian([l1, l2], [t1, t2])
    s1, c1, s12, c12 = np.sin(t1), np.cos(t1), np.sin(t1 + t2), np.cos(t1 + t2)
    assert np.allclose(J, [[-l1 * s1 - l2 * s12, -l2 * s12], [l1 * c1 + l2 * c12, l2 * c12]])


def test_paper_configuration():
    q = np.radians([45, 90])
    assert np.allclose(mech.forward_kinematics([1, 1], q), [0, np.sqrt(2)])
    assert np.allclose(mech.joint_positions([1, 1], q), [[0, 0], [np.sqrt(0.5), np.sqrt(0.5)], [0, np.sqrt(2)]])


@settings(max_examples=40, deadline=None)
@given(arm(), st.floats(-3, 3).filter(lambda k: abs(k) > 0.1))
def test_jacobian_is_the_derivative_in_brake_coordinates(case, k):
    links, theta = map(np.array, case)
    T = mech.cvt_transmission(k) if len(links) == 2 else np.eye(len(links)) + 0.3 * np.tri(len(links), k=-1)
    beta = mech.brake_coordinates(theta, T)
    J = mech.jacobian(links, theta, T)
    h = 1e-6
    for i in range(len(links)):
        e = np.zeros(len(links))
        e[i] = h
        fd = (mech.forward_kinematics(links, T @ (beta + e)) - mech.forward_kinematics(links, T @ (beta - e))) / (2 * h)
        assert np.allclose(J[:, i], fd, atol=1e-6)
        e *= 100  # a wider step: the second difference loses digits to rounding
        acc = (mech.forward_kinematics(links, T @ (beta + e)) - 2 * mech.forward_kinematics(links, T @ beta)
               + mech.forward_kinematics(links, T @ (beta - e))) / (100 * h) ** 2
        assert np.allclose(mech.sdof_acceleration(links, theta, T)[i], acc, atol=1e-3)


def test_cvt_transmission_is_eq_10():
    k = 2.5
    T = mech.cvt_transmission(k)
    beta = np.array([0.3, 0.9])  # (θ1, θ3)
    theta = mech.joint_angles(beta, T)
    assert np.allclose(theta, [0.3, k * 0.9 - k * 0.3])
    assert np.allclose(mech.brake_coordinates(theta, T), beta)


def test_vectorised_over_leading_axes():
    rng = np.random.default_rng(1)
    th = rng.uniform(-3, 3, (4, 5, 3))
    J = mech.jacobian([1, 0.5, 0.3], th)
    assert J.shape == (4, 5, 2, 3)
    assert np.allclose(J[2, 3], mech.jacobian([1, 0.5, 0.3], th[2, 3]))
    assert mech.forward_kinematics([1, 0.5, 0.3], th).shape == (4, 5, 2)


@pytest.mark.parametrize("links", [[1, 0], [1, -2], [], [1, np.nan], [np.inf, 1]])
def test_bad_links_are_rejected(links):
    with pytest.raises(mech.MechanismError) as err:
        mech.validate_links(links)
    assert err.value.argument == "links"


@pytest.mark.parametrize("T", [[[1, 0], [0, 1], [0, 0]], [[1, 2], [2, 4]], [[1, np.nan], [0, 1]], [1, 0]])
def test_bad_transmissions_are_rejected(T):
    with pytest.raises(mech.MechanismError) as err:
        mech.validate_transmission(T, 2)
    assert err.value.argument == "transmission"


def test_bad_angles_and_ratio():
    with pytest.raises(mech.MechanismError, match="expected 2 values"):
        mech.validate_angles([1, 2, 3], 2)
    with pytest.raises(mech.MechanismError, match="finite"):
        mech.validate_angles([1, np.inf], 2)
    with pytest.raises(mech.MechanismError):
        mech.cvt_transmission(0)


def test_singular_configuration_is_reported():
    J = mech.jacobian([1, 1], [0.3, 0.0])  # stretched
    with pytest.raises(mech.SingularConfigurationError) as err:
        mech.require_regular(J, "q")
    assert err.value.argument == "q"
    mech.require_regular(mech.jacobian([1, 1], [0.3, 1.0]))


def test_fme_of_the_paper_configuration():
    J = mech.jacobian([1, 1], np.radians([45, 90]))
    e = mech.fme(J)
    golden = (1 + np.sqrt(5)) / 2
    assert np.allclose(e.semi_axes, [golden, 1 / golden])
    assert np.isclose(mech.isotropy(J), 1 / golden**2)
    assert np.isclose(mech.manipulability(J), 1.0)


@settings(max_examples=40, deadline=None)
@given(arm())
def test_fme_axes_lie_on_the_ellipse_eq6(case):
    links, theta = map(np.array, case)
    J = mech.jacobian(links, theta)
    if mech.isotropy(J) < 1e-3:
        return
    e = mech.fme(J)
    M = J @ J.T
    for axis, u in zip(e.semi_axes, e.directions):
        F = axis * u
        assert np.isclose(F @ M @ F, 1.0, rtol=1e-6)
    assert abs(e.directions[0] @ e.directions[1]) < 1e-9
    assert e.semi_axes[0] >= e.semi_axes[1]
    assert 0 <= mech.isotropy(J) <= 1


# The public entry points validate their input and name the argument (module docstring).
@pytest.mark.parametrize("call, argument", [
    (lambda: mech.jacobian([1, -1], [0.3, 1.0]), "links"),
    (lambda: mech.jacobian([1, 1], [0.3, np.nan]), "theta"),
    (lambda: mech.jacobian([1, 1], [0.3, 1.0, 2.0]), "theta"),  # was a bare numpy broadcast error
    (lambda: mech.jacobian([1, 1], np.zeros((5, 3))), "theta"),
    (lambda: mech.jacobian([1, 1], [0.3, 1.0], [[1, 0], [0, 1], [0, 0]]), "transmission"),
    (lambda: mech.jacobian([1, 1], [0.3, 1.0], [[1, 2], [2, 4]]), "transmission"),
    (lambda: mech.jacobian([1, 1], [0.3, 1.0], [[1, 0], [0, np.inf]]), "transmission"),
    (lambda: mech.forward_kinematics([1, 0], [0.3, 1.0]), "links"),
    (lambda: mech.forward_kinematics([1, 1], [np.inf, 1.0]), "theta"),
    (lambda: mech.forward_kinematics([1, 1], [0.3]), "theta"),
    (lambda: mech.joint_positions([1, 1], [0.3, 1.0, 2.0]), "theta"),
    (lambda: mech.brake_coordinates([0.3, np.nan], None), "theta"),
    (lambda: mech.brake_coordinates([0.3, 1.0], [[1, 1], [1, 1]]), "transmission"),
    (lambda: mech.brake_coordinates([0.3, 1.0], np.eye(3)), "transmission"),
    (lambda: mech.jacobian([[1, 1], [1]], [0.3, 1.0]), "links"),  # ragged
])
def test_public_entry_points_validate(call, argument):
    with pytest.raises(mech.MechanismError) as err:
        call()
    assert err.value.argument == argument


def test_validation_keeps_the_vectorised_results():
    th = np.random.default_rng(2).uniform(-3, 3, (7, 2))
    T = mech.cvt_transmission(2)
    assert np.allclose(mech.jacobian([1, 1], th, T), mech.joint_jacobian([1, 1], th) @ T)


def test_transmission_check_is_scale_free():
    # det of T scaled to max |T_ij| = 1: no overflow for large entries, no false singular for small ones
    mech.validate_transmission(np.eye(2) * 1e200, 2)
    mech.validate_transmission(np.eye(3) * 1e-200, 3)
    with pytest.raises(mech.MechanismError):
        mech.validate_transmission(np.zeros((2, 2)), 2)
