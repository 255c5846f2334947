"""Closed-chain dynamics of the five-bar with brakes on any of its joints (the simulated device's physics).

Generalised coordinates: the endpoint itself, q = P (m). The chain's other angles follow from P by the
closed-form inverse kinematics (``mechanism.fivebar``) in the working modes of the initial pose, so the
loop-closure constraint holds exactly at every step (no constraint drift, nothing to project), and every
joint turns at θ̇_i = g_i(P) · v (F1 of ``mechanism.fivebar``). Horizontal plane, no gravity.

Kinetic energy, per link (leg k: proximal link about its base, distal link from the elbow, com at c
along the link, ω the absolute angular rate) and the handle mass m_h at P:

    T = ½ Σ_k [ I_B,k α̇_k² + m_d,k ‖v_c,k‖² + I_d,k φ̇_k² ] + ½ m_h ‖v‖²,
    I_B = I_p + m_p c_p²,  v_c,k = a_k α̇_k u'(α_k) + c_d,k φ̇_k u'(φ_k) = C_k v,
    C_k = a_k u'(α_k) g_αkᵀ + c_d,k u'(φ_k) g_φkᵀ,

so M(P) = Σ_k [ I_B g_α g_αᵀ + m_d C_kᵀ C_k + I_d g_φ g_φᵀ ] + m_h I (2 × 2, SPD away from type-1
singularities). By Kane's method (d'Alembert with the partial velocities g_α, g_φ, C_k) the equations
of motion are

    M(P) v̇ + h(P, v) = F_H + Σ_i τ_i g_i − D(P) v,                                        (D1)
    h = Σ_k [ I_B α̈⁰_k g_α + m_d C_kᵀ a⁰_c,k + I_d φ̈⁰_k g_φ ],
    a⁰_c,k = a_k (α̈⁰ u'(α) − α̇² u(α)) + c_d (φ̈⁰ u'(φ) − φ̇² u(φ)),

with α̈⁰, φ̈⁰ the angular accelerations at v̇ = 0 (``fivebar.second_rates``), D = Σ_j d_j g_j g_jᵀ the
viscous damping d_j of all five joints, F_H the user's endpoint force and τ_i the torque of brake i
(virtual work: τ_i θ̇_i = (τ_i g_i) · v).

Brakes: the time-stepping (implicit) Coulomb law of ``device/dynamics.py``, on the braked joints'
rates g_i · v⁺ instead of coordinates. Over a step h with A = M + h D and b = M v + h (F_H − h(P, v)),
semi-implicit Euler with the brake impulses p_i = h τ_i taken at the end of the step:

    A v⁺ = b + Σ_i p_i g_i,   p_i = −h c_i sgn(g_i · v⁺) (slip) or |p_i| ≤ h c_i, g_i · v⁺ = 0 (stick),

which is the optimality condition of the strictly convex problem (C1) of ``mechanism.coulomb``:
v⁺ = argmin ½ uᵀ A u − bᵀ u + h Σ c_i |g_i · u|. With redundant brakes (m > 2 rates, 2 degrees of
freedom) the friction problem has more constraints than unknowns, but the minimiser — the motion — is
unique, so the step is physical (each brake's power τ_i (g_i · v⁺) = −c_i |g_i · v⁺| ≤ 0: brakes only
dissipate; held joints have g_i · v⁺ = 0 by construction) and deterministic (``coulomb_step`` is an
exact finite enumeration, ties broken by a fixed order; held brakes' torques split by the least-norm
rule). Then P⁺ = P + h v⁺. A step that would leave the workspace or come within ``EDGE_SINE`` of a
type-1 singularity is an end stop: P stays, v⁺ = 0 (reported as ``at_edge``).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from passive_haptics.mechanism import fivebar
from passive_haptics.mechanism.coulomb import coulomb_step
from passive_haptics.mechanism.passive import passive_constraint

from .config import DeviceConfigError
from .params import DeviceParams

EDGE_SINE = 0.02  # |sin| of a leg's elbow angle at which the workspace ends (a mechanical end stop)


def fivebar_params(**fields) -> DeviceParams:
    """The five-bar's ``DeviceParams`` (mechanism "fivebar", its defaults for every field not given)."""
    return DeviceParams(mechanism="fivebar", **fields)


def geometry(params: DeviceParams) -> fivebar.FiveBar:
    """The ``mechanism.fivebar.FiveBar`` of five-bar device parameters (links: left, right proximal; left, right distal)."""
    L = params.link_lengths_m
    return fivebar.make_fivebar(params.base_m, L[:2], L[2:], params.assembly)


def _perp(x):
    return np.stack([-np.sin(x), np.cos(x)], axis=-1)


def _u(x):
    return np.stack([np.cos(x), np.sin(x)], axis=-1)


class Step(NamedTuple):
    """One physics step: v (2,) m/s after it; brake_torque (m,) N·m; brake_rate (m,) rad/s; held (m,) bool;
    brake_power_W (m,) τ_i θ̇_i ≤ 0; at_edge: an end stop held P."""

    v: np.ndarray
    brake_torque: np.ndarray
    brake_rate: np.ndarray
    held: np.ndarray
    brake_power_W: np.ndarray
    at_edge: bool


class FiveBarDynamics:
    """The five-bar's state (P, v) and its step (D1) under the implicit Coulomb law (module docstring)."""

    def __init__(self, params: DeviceParams):
        if params.mechanism != "fivebar":
            raise DeviceConfigError("mechanism", f"the five-bar's dynamics need mechanism = \"fivebar\", got {params.mechanism!r}")
        self.params = params
        fb = geometry(params)
        pose = fivebar.forward_kinematics(fb, params.q0_rad)
        if not pose.reachable:
            raise DeviceConfigError("q0_rad", "the distal links cannot meet at these base angles")
        self.fb = fb._replace(working=fivebar.working_modes(fb, pose))
        if np.any(np.abs(fivebar.singularities(pose.theta).leg_sine) <= EDGE_SINE):
            raise DeviceConfigError("q0_rad", "the initial pose is at the edge of the workspace (type-1 singularity)")
        self.brakes = list(params.brakes)
        self.P = np.asarray(pose.endpoint, dtype=float).copy()
        self.v = np.zeros(2)
        self.theta = pose.theta.copy()
        # per leg k: proximal link k, distal link 2 + k (``DeviceParams``' order of the links)
        self._IB = np.array([i + m * c * c for i, m, c in zip(params.inertia_com_kg_m2[:2], params.link_masses_kg[:2],
                                                                params.com_m[:2])])
        self._d = np.asarray(params.joint_damping_N_m_s_rad)

    def gradients(self, theta=None) -> np.ndarray:
        """g_i of all five joints (5, 2), rad/m, at ``theta`` (default the current pose)."""
        return fivebar.rate_gradients(self.fb, self.theta if theta is None else theta).gradients

    def mass_and_bias(self, theta, v):
        """M(P) (2, 2) kg and h(P, v) (2,) N of (D1) at a pose's joint angles ``theta``."""
        p = self.params
        g = self.gradients(theta)
        acc0 = fivebar.second_rates(self.fb, theta, v)
        M = p.handle_mass_kg * np.eye(2)
        h = np.zeros(2)
        for k in range(2):
            alpha, phi = theta[k], theta[k] + theta[2 + k]
            ga, gp = g[k], g[k] + g[2 + k]
            ad, pd = ga @ v, gp @ v
            add, pdd = acc0[k], acc0[k] + acc0[2 + k]
            a, c, md, Id = p.link_lengths_m[k], p.com_m[2 + k], p.link_masses_kg[2 + k], p.inertia_com_kg_m2[2 + k]
            C = a * np.outer(_perp(alpha), ga) + c * np.outer(_perp(phi), gp)
            a_c0 = a * (add * _perp(alpha) - ad * ad * _u(alpha)) + c * (pdd * _perp(phi) - pd * pd * _u(phi))
            M += self._IB[k] * np.outer(ga, ga) + md * C.T @ C + Id * np.outer(gp, gp)
            h += self._IB[k] * add * ga + md * C.T @ a_c0 + Id * pdd * gp
        return M, h

    def kinetic_energy(self) -> float:
        M, _ = self.mass_and_bias(self.theta, self.v)
        return 0.5 * float(self.v @ M @ self.v)

    def step(self, dt: float, human_force, capacity) -> Step:
        """Advance by ``dt`` s with the user's endpoint force (2,) N and brake capacities c_i (m,) N·m ≥ 0."""
        g = self.gradients()
        K = g[self.brakes]
        M, h = self.mass_and_bias(self.theta, self.v)
        D = (self._d[:, None, None] * np.einsum("ja,jb->jab", g, g)).sum(0)
        A = M + dt * D
        b = M @ self.v + dt * (np.asarray(human_force, dtype=float) - h)
        s = coulomb_step(A, b, K, dt * np.asarray(capacity, dtype=float))
        P_new = self.P + dt * s.u
        pose = fivebar.inverse_kinematics(self.fb, P_new)
        edge = not (np.isfinite(pose.theta).all()
                    and np.all(np.abs(fivebar.singularities(pose.theta).leg_sine) > EDGE_SINE))
        u = np.zeros(2) if edge else s.u
        if not edge:
            self.P, self.theta = P_new, pose.theta
        self.v = u
        rate = np.where(s.held, 0.0, K @ u)  # held: g_i · u = 0 by construction (u ∥ t_i ⊥ g_i), not its rounding
        torque = s.impulse / dt
        return Step(u.copy(), torque, rate, s.held, torque * rate, edge)


class WallRun(NamedTuple):
    """A closed-loop wall run of the simulated five-bar, one row per step.

    endpoint: (N, 2) m; penetration: (N,) m ≥ 0; brake_torque, brake_rate, brake_power_W: (N, m) N·m,
    rad/s, W (τ_i θ̇_i, ≤ 0); displayable: (N,) F_Cd was displayable; held: (N,) every brake held.
    """

    endpoint: np.ndarray
    penetration: np.ndarray
    brake_torque: np.ndarray
    brake_rate: np.ndarray
    brake_power_W: np.ndarray
    displayable: np.ndarray
    held: np.ndarray


def simulate_wall(params: DeviceParams, wall_point, wall_normal, hand, *, steps: int = 2000, dt: float = 1e-3,
                  stiffness: float = 2000.0, delta: float = 0.05, strategy: str = "nearest_reference") -> WallRun:
    """The virtual wall in closed loop, without the node graph: per sample, the penetration
    d = max(0, (p_w − P) · n_s) gives F_Cd = k d n_s (Eq. 1), ``fivebar.plan_brake_torques`` turns it into
    capacities from the sensed rates (Eqs. 3-5, 8), and the brakes hold them over the next sample (one
    sample late, as a real loop; Eq. 4's pullback release from the least-norm split of the hand's force) while ``FiveBarDynamics.step`` moves the chain under the hand's force
    ``hand(t, P)`` (N). Deterministic."""
    dyn = FiveBarDynamics(params)
    m = len(dyn.brakes)
    n_s = np.asarray(wall_normal, dtype=float)
    n_s = n_s / np.hypot(*n_s)
    p_w = np.asarray(wall_point, dtype=float)
    out = {k: np.zeros((steps, m)) for k in ("torque", "rate", "power")}
    endpoint, pen = np.zeros((steps, 2)), np.zeros(steps)
    shown, held = np.zeros(steps, dtype=bool), np.zeros(steps, dtype=bool)
    capacity = np.zeros(m)
    for k in range(steps):
        push = np.asarray(hand(k * dt, dyn.P.copy()), dtype=float)
        s = dyn.step(dt, push, capacity)
        d = max(0.0, float((p_w - dyn.P) @ n_s))
        desc = fivebar.BrakeKinematics(np.eye(2), dyn.gradients()[dyn.brakes])
        plan = fivebar.plan_brake_torques(desc, s.brake_rate, stiffness * d * n_s, delta, strategy)
        # Eq. 4 at rest: a joint's brake lets go when the user's torque there (the least-norm split of the
        # sensed push) has the sign of the planned one, i.e. the user pulls back from the wall
        capacity = passive_constraint(s.brake_rate, plan.torque, fivebar.least_torques(desc, push), delta).capacity
        endpoint[k], pen[k], shown[k], held[k] = dyn.P, d, plan.displayable, bool(s.held.all())
        out["torque"][k], out["rate"][k], out["power"][k] = s.brake_torque, s.brake_rate, s.brake_power_W
    return WallRun(endpoint, pen, out["torque"], out["rate"], out["power"], shown, held)
