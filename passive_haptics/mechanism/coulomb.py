"""The implicit Coulomb step with brakes on joints whose rates are θ̇_i = g_i · u (a closed chain, u ∈ R²).

``device/dynamics.py`` derives the step for brakes on the coordinates themselves: over a step of
length h the new velocity is the unique minimiser of a convex function. With q = P (the five-bar's
generalised coordinates, ``mechanism.fivebar``) a brake on joint i turns at g_i · u, so the same
derivation gives, for A = M + h D (SPD, 2 × 2) and b = M w (w the velocity the step would reach
without brakes),

    u⁺ = argmin_u  f(u) = ½ uᵀ A u − bᵀ u + Σ_i k_i |g_i · u|,    k_i = h c_i ≥ 0,       (C1)

whose optimality condition is A u⁺ = b + Σ_i p_i g_i with p_i = −k_i sgn(g_i · u⁺) where joint i
moves (slip, Eq. 3) and |p_i| ≤ k_i, g_i · u⁺ = 0 where it is held (stick, Eq. 4): p_i is brake
i's impulse (N·m·s), Σ p_i g_i its endpoint impulse (virtual work). f is strictly convex, so u⁺ is
unique — with m > 2 brakes there are more friction constraints than degrees of freedom, but the
motion is still determined: physical (every brake only opposes or holds, the power
p_i (g_i · u⁺) = −k_i |g_i · u⁺| ≤ 0) and deterministic.

Solution, exact and finite: the lines g_i · u = 0 cut the plane into cells, on each of which f is
one quadratic. u⁺ is (a) 0, or (b) on exactly one line i, where f restricted to u = λ t_i
(t_i ⊥ g_i) is ½ a λ² − β λ + C |λ| with a = t_iᵀ A t_i, β = bᵀ t_i, C = Σ_{j≠i} k_j |g_j · t_i|,
minimised by the soft threshold λ = sgn(β) max(|β| − C, 0)/a, or (c) inside a cell of signs σ,
u = A⁻¹ (b − Σ k_j σ_j g_j). Every candidate is a point, so f is evaluated at all of them
(1 + m + 2^m ≤ 38 for five brakes) and the least taken, the first in that order on a tie: the true
minimiser is among them.

The held brakes' impulses: where several brakes are held (u⁺ = 0, or several g's parallel to the
held line) the split of Σ p_i g_i among them is not unique (the chain is statically indeterminate);
the one reported is the least-norm split within the bounds |p_i| ≤ k_i, deterministic (the
unconstrained least-norm split if it fits, else the least-norm of the splits with all but two
held brakes at a bound, which always contain one since the total is inside the bounds' zonotope).
"""

from __future__ import annotations

from functools import lru_cache
from itertools import combinations, product
from typing import NamedTuple

import numpy as np


class CoulombStep(NamedTuple):
    """u: (2,) the new velocity; impulse: (m,) brake impulses p_i, N·m·s; held: (m,) bool, g_i · u = 0 by construction."""

    u: np.ndarray
    impulse: np.ndarray
    held: np.ndarray


def _f(A, b, G, k, u):
    return 0.5 * np.einsum("...i,ij,...j->...", u, A, u) - u @ b + (np.abs(u @ G.T) * k).sum(-1)


@lru_cache(maxsize=None)
def _signs(m: int) -> np.ndarray:
    return np.array(list(product((-1.0, 1.0), repeat=m)))


def coulomb_step(A, b, G, k, parallel_tol: float = 1e-12) -> CoulombStep:
    """Solve (C1) for A (2, 2) SPD, b (2,), G (m, 2) rows g_i, k (m,) ≥ 0; see the module docstring.

    Example: one brake on u_x (g = (1, 0)) and one on u_y, bounds 1: a push b = (2, 0.5) slips
    the first (p_1 = −1) and the second holds (|p_2| = 0.5 ≤ 1):

    >>> import numpy as np
    >>> from passive_haptics.mechanism.coulomb import coulomb_step
    >>> s = coulomb_step(np.eye(2), [2.0, 0.5], np.eye(2), [1.0, 1.0])
    >>> (s.u + 0.0).tolist(), s.impulse.tolist(), s.held.tolist()
    ([1.0, 0.0], [-1.0, -0.5], [False, True])
    """
    A = np.asarray(A, dtype=float)
    b = np.asarray(b, dtype=float)
    G = np.asarray(G, dtype=float)
    k = np.asarray(k, dtype=float)
    m = G.shape[0]
    gnorm = np.hypot(G[:, 0], G[:, 1])
    T = np.stack([-G[:, 1], G[:, 0]], axis=-1) / np.maximum(gnorm, 1e-300)[:, None]
    # (b) one line held: the soft threshold along t_i
    a = np.einsum("ia,ab,ib->i", T, A, T)
    beta = T @ b
    C = (np.abs(T @ G.T) * k).sum(-1) - k * np.abs((T * G).sum(-1))  # Σ_{j≠i} k_j |g_j · t_i|
    lam = np.sign(beta) * np.maximum(np.abs(beta) - C, 0.0) / a
    # (c) every cell: u = A⁻¹ (b − Σ k_j σ_j g_j)
    det = A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]
    Ainv = np.array([[A[1, 1], -A[0, 1]], [-A[1, 0], A[0, 0]]]) / det
    cells = (b - (_signs(m) * k) @ G) @ Ainv.T
    U = np.concatenate([np.zeros((1, 2)), lam[:, None] * T, cells])
    best = int(np.argmin(_f(A, b, G, k, U)))
    u = U[best]
    if best == 0:
        held = np.ones(m, dtype=bool)
    elif best <= m:
        i = best - 1
        cross = np.abs(G[:, 0] * G[i, 1] - G[:, 1] * G[i, 0])
        held = cross <= parallel_tol * gnorm * gnorm[i]
        if not np.any(u != 0.0):
            held[:] = True
    else:
        held = np.zeros(m, dtype=bool)
    p = np.where(held, 0.0, -k * np.sign(u @ G.T))
    r = A @ u - b - p @ G  # Σ_held p_i g_i must equal r
    if held.any():
        p[held] = _held_split(G[held], k[held], r)
    return CoulombStep(u, p, held)


@lru_cache(maxsize=None)
def _splits(n: int):
    """(pairs (P, 2), rest indices (P, n−2), signs (S, n−2)) of the basic splits of n held brakes."""
    pairs = list(combinations(range(n), 2))
    rest = [[j for j in range(n) if j not in pr] for pr in pairs]
    return np.array(pairs), np.array(rest, dtype=int).reshape(len(pairs), n - 2), _signs(n - 2) if n > 2 else np.ones((1, 0))


def _held_split(Gh, kh, r):
    """Least-norm p with Ghᵀ p = r and |p| ≤ kh (see the module docstring)."""
    n = Gh.shape[0]
    p0 = np.linalg.lstsq(Gh.T, r, rcond=None)[0]
    if n == 1 or np.all(np.abs(p0) <= kh * (1 + 1e-12)):
        return np.clip(p0, -kh, kh)
    pairs, rest, signs = _splits(n)
    # every basic split: brakes ``rest`` at ±k, the pair solving the 2 × 2 system left (Cramer)
    fixed = signs[None, :, :] * kh[rest][:, None, :]  # (P, S, n−2)
    rhs = r - np.einsum("psj,pja->psa", fixed, Gh[rest])  # (P, S, 2)
    g0, g1 = Gh[pairs[:, 0]], Gh[pairs[:, 1]]  # columns of the 2 × 2 system [g0 g1] (p0, p1) = rhs
    det = g0[:, 0] * g1[:, 1] - g0[:, 1] * g1[:, 0]
    ok = np.abs(det) > 1e-12 * np.hypot(*g0.T) * np.hypot(*g1.T)
    d = np.where(ok, det, 1.0)[:, None]
    x0 = (rhs[..., 0] * g1[:, None, 1] - rhs[..., 1] * g1[:, None, 0]) / d
    x1 = (g0[:, None, 0] * rhs[..., 1] - g0[:, None, 1] * rhs[..., 0]) / d
    P = np.zeros(fixed.shape[:2] + (n,))
    for c in range(rest.shape[1]):
        P[np.arange(len(pairs)), :, rest[:, c]] = fixed[:, :, c]
    P[np.arange(len(pairs)), :, pairs[:, 0]] = x0
    P[np.arange(len(pairs)), :, pairs[:, 1]] = x1
    feasible = ok[:, None] & np.all(np.abs(P) <= kh * (1 + 1e-9), axis=-1)
    if not feasible.any():
        return np.clip(p0, -kh, kh)
    norms = np.where(feasible, (P**2).sum(-1), np.inf).ravel()
    return np.clip(P.reshape(-1, n)[int(np.argmin(norms))], -kh, kh)
