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
