"""The Fig. 9 verdict of one Jacobian, plain floats, any mechanism (Section 5, Eq. 9).

The general path it agrees with (within ``kernels.BOUND`` on its floats, the same answer away from the
tolerance ``TANGENT_TOL``; ``tests/test_kernels.py``) is ``guidance.guidance_verdict``, whose docstring
gives the meaning of each field.
"""

from __future__ import annotations

import math

# A signed tangent within this of the wall's surface (|t · n_s| ≤ TANGENT_TOL) runs along it.
TANGENT_TOL = 1e-9


def sign(x: float) -> float:
    """sgn x as a float (0.0 at 0)."""
    return float((x > 0) - (x < 0))


def verdict(J, wall_normal, tau_h, curvature):
    """(tangents, normals, signs, signed_tangents, outward, possible, bend) of ``guidance_verdict`` for one J.

    J: 2 × n rows (m/rad); wall_normal: n_s, any length; tau_h: n torques (N·m); curvature: n rows
    d²x/dβ_i² (m/rad²). Per SDOF line i (column J_i):

    t_i = J_i / ‖J_i‖ (NaN for J_i = 0), n_i = (−t_iy, t_ix), s_i = sgn τ_Hi, a_i = s_i t_i (0 for a NaN t_i),
    along_i = a_i · n̂_s, bend_i = x''_i · n̂_s, outward_i = along_i > tol, or |along_i| ≤ tol, s_i ≠ 0 and
    bend_i ≥ −tol (Fig. 7: along the wall the bend decides); possible = any outward_i.

    >>> import math
    >>> from passive_haptics.mechanism.kernels import two_link
    >>> q = (math.pi / 4, math.pi / 2)
    >>> _, J = two_link.endpoint_and_jacobian(1.0, 1.0, *q)
    >>> v = verdict(J, (0.0, 1.0), (1.0, 1.0), two_link.sdof_curvature(1.0, 1.0, *q))  # Fig. 7(a)
    >>> v[4], v[5]
    ([False, False], False)
    """
    nx, ny = wall_normal[0], wall_normal[1]
    scale = math.sqrt(nx * nx + ny * ny)
    nx, ny = nx / scale, ny / scale
    tangents, normals, signs, signed, outward, bend = [], [], [], [], [], []
    for (jx, jy), tau, (ax, ay) in zip(zip(J[0], J[1]), tau_h, curvature):
        norm = math.sqrt(jx * jx + jy * jy)
        tx, ty = (jx / norm, jy / norm) if norm > 0 else (math.nan, math.nan)
        s = sign(tau)
        a = (0.0, 0.0) if norm == 0 else (s * tx, s * ty)
        along = a[0] * nx + a[1] * ny
        b = ax * nx + ay * ny
        tangents.append((tx, ty))
        normals.append((-ty, tx))
        signs.append(s)
        signed.append(a)
        bend.append(b)
        outward.append(along > TANGENT_TOL or (abs(along) <= TANGENT_TOL and s != 0 and b >= -TANGENT_TOL))
    return tangents, normals, signs, signed, outward, any(outward), bend
