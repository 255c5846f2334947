"""Adjustable reference forces (Section 6, Eq. 10, Fig. 11): the CVT ratio that turns one toward a force.

For the tendon-coupled arm, θ = T(k) β with T = [[1, 0], [−k, k]] (Eq. 10), the
reference forces of the pulley brake (brake 1, on θ1, released: τ_β,1 = 0) satisfy
τ_β = Tᵀ J_θᵀ F with τ_β,1 = τ_θ,1 − k τ_θ,2 = 0, so

    R_pulley(k) ∥ ± J_θ⁻ᵀ (k, 1)ᵀ,

a line through the endpoint that turns with k (Fig. 11) while the other pair,
J_θ⁻ᵀ (1, 0)ᵀ, keeps its direction. The desired force F lies on it when
k = τ_θ,1 / τ_θ,2 with τ_θ = J_θᵀ F. Over k > 0 the line sweeps the cone
between J_θ⁻ᵀ (0, 1)ᵀ and J_θ⁻ᵀ (1, 0)ᵀ monotonically (a linear map of the first
quadrant's directions), so the ratio in [k_min, k_max] closest to F is that k
clipped to the range, or, when F's line is outside the cone (τ_θ,1 τ_θ,2 < 0),
the better end of the range.
"""

from __future__ import annotations

import numpy as np


def pulley_reference_line(joint_jacobian, ratio):
    """Direction (unnormalised, (..., 2)) of the pulley brake's reference forces J_θ⁻ᵀ (k, 1)ᵀ at ratio k.

    ``joint_jacobian``: J_θ, (..., 2, 2), the 2-link Jacobian w.r.t. the joint angles θ.
    """
    J = np.asarray(joint_jacobian, dtype=float)
    k = np.asarray(ratio, dtype=float)
    rhs = np.stack([k, np.ones_like(k)], axis=-1)
    return np.linalg.solve(np.swapaxes(J, -1, -2), rhs[..., None])[..., 0]


def line_angle(a, b):
    """Angle (rad, in [0, π/2]) between the lines along vectors ``a`` and ``b`` (..., 2)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    cross = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    return np.arctan2(np.abs(cross), np.abs(np.sum(a * b, axis=-1)))


def cvt_ratio_toward(joint_jacobian, force_N, ratio_range) -> tuple[float, float]:
    """(k, angle): the ratio in ``ratio_range`` = (k_min, k_max) whose pulley reference forces lie closest
    to the force ``force_N`` (2,), and the angle (rad) left between the two lines (0 when k is inside).

    >>> import numpy as np
    >>> from passive_haptics.mechanism import joint_jacobian
    >>> J = joint_jacobian([1.0, 1.0], np.radians([45.0, 90.0]))
    >>> k, angle = cvt_ratio_toward(J, [-1.0, 0.0], (0.5, 4.0))   # F along −x: τ_θ ∥ (2, 1)
    >>> round(k, 6), round(angle, 9)
    (2.0, 0.0)
    >>> k, angle = cvt_ratio_toward(J, [0.0, 1.0], (0.5, 4.0))    # τ_θ ∥ (0, 1): k → 0, the range's end
    >>> k, round(angle, 3)
    (0.5, 0.322)
    """
    lo, hi = float(ratio_range[0]), float(ratio_range[1])
    F = np.asarray(force_N, dtype=float)
    a, b = np.swapaxes(np.asarray(joint_jacobian, dtype=float), -1, -2) @ F  # τ_θ = J_θᵀ F
    candidates = [lo, hi]
    if a * b > 0:
        candidates.insert(0, min(max(a / b, lo), hi))
    angles = line_angle(pulley_reference_line(joint_jacobian, np.array(candidates)), F)
    best = int(np.argmin(angles))
    return float(candidates[best]), float(angles[best])
