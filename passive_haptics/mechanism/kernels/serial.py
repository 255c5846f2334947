"""A planar serial arm of n links, plain floats, one configuration (Section 3, Eq. 10).

Brake coordinates β (rad), θ = T β with ``transmission`` T given as a list of rows (None or []: the
brakes on the joints, T = I); link m points along φ_m = θ_1 + ... + θ_m. The general paths these agree
with (within ``kernels.BOUND``, ``tests/test_kernels.py``): ``kinematics.joint_angles``,
``joint_positions``, ``forward_kinematics`` and ``jacobian``. Two links on their joints take the closed
form of ``two_link``.
"""

from __future__ import annotations

import math

from . import two_link


def _on_joints(transmission) -> bool:
    return transmission is None or len(transmission) == 0


def theta_of(beta, transmission=None) -> list[float]:
    """Joint angles θ = T β (rad), Eq. 10 for the tendon-coupled arm."""
    if _on_joints(transmission):
        return [float(b) for b in beta]
    n = len(beta)
    return [sum(transmission[i][j] * beta[j] for j in range(n)) for i in range(n)]


def _links_xy(links, theta):
    """Each link as a vector l_m (cos φ_m, sin φ_m): the lists of its x and y components, m."""
    phi, lx, ly = 0.0, [], []
    for length, angle in zip(links, theta):
        phi += angle
        lx.append(length * math.cos(phi))
        ly.append(length * math.sin(phi))
    return lx, ly


def joint_points(links, beta, transmission=None) -> list[tuple[float, float]]:
    """The base, every joint and the endpoint (x, y) in m, p_k = Σ_{m≤k} l_m (cos φ_m, sin φ_m), for a display
    drawing the arm 30-60 times a second (``joint_positions`` of θ = T β).

    >>> import math
    >>> [(round(x, 3) + 0.0, round(y, 3) + 0.0) for x, y in joint_points([1.0, 1.0], [math.pi / 4, math.pi / 2])]
    [(0.0, 0.0), (0.707, 0.707), (0.0, 1.414)]
    """
    x = y = 0.0
    out = [(0.0, 0.0)]
    for dx, dy in zip(*_links_xy(links, theta_of(beta, transmission))):
        x, y = x + dx, y + dy
        out.append((x, y))
    return out


def endpoint_and_jacobian(links, beta, transmission=None) -> tuple[tuple[float, float], list[list[float]]]:
    """Endpoint (x, y) in m and J_β = J_θ T (2 × n, m/rad, a list of rows); the per-tick path of the 1 kHz nodes.

    Column j of J_θ turns the links from j outwards about joint j: J_θ,j = Σ_{m≥j} l_m (−sin φ_m, cos φ_m).

    >>> import math
    >>> p, J = endpoint_and_jacobian([1.0, 1.0], [math.pi / 4, math.pi / 2])
    >>> [round(c, 3) + 0.0 for c in p], [[round(c, 3) + 0.0 for c in row] for row in J]
    ([0.0, 1.414], [[-1.414, -0.707], [0.0, -0.707]])
    """
    on_joints = transmission is None or len(transmission) == 0
    if on_joints and len(links) == 2:
        return two_link.endpoint_and_jacobian(links[0], links[1], float(beta[0]), float(beta[1]))
    lx, ly = _links_xy(links, theta_of(beta, transmission))
    n = len(lx)
    jx, jy = [0.0] * n, [0.0] * n
    sx = sy = 0.0
    for j in range(n - 1, -1, -1):
        sx += lx[j]
        sy += ly[j]
        jx[j], jy[j] = -sy, sx
    if not on_joints:
        jx = [sum(jx[i] * transmission[i][j] for i in range(n)) for j in range(n)]
        jy = [sum(jy[i] * transmission[i][j] for i in range(n)) for j in range(n)]
    return (sx, sy), [jx, jy]
