"""The five-bar in plain floats, one configuration (``mechanism.fivebar``'s F1, ``device.fivebar``'s D1).

A configuration is its absolute link angles ``legs`` = (α_0, α_1, φ_0, φ_1), rad (proximal, distal; leg k
from base B_k = (∓d/2, 0)); the joint angles θ (``mechanism.fivebar.JOINTS``) follow by ``joint_angles``.
The general paths these agree with (within ``kernels.BOUND`` of their scale, ``tests/test_kernels.py``):
``fivebar.forward_kinematics``, ``inverse_kinematics``, ``rate_gradients``, ``second_rates``,
``least_torques`` and the mass matrix and bias of (D1) assembled from them. ``least_norm_split`` is the
planner's split (``fivebar.plan_brake_torques`` calls it: one implementation). ``FiveBarStep.step`` is the simulated device's step
(``device.fivebar.FiveBarDynamics``): (D1) under the implicit Coulomb law (``kernels.coulomb``).
"""

from __future__ import annotations

import math

from .coulomb import step as coulomb_step
from .coulomb import subsets

_TWO_PI = 2 * math.pi


def _wrap(x: float) -> float:
    return (x + math.pi) % _TWO_PI - math.pi


def legs(base_m: float, proximal_m, distal_m, working, x: float, y: float):
    """(α_0, α_1, φ_0, φ_1) reaching P = (x, y) in the ``working`` modes, or None where a leg cannot reach.

    Leg k: r = P − B_k, α_k = atan2(r) + w_k arccos((‖r‖² + a_k² − b_k²)/(2 a_k ‖r‖)), E_k = B_k + a_k u(α_k),
    φ_k = atan2(P − E_k).
    """
    out = [0.0, 0.0, 0.0, 0.0]
    for k in (0, 1):
        bx = (k - 0.5) * base_m
        a, b = proximal_m[k], distal_m[k]
        rx, ry = x - bx, y
        R = math.hypot(rx, ry)
        if not R > 0:
            return None
        c = (R * R + a * a - b * b) / (2 * a * R)
        if not abs(c) <= 1.0 + 1e-12:  # a leg exactly at its reach: rounding
            return None
        alpha = math.atan2(ry, rx) + working[k] * math.acos(min(1.0, max(-1.0, c)))
        out[k] = alpha
        out[2 + k] = math.atan2(y - a * math.sin(alpha), rx - a * math.cos(alpha))
    return tuple(out)


def forward(base_m: float, proximal_m, distal_m, assembly: int, alpha0: float, alpha1: float):
    """(P, legs) from the base angles (``fivebar.forward_kinematics``), or None where the distal links cannot
    meet: E_k = B_k + a_k u(α_k), c = E_1 − E_0, ρ = ‖c‖, p = (ρ² + b_0² − b_1²)/(2ρ), h = √(b_0² − p²),
    P = E_0 + p ĉ + assembly · h R(+90°) ĉ, φ_k = atan2(P − E_k)."""
    a0, a1 = proximal_m
    b0, b1 = distal_m
    e0x, e0y = -0.5 * base_m + a0 * math.cos(alpha0), a0 * math.sin(alpha0)
    e1x, e1y = 0.5 * base_m + a1 * math.cos(alpha1), a1 * math.sin(alpha1)
    cx, cy = e1x - e0x, e1y - e0y
    rho = math.hypot(cx, cy)
    if not rho > 0:
        return None
    p = (rho * rho + b0 * b0 - b1 * b1) / (2 * rho)
    h2 = b0 * b0 - p * p
    if not h2 >= 0:
        return None
    h = assembly * math.sqrt(h2)
    ux, uy = cx / rho, cy / rho
    x, y = e0x + p * ux - h * uy, e0y + p * uy + h * ux
    return (x, y), (alpha0, alpha1, math.atan2(y - e0y, x - e0x), math.atan2(y - e1y, x - e1x))


def joint_angles(legs):
    """θ of the five joints, wrapped to (−π, π]: α_0, α_1, φ_0 − α_0, φ_1 − α_1, φ_1 − φ_0."""
    a0, a1, p0, p1 = legs
    return (_wrap(a0), _wrap(a1), _wrap(p0 - a0), _wrap(p1 - a1), _wrap(p1 - p0))


def leg_sines(legs):
    """(s_0, s_1), s_k = sin(φ_k − α_k): 0 at a type-1 singularity of leg k."""
    a0, a1, p0, p1 = legs
    return math.sin(p0 - a0), math.sin(p1 - a1)


def gradients(proximal_m, distal_m, legs):
    """(g_α, g_φ, g): g_α, g_φ the rate gradients of the legs' absolute angles ((2 rows), rad/m), g the five
    joints' ((5 rows)), by (F1): g_αk = u(φ_k)/(a_k s_k), g_φk = −u(α_k)/(b_k s_k); g_2 = g_φ0 − g_α0,
    g_3 = g_φ1 − g_α1, g_4 = g_φ1 − g_φ0. The caller keeps the pose off type-1 singularities (s_k ≠ 0)."""
    ga, gp = [], []
    for k in (0, 1):
        alpha, phi = legs[k], legs[2 + k]
        s = math.sin(phi - alpha)
        ra, rb = 1.0 / (proximal_m[k] * s), -1.0 / (distal_m[k] * s)
        ga.append((math.cos(phi) * ra, math.sin(phi) * ra))
        gp.append((math.cos(alpha) * rb, math.sin(alpha) * rb))
    (a0x, a0y), (a1x, a1y) = ga
    (p0x, p0y), (p1x, p1y) = gp
    return ga, gp, (ga[0], ga[1], (p0x - a0x, p0y - a0y), (p1x - a1x, p1y - a1y), (p1x - p0x, p1y - p0y))


def second_rates(proximal_m, distal_m, legs, vx: float, vy: float):
    """(α̈⁰_0, α̈⁰_1, φ̈⁰_0, φ̈⁰_1), rad/s², at P̈ = 0 (``fivebar.second_rates``): w_k = a_k α̇_k² u(α_k) +
    b_k φ̇_k² u(φ_k), solved as (F1) with v → w_k."""
    out = [0.0, 0.0, 0.0, 0.0]
    for k in (0, 1):
        a, b = proximal_m[k], distal_m[k]
        alpha, phi = legs[k], legs[2 + k]
        ca, sa, cp, sp = math.cos(alpha), math.sin(alpha), math.cos(phi), math.sin(phi)
        s = math.sin(phi - alpha)
        ad = (cp * vx + sp * vy) / (a * s)
        pd = -(ca * vx + sa * vy) / (b * s)
        wa, wp = a * ad * ad, b * pd * pd
        wx, wy = wa * ca + wp * cp, wa * sa + wp * sp
        out[k] = (cp * wx + sp * wy) / (a * s)
        out[2 + k] = -(ca * wx + sa * wy) / (b * s)
    return out


def least_torques(K, fx: float, fy: float):
    """τ = K (KᵀK)⁻¹ F (J = I, ``fivebar.least_torques``): the least-norm torques of the brakes K (rows g_i)
    displaying F; KᵀK is regular off type-2 singularities of the brake set."""
    s11 = s12 = s22 = 0.0
    for gx, gy in K:
        s11 += gx * gx
        s12 += gx * gy
        s22 += gy * gy
    det = s11 * s22 - s12 * s12
    wx, wy = (s22 * fx - s12 * fy) / det, (s11 * fy - s12 * fx) / det
    return [gx * wx + gy * wy for gx, gy in K]


class FiveBarStep:
    """(D1) of ``device.fivebar`` for one five-bar, its constants formed once, one configuration per call.

    Links: a, b (proximal, distal, per leg), m_d, c_d, I_d (distal mass, com distance, inertia about the com),
    I_B = I_p + m_p c_p² (proximal about its base), m_h the handle, d_j the five joints' damping.
    """

    __slots__ = ("base_m", "proximal_m", "distal_m", "working", "IB", "md", "cd", "Id", "mh", "damping")

    def __init__(self, base_m, links_m, masses_kg, com_m, inertia_com_kg_m2, handle_mass_kg, damping, working):
        self.base_m = float(base_m)
        self.proximal_m, self.distal_m = tuple(links_m[:2]), tuple(links_m[2:])
        self.working = tuple(working)
        self.IB = tuple(i + m * c * c for i, m, c in zip(inertia_com_kg_m2[:2], masses_kg[:2], com_m[:2]))
        self.md, self.cd, self.Id = tuple(masses_kg[2:]), tuple(com_m[2:]), tuple(inertia_com_kg_m2[2:])
        self.mh = float(handle_mass_kg)
        self.damping = tuple(damping)

    def legs(self, x: float, y: float):
        return legs(self.base_m, self.proximal_m, self.distal_m, self.working, x, y)

    def gradients(self, legs):
        return gradients(self.proximal_m, self.distal_m, legs)

    def mass_and_bias(self, legs, grads, vx: float, vy: float):
        """M(P) as (m11, m12, m22), kg, and h(P, v) (h1, h2), N, of (D1); ``grads`` from ``gradients``:

        M = Σ_k [I_B g_α g_αᵀ + m_d C_kᵀ C_k + I_d g_φ g_φᵀ] + m_h I,  C_k = a_k u'(α_k) g_αᵀ + c_d u'(φ_k) g_φᵀ,
        h = Σ_k [I_B α̈⁰ g_α + m_d C_kᵀ a⁰_c + I_d φ̈⁰ g_φ],  a⁰_c = a_k (α̈⁰ u'(α) − α̇² u(α)) + c_d (φ̈⁰ u'(φ) − φ̇² u(φ)).
        """
        ga, gp, _ = grads
        acc = second_rates(self.proximal_m, self.distal_m, legs, vx, vy)
        m11 = m22 = self.mh
        m12 = h1 = h2 = 0.0
        for k in (0, 1):
            (gax, gay), (gpx, gpy) = ga[k], gp[k]
            alpha, phi = legs[k], legs[2 + k]
            ca, sa, cp, sp = math.cos(alpha), math.sin(alpha), math.cos(phi), math.sin(phi)
            ad, pd = gax * vx + gay * vy, gpx * vx + gpy * vy
            add, pdd = acc[k], acc[2 + k]
            a, c, md, Id, IB = self.proximal_m[k], self.cd[k], self.md[k], self.Id[k], self.IB[k]
            # C_k = a u'(α) g_αᵀ + c u'(φ) g_φᵀ, u'(x) = (−sin x, cos x)
            c11, c12 = -a * sa * gax - c * sp * gpx, -a * sa * gay - c * sp * gpy
            c21, c22 = a * ca * gax + c * cp * gpx, a * ca * gay + c * cp * gpy
            acx = a * (-add * sa - ad * ad * ca) + c * (-pdd * sp - pd * pd * cp)
            acy = a * (add * ca - ad * ad * sa) + c * (pdd * cp - pd * pd * sp)
            m11 += IB * gax * gax + md * (c11 * c11 + c21 * c21) + Id * gpx * gpx
            m12 += IB * gax * gay + md * (c11 * c12 + c21 * c22) + Id * gpx * gpy
            m22 += IB * gay * gay + md * (c12 * c12 + c22 * c22) + Id * gpy * gpy
            h1 += IB * add * gax + md * (c11 * acx + c21 * acy) + Id * pdd * gpx
            h2 += IB * add * gay + md * (c12 * acx + c22 * acy) + Id * pdd * gpy
        return (m11, m12, m22), (h1, h2)

    def step(self, P, v, legs, grads, brakes, dt: float, fx: float, fy: float, capacity, edge_sine: float):
        """One step of (D1) with the implicit Coulomb law (``device.fivebar``'s docstring): A = M + h D,
        b = M v + h (F_H − h(P, v)), (u, p, held) = ``coulomb.step(A, b, (g_i), (h c_i))``, P⁺ = P + h u.

        Returns (P⁺, v⁺, legs⁺, grads⁺, torque, rate, held, at_edge): per braked joint τ_i = p_i / h (N·m) and
        θ̇_i = g_i · u (0 where held: g_i · u = 0 by construction, not its rounding). A step that would leave
        the workspace or bring a leg's |s_k| to ``edge_sine`` is an end stop: P stays, v⁺ = 0."""
        vx, vy = v
        (m11, m12, m22), (h1, h2) = self.mass_and_bias(legs, grads, vx, vy)
        g = grads[2]
        d11 = d12 = d22 = 0.0
        for (gx, gy), dj in zip(g, self.damping):
            d11 += dj * gx * gx
            d12 += dj * gx * gy
            d22 += dj * gy * gy
        a12 = m12 + dt * d12
        A = ((m11 + dt * d11, a12), (a12, m22 + dt * d22))
        b = (m11 * vx + m12 * vy + dt * (fx - h1), m12 * vx + m22 * vy + dt * (fy - h2))
        K = [g[i] for i in brakes]
        (ux, uy), impulse, held = coulomb_step(A, b, K, [dt * c for c in capacity])
        x, y = P[0] + dt * ux, P[1] + dt * uy
        new = self.legs(x, y)
        edge = new is None or not all(abs(s) > edge_sine for s in leg_sines(new))
        if edge:
            ux = uy = 0.0
        else:
            P, legs, grads = (x, y), new, self.gradients(new)
        rate = [0.0 if h else gx * ux + gy * uy for (gx, gy), h in zip(K, held)]
        return P, (ux, uy), legs, grads, [p / dt for p in impulse], rate, held, edge


def pattern(rates, delta: float):
    """s_i ∈ {−1, 0, +1} of the braked joints' rates (``passive.velocity_pattern``): 0 where |θ̇_i| < δ."""
    return [0 if not (abs(r) >= delta and r != 0) else (1 if r > 0 else -1) for r in rates]


def least_norm_split(K, s, fx: float, fy: float):
    """The least-norm brake torques τ with Σ τ_i g_i = F and s_i τ_i ≤ 0 on the moving joints, or None when
    no such split exists (F outside the passive FME of the pattern s; ``fivebar.plan_brake_torques``):
    each set of moving joints allowed torque (the stuck ones always are), in ``coulomb.subsets``
    order, solves (Σ_used g_i g_iᵀ) λ = F, τ_i = g_i · λ; the first least-norm sign-feasible one is kept, a
    torque of the forbidden sign within rounding zeroed."""
    m = len(K)
    moving = [i for i in range(m) if s[i] != 0]
    best, best_norm = None, math.inf
    for use in subsets(len(moving)):
        on = [s[i] == 0 for i in range(m)]
        for i, u in zip(moving, use):
            if u:
                on[i] = True
        s11 = s12 = s22 = 0.0
        for (gx, gy), o in zip(K, on):
            if o:
                s11 += gx * gx
                s12 += gx * gy
                s22 += gy * gy
        det, tr = s11 * s22 - s12 * s12, s11 + s22
        if abs(det) <= 1e-12 * tr * tr:
            continue
        lx, ly = (s22 * fx - s12 * fy) / det, (s11 * fy - s12 * fx) / det
        tau = [gx * lx + gy * ly if o else 0.0 for (gx, gy), o in zip(K, on)]
        big = max(abs(t) for t in tau)
        if all(si * t <= 1e-12 * big for si, t in zip(s, tau)):
            n = sum(t * t for t in tau)
            if n < best_norm:
                best, best_norm = [0.0 if si * t > 0 else t for si, t in zip(s, tau)], n
    return best


def line_order(m: int):
    """The locked brake (an index into the braked joints) of each SDOF line, in the description's order
    (``description._line_sets`` with f = 2: two brakes are numbered by the free one, more by the locked one)."""
    return (1, 0) if m == 2 else tuple(range(m))


def sdof_velocities(K, tol: float = 1e-9):
    """q̇ of each SDOF line (``line_order``), brake ℓ locked (``description.sdof_lines``, f = 2, J = I): q ⊥ g_ℓ,
    signed so that the first other brake's rate g_j · q not below ``tol`` (``description.TOL``) of the
    largest is positive."""
    out = []
    for ell in line_order(len(K)):
        gx, gy = K[ell]
        n = max(math.hypot(gx, gy), 1e-300)
        qx, qy = -gy / n, gx / n
        rates = [0.0 if j == ell else hx * qx + hy * qy for j, (hx, hy) in enumerate(K)]
        scale = max(abs(r) for r in rates)
        first = next((r for r in rates if abs(r) > tol * scale), rates[0])
        out.append((-qx, -qy) if first < 0 else (qx, qy))
    return out


def sdof_curvature(proximal_m, distal_m, legs, brakes):
    """x''_ℓ (rows, 1/m) of each SDOF line (``line_order``) at unit speed (``fivebar.sdof_curvature``): along t_ℓ ⊥ g_ℓ,
    x'' = −(θ̈_ℓ / ‖g_ℓ‖²) g_ℓ with θ̈_ℓ the locked joint's second rate at v = t_ℓ (``second_rates``)."""
    g = gradients(proximal_m, distal_m, legs)[2]
    out = []
    for ell in (brakes[i] for i in line_order(len(brakes))):
        gx, gy = g[ell]
        n2 = gx * gx + gy * gy
        n = math.sqrt(n2)
        a0, a1, p0, p1 = second_rates(proximal_m, distal_m, legs, -gy / n, gx / n)
        acc = (a0, a1, p0 - a0, p1 - a1, p1 - p0)[ell]
        out.append((-acc / n2 * gx, -acc / n2 * gy))
    return out
