"""Force manipulability ellipsoid (Section 3).

With brake torques τ = Jᵀ F (Eq. 5) and ‖τ‖ ≤ 1 N·m the endpoint forces fill
the ellipse Fᵀ J Jᵀ F ≤ 1 (Eq. 6). With M = J Jᵀ = U diag(λ1, λ2) Uᵀ,
λ1 ≥ λ2, the force ellipse has semi-axes 1/√λ2 (major, along u2) and 1/√λ1
(minor, along u1): the directions in which the arm moves least are the ones
in which it resists most.

The functions take a Jacobian from the validated ``kinematics.jacobian`` and
assume valid input (they are vectorised over millions of configurations).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .description import metric_jacobian


class FME(NamedTuple):
    """Force manipulability ellipse (Eq. 6).

    semi_axes: (..., 2) [major, minor] in N per N·m of brake torque (inf at a singularity).
    directions: (..., 2, 2) unit vectors, row 0 along the major axis, row 1 the minor.
    """

    semi_axes: np.ndarray
    directions: np.ndarray


def _metric_entries(jacobian):
    J = metric_jacobian(jacobian)  # a bare J as is; a ``BrakeKinematics`` in the metric of its brakes
    jx, jy = J[..., 0, :], J[..., 1, :]
    return (jx * jx).sum(-1), (jx * jy).sum(-1), (jy * jy).sum(-1)


def _eig_sym2(jacobian):
    """λ1 ≥ λ2 of J Jᵀ and the unit eigenvector u1 of λ1, closed form (no eigh, no trig)."""
    a, b, c = _metric_entries(jacobian)
    mean = 0.5 * (a + c)
    radius = np.hypot(0.5 * (a - c), b)
    lam1 = mean + radius
    # (λ1 − c, b) and (b, λ1 − a) are both eigenvectors; take the better conditioned one.
    first = a >= c
    ux = np.where(first, lam1 - c, b)
    uy = np.where(first, b, lam1 - a)
    norm = np.hypot(ux, uy)
    ok = norm > 0  # isotropic: any direction is an axis
    safe = np.where(ok, norm, 1.0)
    return lam1, np.maximum(mean - radius, 0.0), np.where(ok, ux / safe, 1.0), np.where(ok, uy / safe, 0.0)


def force_metric(jacobian) -> np.ndarray:
    """M = J Jᵀ (..., 2, 2), the quadratic form of the FME, Eq. 6 (N·m / N)²."""
    a, b, c = _metric_entries(jacobian)
    return np.stack([np.stack([a, b], -1), np.stack([b, c], -1)], -2)


def fme(jacobian) -> FME:
    """Semi-axes and directions of the force ellipse Fᵀ J Jᵀ F ≤ 1 (Eq. 6).

    ``jacobian``: (..., 2, n) with respect to the brake coordinates, m/rad.

    Example: the paper's θ = (45°, 90°), l1 = l2 = 1 m (Fig. 4). The force at
    the tip of the major axis lies on the ellipse of Eq. 6:

    >>> import numpy as np
    >>> from passive_haptics.mechanism import fme, force_metric, isotropy, jacobian
    >>> J = jacobian([1.0, 1.0], np.radians([45, 90]))
    >>> e = fme(J)
    >>> e.semi_axes.round(3).tolist()
    [1.618, 0.618]
    >>> e.directions.round(3).tolist()
    [[-0.23, 0.973], [0.973, 0.23]]
    >>> F = e.semi_axes[0] * e.directions[0]
    >>> round(float(F @ force_metric(J) @ F), 9)
    1.0
    >>> round(float(isotropy(J)), 3)
    0.382
    """
    lam1, lam2, c, s = _eig_sym2(jacobian)
    with np.errstate(divide="ignore"):
        major = 1.0 / np.sqrt(lam2)
        minor = 1.0 / np.sqrt(lam1)
    u_minor = np.stack([c, s], axis=-1)
    u_major = np.stack([-s, c], axis=-1)
    return FME(np.stack([major, minor], axis=-1), np.stack([u_major, u_minor], axis=-2))


def fme_axes(jacobian) -> tuple[float, float, tuple[float, float], tuple[float, float]]:
    """``fme`` of ONE 2 × n Jacobian in plain floats: (major, minor) semi-axes in N per N·m (Eq. 6; inf at a
    singularity) and their unit directions, by the same closed form (``_eig_sym2``), without numpy's per-call
    cost: for a display drawing the FME 30-60 times a second.

    >>> import math
    >>> from passive_haptics.mechanism import fme_axes
    >>> J = [[-math.sqrt(2), -math.sqrt(0.5)], [0.0, -math.sqrt(0.5)]]   # θ = (45°, 90°), l1 = l2 = 1 m (Fig. 4)
    >>> major, minor, u_major, u_minor = fme_axes(J)
    >>> round(major, 3), round(minor, 3), [round(c, 3) for c in u_major]
    (1.618, 0.618, [-0.23, 0.973])
    """
    jx, jy = jacobian[0], jacobian[1]
    a = sum(v * v for v in jx)
    b = sum(v * w for v, w in zip(jx, jy))
    c = sum(w * w for w in jy)
    mean = 0.5 * (a + c)
    radius = math.hypot(0.5 * (a - c), b)
    lam1, lam2 = mean + radius, max(mean - radius, 0.0)
    ux, uy = (lam1 - c, b) if a >= c else (b, lam1 - a)
    norm = math.hypot(ux, uy)
    ux, uy = (ux / norm, uy / norm) if norm > 0 else (1.0, 0.0)
    major = 1.0 / math.sqrt(lam2) if lam2 > 0 else math.inf
    minor = 1.0 / math.sqrt(lam1) if lam1 > 0 else math.inf
    return major, minor, (-uy, ux), (ux, uy)


def isotropy(jacobian) -> np.ndarray:
    """FME isotropy σ_min/σ_max ∈ [0, 1] (1: circle, 0: singular), from Eq. 6."""
    lam1, lam2, _, _ = _eig_sym2(jacobian)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(lam1 > 0, np.sqrt(lam2 / np.where(lam1 > 0, lam1, 1.0)), 0.0)


def manipulability(jacobian) -> np.ndarray:
    """Yoshikawa measure √det(J Jᵀ) in m²/rad²; the force ellipse of Eq. 6 has area π / it."""
    lam1, lam2, _, _ = _eig_sym2(jacobian)
    return np.sqrt(lam1 * lam2)
