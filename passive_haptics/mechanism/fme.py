"""Force manipulability ellipsoid (Section 3).

With brake torques τ = Jᵀ F (Eq. 5) and ‖τ‖ ≤ 1 N·m the endpoint forces fill
the ellipse Fᵀ J Jᵀ F ≤ 1 (Eq. 6). With M = J Jᵀ = U diag(λ1, λ2) Uᵀ,
λ1 ≥ λ2, the force ellipse has semi-axes 1/√λ2 (major, along u2) and 1/√λ1
(minor, along u1): the directions in which the arm moves least are the ones
in which it resists most.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class FME(NamedTuple):
    """Force manipulability ellipse (Eq. 6).

    semi_axes: (..., 2) [major, minor] in N per N·m of brake torque (inf at a singularity).
    directions: (..., 2, 2) unit vectors, row 0 along the major axis, row 1 the minor.
    """

    semi_axes: np.ndarray
    directions: np.ndarray


def _eig_sym2(M):
    # Closed form for a symmetric 2x2: faster than np.linalg.eigh over big grids.
    a, b, c = M[..., 0, 0], M[..., 0, 1], M[..., 1, 1]
    mean = 0.5 * (a + c)
    radius = np.hypot(0.5 * (a - c), b)
    psi = 0.5 * np.arctan2(2.0 * b, a - c)  # direction of the larger eigenvalue
    return mean + radius, np.maximum(mean - radius, 0.0), psi


def force_metric(jacobian) -> np.ndarray:
    """M = J Jᵀ (..., 2, 2), the quadratic form of the FME, Eq. 6 (N·m / N)²."""
    J = np.asarray(jacobian, dtype=float)
    return J @ np.swapaxes(J, -1, -2)


def fme(jacobian) -> FME:
    """Semi-axes and directions of the force ellipse Fᵀ J Jᵀ F ≤ 1 (Eq. 6).

    ``jacobian``: (..., 2, n) with respect to the brake coordinates, m/rad.
    """
    lam1, lam2, psi = _eig_sym2(force_metric(jacobian))
    with np.errstate(divide="ignore"):
        major = 1.0 / np.sqrt(lam2)
        minor = 1.0 / np.sqrt(lam1)
    c, s = np.cos(psi), np.sin(psi)
    u_minor = np.stack([c, s], axis=-1)
    u_major = np.stack([-s, c], axis=-1)
    return FME(np.stack([major, minor], axis=-1), np.stack([u_major, u_minor], axis=-2))


def isotropy(jacobian) -> np.ndarray:
    """FME isotropy σ_min/σ_max ∈ [0, 1] (1: circle, 0: singular), from Eq. 6."""
    lam1, lam2, _ = _eig_sym2(force_metric(jacobian))
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(lam1 > 0, np.sqrt(lam2 / np.where(lam1 > 0, lam1, 1.0)), 0.0)


def manipulability(jacobian) -> np.ndarray:
    """Yoshikawa measure √det(J Jᵀ) in m²/rad²; the force ellipse of Eq. 6 has area π / it."""
    lam1, lam2, _ = _eig_sym2(force_metric(jacobian))
    return np.sqrt(lam1 * lam2)
