"""The passive planner's tick for two brakes, plain floats, one state (Sections 2 and 4; Eqs. 3-5, 8).

Any mechanism with two brakes (the 2-link, the tendon-coupled arm): J is its 2 × 2 Jacobian w.r.t. the brake
coordinates, m/rad, as rows ((j00, j01), (j10, j11)). The general paths these agree with (within
``kernels.BOUND`` of their scale, ``tests/test_kernels.py``): ``passive.reference_forces``, ``passive_cone``,
``is_displayable``, ``approximate_force``, ``passive_constraint`` and ``planner.plan_brake_torques_batch``.
``determinant`` and ``reference_forces`` use only arithmetic, so ``passive`` calls them on numpy arrays too.
"""

from __future__ import annotations

import math

# Relative tolerance for "on the boundary of the cone": a force along a reference force (one brake torque
# exactly 0) must count as displayable despite rounding.
CONE_TOL = 1e-9
# |det J| at or below this times ‖J‖² is too near a singular configuration for J⁻ᵀ (``plan`` returns None).
SINGULAR_TOL = 1e-9


def determinant(J):
    """det J = j00 j11 − j01 j10."""
    (j00, j01), (j10, j11) = J
    return j00 * j11 - j01 * j10


def reference_forces(J, det):
    """The reference forces A, B, C, D, N (Section 4, Fig. 5): F = J⁻ᵀ τ (Eq. 5 inverted) for the paper's torques
    τ_A = (0, −1), τ_B = (+1, 0), τ_C = (0, +1), τ_D = (−1, 0). With J⁻ᵀ = [[j11, −j10], [−j01, j00]] / det:

    A = (j10, −j00) / det,  B = (j11, −j01) / det,  C = −A,  D = −B.

    >>> A, B, C, D = reference_forces([[-2.0, -1.0], [0.0, -1.0]], 2.0)
    >>> A, B
    ((0.0, 1.0), (-0.5, 0.5))
    """
    (j00, j01), (j10, j11) = J
    ax, ay = j10 / det, -j00 / det
    bx, by = j11 / det, -j01 / det
    return (ax, ay), (bx, by), (-ax, -ay), (-bx, -by)


def cone_mask(s1: int, s2: int):
    """Which of A, B, C, D bound the passive cone of the sign pattern (s1, s2) (Section 4, Eq. 3).

    A moving brake i (s_i ≠ 0) allows s_i τ_i ≤ 0; the reference force with brake i released bounds the cone
    when brake i moves and the other brake's torque in it is allowed: A (τ2 = −1) needs s1 ≠ 0 and s2 ≥ 0,
    B (τ1 = +1) s2 ≠ 0 and s1 ≤ 0, C (τ2 = +1) s1 ≠ 0 and s2 ≤ 0, D (τ1 = −1) s2 ≠ 0 and s1 ≥ 0.
    """
    return (s1 != 0 and s2 >= 0, s2 != 0 and s1 <= 0, s1 != 0 and s2 <= 0, s2 != 0 and s1 >= 0)


def brake(qd: float, tcd: float, th: float, delta: float):
    """(τ_C, capacity, mode label) of one joint from θ̇, τ_Cd, τ_H (N·m) and the stick band δ (rad/s), Eqs. 3-4.

    Slip (|θ̇| ≥ δ, θ̇ ≠ 0): τ_C = τ_Cd if sgn θ̇ ≠ sgn τ_Cd, else released (Eq. 3). Stick: τ_C = −τ_H if
    sgn τ_H ≠ sgn τ_Cd, bounded by the capacity |τ_Cd| (past it the joint breaks away, τ_C = τ_Cd), else
    released (Eq. 4). τ_Cd = 0: free. The labels are ``modes.BrakeMode``'s.
    """
    if tcd == 0.0:
        return 0.0, 0.0, "free"
    if qd != 0.0 and abs(qd) >= delta:
        if _sign(qd) != _sign(tcd):
            return tcd, abs(tcd), "slip"
        return 0.0, 0.0, "released"
    if _sign(th) != _sign(tcd):
        if abs(th) > abs(tcd):
            return tcd, abs(tcd), "slip"
        return -th, abs(tcd), "stick"
    return 0.0, 0.0, "released"


def _sign(x: float) -> int:
    return (x > 0) - (x < 0)


def plan(J, qdot, tau_h, force, delta: float, strategy: str):
    """One planner tick (``planner.plan_brake_torques``'s fields, the modes as labels), or None near a singular J.

    J: rows of floats (m/rad); qdot: θ̇ (rad/s); tau_h: τ_H (N·m); force: F_Cd (N); delta: δ (rad/s); strategy:
    ``"nearest_reference"`` or ``"projection"``. Displayable (Eq. 8): s_i (Jᵀ F)_i ≤ tol for both brakes.
    Otherwise the approximation along a bounding reference force e (Section 4): nearest in angle, scaled by
    max(F · ê, 0) / ‖e‖ (``nearest_reference``), or the one of the largest torque gain τ_e · Jᵀ F, scaled by that
    gain (``projection``: e's torque has unit norm). Then τ_Cd = Jᵀ F (Eq. 5), rounding noise zeroed, and Eqs. 3-4.

    Returns (torque, capacity, modes, displayable, force, angle_error, desired_torque, reference_forces,
    cone_mask, edge), the per-brake fields as pairs.
    """
    (j00, j01), (j10, j11) = J
    det = determinant(J)
    scale_j = j00 * j00 + j01 * j01 + j10 * j10 + j11 * j11
    if not abs(det) > SINGULAR_TOL * scale_j:
        return None
    q1, q2 = qdot
    fx, fy = force
    s1 = _sign(q1) if abs(q1) >= delta else 0
    s2 = _sign(q2) if abs(q2) >= delta else 0
    refs = reference_forces(J, det)
    mask = cone_mask(s1, s2)
    t1 = fx * j00 + fy * j10
    t2 = fx * j01 + fy * j11
    fnorm = math.hypot(fx, fy)
    tol = CONE_TOL * math.sqrt(scale_j) * fnorm
    inside = s1 * t1 <= tol and s2 * t2 <= tol
    edge = -1
    angle_error = 0.0
    if inside:
        gx, gy = fx, fy
    else:
        best_cos, nearest = -2.0, -1
        for k in range(4):
            if mask[k]:
                ex, ey = refs[k]
                c = (ex * fx + ey * fy) / (math.hypot(ex, ey) * fnorm)
                if c > best_cos:
                    best_cos, nearest = c, k
        edge = nearest
        ex, ey = refs[edge]
        if strategy == "nearest_reference":
            en = math.hypot(ex, ey)
            g = max((ex * fx + ey * fy) / en, 0.0) / en
        else:
            gains = (-t2, t1, t2, -t1)  # τ_e · Jᵀ F for the torques of A..D
            best = max((gains[k], k) for k in range(4) if mask[k])
            if best[0] > 0:
                edge = best[1]
                ex, ey = refs[edge]
                best_cos = (ex * fx + ey * fy) / (math.hypot(ex, ey) * fnorm)
            g = max(best[0], 0.0)
        gx, gy = g * ex, g * ey
        angle_error = math.acos(max(-1.0, min(1.0, best_cos)))
    d1 = gx * j00 + gy * j10
    d2 = gx * j01 + gy * j11
    # a force along a reference force leaves its released brake at exactly 0, not at rounding noise
    noise = CONE_TOL * math.sqrt(scale_j) * math.hypot(gx, gy)
    if abs(d1) <= noise:
        d1 = 0.0
    if abs(d2) <= noise:
        d2 = 0.0
    b1 = brake(q1, d1, tau_h[0], delta)
    b2 = brake(q2, d2, tau_h[1], delta)
    return ((b1[0], b2[0]), (b1[1], b2[1]), (b1[2], b2[2]), inside, (gx, gy), angle_error, (d1, d2), refs, mask,
            edge)
