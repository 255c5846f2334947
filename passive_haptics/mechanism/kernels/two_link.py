"""The 2-link arm in closed form, plain floats, one configuration (Section 3, Eq. 2).

Joint angles q1, q2 (rad), link lengths l1, l2 (m), brakes on the joints; c1 = cos q1,
s1 = sin q1, c12 = cos(q1 + q2), s12 = sin(q1 + q2). The general paths these agree with
(within ``kernels.BOUND``, ``tests/test_kernels.py``): ``kinematics.forward_kinematics``,
``kinematics.jacobian``, ``kinematics.sdof_acceleration`` and ``device.dynamics.ArmDynamics``.
"""

from __future__ import annotations

import math


def endpoint_and_jacobian(l1: float, l2: float, q1: float, q2: float):
    """Endpoint (x, y) in m and J (2 × 2, m/rad) as lists of rows (Section 3):

    x = l1 c1 + l2 c12,  y = l1 s1 + l2 s12,  J = [[−l1 s1 − l2 s12, −l2 s12], [l1 c1 + l2 c12, l2 c12]].

    >>> import math
    >>> p, J = endpoint_and_jacobian(1.0, 1.0, math.pi / 4, math.pi / 2)
    >>> [round(c, 3) + 0.0 for c in p], [[round(c, 3) + 0.0 for c in row] for row in J]
    ([0.0, 1.414], [[-1.414, -0.707], [0.0, -0.707]])
    """
    q12 = q1 + q2
    l2c12, l2s12 = l2 * math.cos(q12), l2 * math.sin(q12)
    x = l1 * math.cos(q1) + l2c12
    y = l1 * math.sin(q1) + l2s12
    return (x, y), [[-y, -l2s12], [x, l2c12]]


def sdof_curvature(l1: float, l2: float, q1: float, q2: float):
    """d²x/dβ_i² (m/rad²) of each SDOF line, rows i = 1, 2 (Fig. 8; ``sdof_acceleration`` with T = I).

    With brake i alone free the endpoint runs on a circle about joint i at unit rate: x'' = −(P − joint i),
    row 1 = −(l1 c1 + l2 c12, l1 s1 + l2 s12), row 2 = −(l2 c12, l2 s12).

    >>> import math
    >>> [[round(c, 3) + 0.0 for c in row] for row in sdof_curvature(1.0, 1.0, math.pi / 4, math.pi / 2)]
    [[0.0, -1.414], [0.707, -0.707]]
    """
    q12 = q1 + q2
    l2c12, l2s12 = l2 * math.cos(q12), l2 * math.sin(q12)
    return (-(l1 * math.cos(q1) + l2c12), -(l1 * math.sin(q1) + l2s12)), (-l2c12, -l2s12)


class TwoLinkDynamics:
    """M(q) and h(q, q̇) of the 2-link arm (Eq. 2 generalised, ``device.dynamics``), its constants formed once.

    links_m, com_m: lengths and centre-of-mass distances from the proximal joint, m; masses_kg, kg;
    inertia_com_kg_m2: inertias about the centres of mass, kg·m². With K = m2 l1 c2 cos q2, S = m2 l1 c2 sin q2:

    M22 = I2 + m2 c2²,  M12 = M22 + K,  M11 = I1 + m1 c1² + m2 l1² + M22 + 2 K,
    h = (−S (2 q̇1 + q̇2) q̇2, S q̇1²).
    """

    __slots__ = ("m11_const", "m22", "m2_l1_c2")

    def __init__(self, links_m, masses_kg, com_m, inertia_com_kg_m2):
        l1 = links_m[0]
        m1, m2 = masses_kg
        c1, c2 = com_m
        i1, i2 = inertia_com_kg_m2
        self.m22 = i2 + m2 * c2 * c2
        self.m11_const = i1 + m1 * c1 * c1 + m2 * l1 * l1 + self.m22
        self.m2_l1_c2 = m2 * l1 * c2

    def mass_matrix(self, q2_rad: float):
        """(M11, M12, M22), kg·m² (M depends on q2 only)."""
        k = self.m2_l1_c2 * math.cos(q2_rad)
        return self.m11_const + 2 * k, self.m22 + k, self.m22

    def bias(self, q2_rad: float, qd1: float, qd2: float):
        """(h1, h2): the Coriolis and centrifugal torques, N·m."""
        s = self.m2_l1_c2 * math.sin(q2_rad)
        return -s * (2 * qd1 + qd2) * qd2, s * qd1 * qd1


def kinetic_energy(m11: float, m12: float, m22: float, v1: float, v2: float) -> float:
    """T = ½ vᵀ M v (J) for M = [[m11, m12], [m12, m22]] (kg·m²) and joint velocities v (rad/s)."""
    return 0.5 * (m11 * v1 * v1 + 2 * m12 * v1 * v2 + m22 * v2 * v2)
