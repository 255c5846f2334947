"""Rigid-body dynamics of a planar serial arm and the brakes' Coulomb friction.

Eq. 2 (I θ̈ = τ_H + τ_C) generalised to n links, horizontal plane (no gravity):

    M(q) q̈ + h(q, q̇) = τ_H + τ_B − D q̇

M the mass matrix, h the Coriolis/centrifugal torques, D = diag(d_i) the
viscous joint damping, τ_H the human torque and τ_B the brake torques.

Brakes (stick and slip, Eqs. 3-4 as the physics rather than the command):
the time-stepping (implicit) Coulomb law. Over a step of length h the brake
impulse p_i = h τ_B,i satisfies

    p_i = −h c_i sgn(θ̇⁺_i)   if the joint moves at the end of the step (slip),
    |p_i| ≤ h c_i, θ̇⁺_i = 0  if it is held (stick),

with the other joints free or held as the constrained dynamics decide. This is
the limit of the Karnopp stick band for a band that shrinks with the step, with
nothing to tune: a joint that would stop or reverse within the step is held if
the torque needed to hold it is within ±c_i, otherwise it slips against the
impending motion. The new velocity is the unique minimiser of the convex problem

    min_u ½ (u − w)ᵀ M (u − w) + ½ h uᵀ D u + h Σ c_i |u_i|,

so τ_B,i θ̇⁺_i = −c_i |θ̇⁺_i| ≤ 0 holds exactly, a held joint has θ̇⁺_i = 0
exactly, and the brakes and damping can only lower the kinetic energy (the
minimiser is a proximal map of a function minimal at rest: ‖u‖_M ≤ ‖w‖_M).

A transmission (Eq. 10, the tendon-coupled arm): the brakes act on brake
coordinates β with θ = T β, T constant and non-singular (a CVT held at k).
Then θ̇ = T β̇, θ̈ = T β̈, and the kinetic energy ½ θ̇ᵀ M θ̇ = ½ β̇ᵀ (Tᵀ M T) β̇;
the virtual work of a joint torque τ is τ · δθ = (Tᵀ τ) · δβ. Lagrange's
equations in β are therefore the joint equations premultiplied by Tᵀ:

    M_β β̈ + h_β = τ_H,β + τ_B − D_β β̇,
    M_β = Tᵀ M(θ) T,  h_β = Tᵀ h(θ, T β̇),  D_β = Tᵀ D T,  τ_H,β = Tᵀ τ_H = J_βᵀ F_H,

with J_β = J_θ T, and τ_B the brake torques on the β axes. M_β is SPD (T
non-singular) and D_β is symmetric positive semi-definite, so the implicit
Coulomb step above holds in β unchanged (``brake_step`` takes any SPD
A = M_β + h D_β): τ_B,i β̇⁺_i = −c_i |β̇⁺_i| ≤ 0, a held brake has β̇⁺_i = 0
exactly, and the brakes never add energy. A held brake of the coupled arm
holds its coordinate β_i, not a joint: with β = (θ1, θ3), holding brake 2
holds the pulley θ3, and θ2 = k θ3 − k θ1 still moves with θ1.
"""

from __future__ import annotations


import numpy as np


class ArmDynamics:
    """M(q) and h(q, q̇) of a planar serial arm with n links, vectorised-free numpy (one state).

    links_m, com_m: link lengths and centre-of-mass distances from the proximal joint, m.
    masses_kg: link masses, kg. inertia_com_kg_m2: inertias about the centres of mass, kg·m².
    This is the general path; ``SimDevice`` uses the 2-link kernel ``mechanism.kernels.two_link.TwoLinkDynamics``
    for two links, which agrees with it within ``kernels.BOUND`` (tests/test_kernels.py).
    """

    def __init__(self, links_m, masses_kg, com_m, inertia_com_kg_m2):
        self.links = np.asarray(links_m, dtype=float)
        self.masses = np.asarray(masses_kg, dtype=float)
        self.com = np.asarray(com_m, dtype=float)
        self.inertia = np.asarray(inertia_com_kg_m2, dtype=float)
        self.n = self.links.size
        # Link k turns with φ_k = q_1 + ... + q_k: its angular-velocity Jacobian is [1]*k + [0]*(n-k).
        self._omega = np.tril(np.ones((self.n, self.n)))
        # Σ_k I_k ω_kᵀ ω_k does not depend on q: formed once, the same einsum as it would be per call
        self._inertia_term = np.einsum("k,ki,kj->ij", self.inertia, self._omega, self._omega)
        self._cache = None  # (q as a list, com_jacobians(q)) of the last call

    def com_jacobians(self, q) -> np.ndarray:
        """Jacobians of the link centres of mass w.r.t. q, (n, 2, n) in m/rad."""
        q = np.asarray(q, dtype=float)
        key = q.tolist()  # compared by value, as np.array_equal does (0.0 == -0.0, NaN never equal), cheaper
        if self._cache is not None and self._cache[0] == key:
            return self._cache[1]  # a substep asks for M(q⁺) and then h(q⁺, ·) at the same q
        phi = np.cumsum(q)
        perp = np.stack([-np.sin(phi), np.cos(phi)], axis=-1)  # ∂(link direction)/∂φ, (n, 2)
        full = self.links[:, None] * perp
        J = np.zeros((self.n, 2, self.n))
        for k in range(self.n):
            # The COM of link k is the endpoint of the chain l_1..l_{k-1}, c_k: column j sums the chain from j on.
            chain = np.concatenate([full[:k], self.com[k] * perp[k:k + 1]])
            J[k, :, :k + 1] = np.cumsum(chain[::-1], axis=0)[::-1].T
        J.setflags(write=False)
        self._cache = (key, J)
        return J

    def mass_matrix(self, q) -> np.ndarray:
        """M(q) = Σ_k m_k J_kᵀ J_k + I_k ω_kᵀ ω_k, (n, n) in kg·m²."""
        J = self.com_jacobians(q)
        M = np.einsum("k,kai,kaj->ij", self.masses, J, J)
        return M + self._inertia_term

    def bias(self, q, qdot) -> np.ndarray:
        """Coriolis and centrifugal torques h(q, q̇) = Σ_k m_k J_kᵀ J̇_k q̇, (n,) in N·m."""
        q = np.asarray(q, dtype=float)
        qdot = np.asarray(qdot, dtype=float)
        phi, w = np.cumsum(q), np.cumsum(qdot)
        e = np.stack([np.cos(phi), np.sin(phi)], axis=-1)  # link directions (n, 2)
        J = self.com_jacobians(q)
        # J̇_k q̇ at q̈ = 0: the centripetal acceleration of COM k, −Σ_{j<k} l_j ω_j² e_j − c_k ω_k² e_k.
        along = self.links[:, None] * (w**2)[:, None] * e
        before = np.cumsum(along, axis=0) - along
        acc = -(before + (self.com * w**2)[:, None] * e)
        return np.einsum("k,kai,ka->i", self.masses, J, acc)

    def mass_matrix_beta(self, beta, T) -> np.ndarray:
        """M_β = Tᵀ M(T β) T (see the module docstring), (n, n) in kg·m²."""
        return T.T @ self.mass_matrix(T @ np.asarray(beta, dtype=float)) @ T

    def bias_beta(self, beta, betadot, T) -> np.ndarray:
        """h_β = Tᵀ h(T β, T β̇), (n,) in N·m."""
        return T.T @ self.bias(T @ np.asarray(beta, dtype=float), T @ np.asarray(betadot, dtype=float))

    def kinetic_energy(self, q, qdot) -> float:
        """T = ½ q̇ᵀ M(q) q̇, J."""
        qdot = np.asarray(qdot, dtype=float)
        return 0.5 * float(qdot @ self.mass_matrix(q) @ qdot)


def _soft(x: float, k: float) -> float:
    return x - k if x > k else (x + k if x < -k else 0.0)


def brake_step_2(a11, a12, a22, b1, b2, k1, k2):
    """The implicit Coulomb step for two joints in plain floats (see the module docstring).

    Solves A u = b + p with A = M + h D (SPD, 2×2 as a11, a12, a22), b = M w,
    brake impulse bounds k_i = h c_i ≥ 0 (N·m·s): each joint is either moving
    with p_i = −k_i sgn(u_i) or held with u_i = 0, |p_i| ≤ k_i.
    Returns (u1, u2, p1, p2): joint velocities (rad/s) and brake impulses (N·m·s).

    Example: with A = [[2, 0.5], [0.5, 1]] and k = (1, 1), a free velocity
    b = (2, 0.1) makes joint 1 slip against its motion (p1 = −k1, the slip of
    Eq. 3) while brake 2 holds joint 2 with |p2| < k2 (the stick of Eq. 4):
    A u = b + p, (1, 0.25) = (2 − 1, 0.1 + 0.15). Within both bounds, both stick:

    >>> from passive_haptics.device.dynamics import brake_step_2
    >>> [round(x, 9) for x in brake_step_2(2.0, 0.5, 1.0, 2.0, 0.1, 1.0, 1.0)]
    [0.5, 0.0, -1.0, 0.15]
    >>> brake_step_2(2.0, 0.5, 1.0, 0.5, -0.2, 1.0, 1.0)
    (0.0, 0.0, -0.5, 0.2)
    """
    if abs(b1) <= k1 and abs(b2) <= k2:
        return 0.0, 0.0, -b1, -b2
    u2 = _soft(b2, k2) / a22  # joint 1 held, joint 2 free to slip
    p1 = a12 * u2 - b1
    if u2 != 0.0 and abs(p1) <= k1:
        return 0.0, u2, p1, (-k2 if u2 > 0 else k2)
    u1 = _soft(b1, k1) / a11  # joint 2 held
    p2 = a12 * u1 - b2
    if u1 != 0.0 and abs(p2) <= k2:
        return u1, 0.0, (-k1 if u1 > 0 else k1), p2
    det = a11 * a22 - a12 * a12
    f1 = 1.0 if a22 * b1 - a12 * b2 >= 0 else -1.0  # signs of the brake-free solution first
    f2 = 1.0 if a11 * b2 - a12 * b1 >= 0 else -1.0
    for s1, s2 in ((f1, f2), (f1, -f2), (-f1, f2), (-f1, -f2)):
        r1, r2 = b1 - k1 * s1, b2 - k2 * s2
        u1 = (a22 * r1 - a12 * r2) / det
        u2 = (a11 * r2 - a12 * r1) / det
        if u1 * s1 >= 0.0 and u2 * s2 >= 0.0:
            return u1, u2, -k1 * s1, -k2 * s2
    # Only rounding at a stick/slip boundary gets here: the general solver decides.
    u, p = brake_step(np.array([[a11, a12], [a12, a22]]), np.array([b1, b2]), np.array([k1, k2]))
    return float(u[0]), float(u[1]), float(p[0]), float(p[1])


def _exact_on_pattern(A, b, k, u):
    """(u, p) solved exactly on the stick/slip pattern of ``u`` if that meets the optimality conditions, else None."""
    moving = u != 0.0
    s = np.sign(u)
    exact = np.zeros_like(u)
    if moving.any():
        exact[moving] = np.linalg.solve(A[np.ix_(moving, moving)], b[moving] - k[moving] * s[moving])
        if not np.all(exact[moving] * s[moving] > 0.0):
            return None
    held_p = (A @ exact - b)[~moving]
    if np.any(np.abs(held_p) > k[~moving]):
        return None
    return exact, np.where(moving, -k * s, A @ exact - b)


def brake_step(A, b, k, sweeps: int = 500, tol: float = 1e-15):
    """The implicit Coulomb step for n joints: (u, p) with A u = b + p (see ``brake_step_2``).

    A (n, n) SPD, b (n,), impulse bounds k (n,) ≥ 0. Coordinate descent (each
    coordinate is a soft threshold, so held joints come out exactly 0) finds
    the stick/slip pattern; an exact solve on that pattern then polishes it.
    After every sweep the exact solve on the current pattern is tried, and kept
    as soon as it meets the optimality conditions (moving joints keep their
    signs, held ones need |p_i| ≤ k_i): those conditions characterise the unique
    minimiser, so stopping there is exact, and a slow linear convergence of the
    descent (strongly coupled joints, as through a transmission) costs nothing.
    """
    A = np.asarray(A, dtype=float)
    b = np.asarray(b, dtype=float)
    k = np.asarray(k, dtype=float)
    n = b.size
    Al, bl, kl = A.tolist(), b.tolist(), k.tolist()
    u = [0.0] * n
    scale = max(1e-300, max(abs(x) for x in bl) / min(Al[i][i] for i in range(n)))
    for _ in range(sweeps):
        change = 0.0
        for i in range(n):
            r = bl[i] - sum(Al[i][j] * u[j] for j in range(n) if j != i)
            new = _soft(r, kl[i]) / Al[i][i]
            change = max(change, abs(new - u[i]))
            u[i] = new
        if change <= tol * scale:
            break
        found = _exact_on_pattern(A, b, k, np.array(u))
        if found is not None:
            return found
    u = np.array(u)
    moving = u != 0.0
    s = np.sign(u)
    if moving.any():
        exact = np.linalg.solve(A[np.ix_(moving, moving)], b[moving] - k[moving] * s[moving])
        if np.all(exact * s[moving] >= 0.0):
            u[moving] = exact
    p = np.where(moving, -k * s, np.clip(A @ u - b, -k, k))
    return u, p
