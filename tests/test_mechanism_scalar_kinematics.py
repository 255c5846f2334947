"""The plain-float per-tick kinematics agree with the vectorised library."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from passive_haptics.mechanism import cvt_transmission, endpoint_and_jacobian, forward_kinematics, jacobian

angles = st.floats(-np.pi, np.pi)


@given(st.integers(1, 4).flatmap(lambda n: st.tuples(st.lists(st.floats(0.05, 2.0), min_size=n, max_size=n),
                                                      st.lists(angles, min_size=n, max_size=n))))
@settings(max_examples=200, deadline=None)
def test_agrees_with_vectorised(case):
    links, beta = case
    (x, y), J = endpoint_and_jacobian(links, beta)
    np.testing.assert_allclose([x, y], forward_kinematics(links, beta), atol=1e-12)
    np.testing.assert_allclose(J, jacobian(links, beta), atol=1e-12)


@given(st.floats(0.2, 5.0), angles, angles)
@settings(max_examples=100, deadline=None)
def test_agrees_with_a_transmission(k, b1, b2):
    T = cvt_transmission(k)
    theta = T @ [b1, b2]
    (x, y), J = endpoint_and_jacobian([0.3, 0.25], [b1, b2], T.tolist())
    np.testing.assert_allclose([x, y], forward_kinematics([0.3, 0.25], theta), atol=1e-12)
    np.testing.assert_allclose(J, jacobian([0.3, 0.25], theta, T), atol=1e-12)


@given(st.integers(1, 4).flatmap(lambda n: st.tuples(st.lists(st.floats(0.05, 2.0), min_size=n, max_size=n),
                                                      st.lists(angles, min_size=n, max_size=n))),
       st.floats(0.2, 5.0))
@settings(max_examples=200, deadline=None)
def test_the_displays_arm_and_angles_agree_with_vectorised(case, k):
    """joint_points and theta_of (the live view's per-frame arm) against joint_positions and joint_angles."""
    from passive_haptics.mechanism import joint_angles, joint_points, joint_positions, theta_of

    links, beta = case
    T = cvt_transmission(k).tolist() if len(beta) == 2 else None
    np.testing.assert_allclose(theta_of(beta, T), joint_angles(beta, T), atol=1e-12)
    np.testing.assert_allclose(joint_points(links, beta, T), joint_positions(links, joint_angles(beta, T)), atol=1e-12)


@given(st.integers(2, 4).flatmap(lambda n: st.tuples(st.lists(st.floats(0.05, 2.0), min_size=n, max_size=n),
                                                      st.lists(angles, min_size=n, max_size=n))))
@settings(max_examples=200, deadline=None)
def test_the_displays_fme_agrees_with_the_vectorised_one(case):
    """fme_axes (one J, plain floats) against fme (Eq. 6): the same semi-axes and directions, inf at a singularity."""
    from passive_haptics.mechanism import fme, fme_axes

    links, beta = case
    J = jacobian(links, beta)
    e = fme(J)
    major, minor, u_major, u_minor = fme_axes(J.tolist())
    # as eigenvalues of J Jᵀ (λ = 1 / axis²): the major axis is 1/√λ2, ill-conditioned near a singularity
    lam = [1.0 / v ** 2 if np.isfinite(v) else 0.0 for v in (major, minor, *e.semi_axes)]
    assert abs(lam[1] - lam[3]) <= 1e-9 * lam[3] and abs(lam[0] - lam[2]) <= 1e-9 * lam[3], (lam, J)
    if lam[3] - lam[2] < 1e-6 * lam[3]:
        return  # isotropic: every direction is an axis
    # the same axes (an axis has no sign: where a ≈ c the closed form may pick either of its two eigenvectors)
    np.testing.assert_allclose(np.abs(np.sum(np.array([u_major, u_minor]) * e.directions, axis=1)), [1.0, 1.0], atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm([u_major, u_minor], axis=1), [1.0, 1.0], atol=1e-12)


def test_the_displays_fme_is_infinite_along_a_singular_direction():
    from passive_haptics.mechanism import fme_axes

    major, minor, _, _ = fme_axes([[0.0, 0.0], [1.0, 0.5]])  # a stretched-out arm: no force along the links
    assert major == float("inf") and 0 < minor < float("inf")
