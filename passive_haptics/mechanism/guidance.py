"""Path guidance along a virtual wall (Section 5): SDOF lines, Eq. 9, Fig. 9, Fig. 7.

SDOF line i is the endpoint path traced when brake i alone is free and every
other brake is locked. Its unit tangent is t_i = J_i / ‖J_i‖ (J_i the i-th
column of the Jacobian w.r.t. the brake coordinates) and its normal
n_i = R(+90°) t_i, which is the direction of the reference forces with brake i
released. With this indexing the factor k_i of Eq. 9, v_r = Σ k_i t_i, is
‖J_i‖ β̇_i and carries the sign of the joint velocity, as the paper states;
for the 2-link, SDOF1 is the circle about joint 1 (the paper's path cd in
Fig. 8) and SDOF2 the circle of radius l2 about joint 2.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .errors import MechanismError
from .kinematics import forward_kinematics, jacobian as brake_jacobian, joint_angles
from .passive import FREE, RELEASED, SLIP, STICK, passive_constraint

TANGENT_TOL = 1e-9


class SDOFLines(NamedTuple):
    """tangents, normals: (..., n, 2) unit vectors t_i and n_i = R(+90°) t_i (NaN where J_i = 0)."""

    tangents: np.ndarray
    normals: np.ndarray


def sdof_tangents(jacobian) -> SDOFLines:
    """Unit tangents and normals of the SDOF lines (Fig. 8) from J (..., 2, n) in m/rad."""
    J = np.asarray(jacobian, dtype=float)
    cols = np.swapaxes(J, -1, -2)
    norm = np.sqrt((cols**2).sum(-1, keepdims=True))
    with np.errstate(invalid="ignore", divide="ignore"):
        t = np.where(norm > 0, cols / norm, np.nan)
    return SDOFLines(t, np.stack([-t[..., 1], t[..., 0]], axis=-1))


def sdof_coefficients(jacobian, velocity) -> np.ndarray:
    """Factors k (..., n) of Eq. 9, v_r = Σ k_i t_i, for an endpoint velocity (..., 2) in m/s.

    Two brakes: the unique solution (NaN where t1 ∥ t2). More: the minimum-norm one.
    k_i is in m/s; k_i = ‖J_i‖ β̇_i when v_r = J β̇.
    """
    t = sdof_tangents(jacobian).tangents  # (..., n, 2)
    v = np.asarray(velocity, dtype=float)
    A = np.swapaxes(t, -1, -2)  # (..., 2, n): columns t_i
    G = A @ np.swapaxes(A, -1, -2)
    det = G[..., 0, 0] * G[..., 1, 1] - G[..., 0, 1] * G[..., 1, 0]
    with np.errstate(invalid="ignore", divide="ignore"):
        ok = det > TANGENT_TOL
        inv = np.stack([np.stack([G[..., 1, 1], -G[..., 0, 1]], -1),
                        np.stack([-G[..., 1, 0], G[..., 0, 0]], -1)], -2) / np.where(ok, det, np.nan)[..., None, None]
    w = (inv @ v[..., None])[..., 0]
    return (np.swapaxes(A, -1, -2) @ w[..., None])[..., 0]


class GuidanceVerdict(NamedTuple):
    """Fig. 9 verdict; arrays (..., n) per SDOF line unless noted.

    tangents, normals: the SDOF lines (see ``sdof_tangents``).
    signs: sign of k_i, set by the human torque τ_Hi (0: that brake coordinate does not move).
    signed_tangents: signs · tangents, the directions the endpoint can take (..., n, 2).
    outward: the signed tangent leaves the wall (or runs along it while bending outwards).
    possible: (...) guidance possible — some signed tangent does not point into the wall.
    """

    tangents: np.ndarray
    normals: np.ndarray
    signs: np.ndarray
    signed_tangents: np.ndarray
    outward: np.ndarray
    possible: np.ndarray


def guidance_verdict(jacobian, wall_normal, tau_h, curvature=None) -> GuidanceVerdict:
    """Locking guard of Section 5: decompose along the SDOF tangents (Eq. 9) and apply Fig. 9.

    jacobian: (..., 2, n) m/rad; wall_normal: (..., 2) outward wall normal n_s;
    tau_h: (..., n) human torques N·m (their signs set the signs of k_i);
    curvature: optional (..., n, 2) from ``kinematics.sdof_acceleration``, m/rad²,
    deciding a tangent that runs exactly along the wall (Fig. 7: the stick-mode
    circle is tangent to the wall, and bends into it in (a), out of it in (b)).
    Guidance is possible unless every signed tangent points into the wall.
    """
    lines = sdof_tangents(jacobian)
    n_s = np.asarray(wall_normal, dtype=float)
    n_s = n_s / np.sqrt((n_s**2).sum(-1, keepdims=True))
    signs = np.sign(np.asarray(tau_h, dtype=float))
    signed = np.nan_to_num(lines.tangents) * signs[..., None]
    along = (signed * n_s[..., None, :]).sum(-1)
    outward = along > TANGENT_TOL
    if curvature is not None:
        bend = (np.asarray(curvature, dtype=float) * n_s[..., None, :]).sum(-1)
        outward |= (np.abs(along) <= TANGENT_TOL) & (signs != 0) & (bend > TANGENT_TOL)
    return GuidanceVerdict(lines.tangents, lines.normals, signs, signed, outward, np.any(outward, axis=-1))


class GuidanceRun(NamedTuple):
    """Quasi-static guidance run, one row per step (``steps`` rows).

    endpoint: (steps, 2) m, at the start of each step; penetration: (steps,) m ≥ 0;
    modes: (steps, n) FREE/SLIP/STICK/RELEASED; velocity: (steps, n) brake-coordinate
    velocities rad/s; brake_torque, human_torque: (steps, n) N·m; beta: (steps, n) rad;
    locked: every brake stuck while penetrating at some step; locked_step: the first such step (−1: never).
    """

    endpoint: np.ndarray
    penetration: np.ndarray
    modes: np.ndarray
    velocity: np.ndarray
    brake_torque: np.ndarray
    human_torque: np.ndarray
    beta: np.ndarray
    locked: bool
    locked_step: int


def simulate_guidance(links, beta0, wall_point, wall_normal, *, human_force=None, human_torque=None,
                      stiffness: float = 1000.0, damping=1.0, dt: float = 1e-3, steps: int = 600,
                      delta: float = 1e-3, transmission=None) -> GuidanceRun:
    """Quasi-static wall following with brakes (Section 5, Fig. 7).

    Per step: penetration d = max(0, (p_w − x) · n_s) (m), desired force
    F_Cd = k d n_s (Eq. 1 generalised), τ_Cd = Jᵀ F_Cd (Eq. 5), brake capacity
    from the passive constraint with the previous velocity (Eqs. 3-4, one
    sample late like a real loop). Inertia is neglected: a brake is Coulomb
    friction of that capacity, so a joint sticks while |τ_H| ≤ capacity and
    otherwise moves at β̇ = (τ_H − sgn(τ_H) capacity) / b; a velocity inside the
    stick band δ counts as stuck. Then β ← β + β̇ dt.

    links (n,) m; beta0 (n,) brake coordinates rad; wall_point (2,) m; wall_normal (2,)
    outward; human_force (2,) N (constant, τ_H = Jᵀ F_H) or human_torque (n,) N·m;
    stiffness N/m; damping N·m·s/rad (scalar or per brake); dt s; delta rad/s.
    """
    if (human_force is None) == (human_torque is None):
        raise MechanismError("human", "give exactly one of human_force and human_torque")
    n_s = np.asarray(wall_normal, dtype=float)
    nn = float(np.hypot(*n_s))
    if not nn > 0:
        raise MechanismError("wall_normal", "must be a non-zero vector")
    n_s = n_s / nn
    p_w = np.asarray(wall_point, dtype=float)
    beta = np.array(beta0, dtype=float)
    n = beta.shape[0]
    b = np.broadcast_to(np.asarray(damping, dtype=float), (n,))
    qdot = np.zeros(n)
    out = {k: np.zeros((steps, n)) for k in ("velocity", "brake_torque", "human_torque", "beta")}
    endpoint = np.zeros((steps, 2))
    penetration = np.zeros(steps)
    modes = np.zeros((steps, n), dtype=np.int8)
    locked_step = -1
    for k in range(steps):
        theta = joint_angles(beta, transmission)
        x = forward_kinematics(links, theta)
        J = brake_jacobian(links, theta, transmission)
        d = max(0.0, float((p_w - x) @ n_s))
        tau_h = np.asarray(human_torque, dtype=float) if human_force is None else J.T @ np.asarray(human_force, float)
        pc = passive_constraint(qdot, J.T @ (stiffness * d * n_s), tau_h, delta)
        excess = np.abs(tau_h) - pc.capacity
        new = np.where(excess > 0, np.sign(tau_h) * excess / b, 0.0)
        stuck = np.abs(new) < delta
        new[stuck] = 0.0
        engaged = pc.capacity > 0
        mode = np.where(engaged, np.where(stuck, STICK, SLIP), np.where(pc.mode == FREE, FREE, RELEASED))
        torque = np.where(stuck, -tau_h, -np.sign(tau_h) * np.minimum(pc.capacity, np.abs(tau_h)))
        if locked_step < 0 and d > 0 and stuck.all():
            locked_step = k
        endpoint[k], penetration[k], modes[k] = x, d, mode
        out["velocity"][k], out["brake_torque"][k] = new, np.where(engaged | stuck, torque, 0.0)
        out["human_torque"][k], out["beta"][k] = tau_h, beta
        beta = beta + new * dt
        qdot = new
    return GuidanceRun(endpoint, penetration, modes, out["velocity"], out["brake_torque"],
                       out["human_torque"], out["beta"], locked_step >= 0, locked_step)
