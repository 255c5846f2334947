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

from typing import NamedTuple

import numpy as np

from .kernels.coulomb import step as kernel_step


class CoulombStep(NamedTuple):
    """u: (2,) the new velocity; impulse: (m,) brake impulses p_i, N·m·s; held: (m,) bool, g_i · u = 0 by construction."""

    u: np.ndarray
    impulse: np.ndarray
    held: np.ndarray


def coulomb_step(A, b, G, k, parallel_tol: float = 1e-12) -> CoulombStep:
    """Solve (C1) for A (2, 2) SPD, b (2,), G (m, 2) rows g_i, k (m,) ≥ 0; see the module docstring.

    The arrays' form of the plain-float kernel ``kernels.coulomb.step`` (the one implementation).

    Example: one brake on u_x (g = (1, 0)) and one on u_y, bounds 1: a push b = (2, 0.5) slips
    the first (p_1 = −1) and the second holds (|p_2| = 0.5 ≤ 1):

    >>> import numpy as np
    >>> from passive_haptics.mechanism.coulomb import coulomb_step
    >>> s = coulomb_step(np.eye(2), [2.0, 0.5], np.eye(2), [1.0, 1.0])
    >>> (s.u + 0.0).tolist(), s.impulse.tolist(), s.held.tolist()
    ([1.0, 0.0], [-1.0, -0.5], [False, True])
    """
    A = np.asarray(A, dtype=float).tolist()
    b = np.asarray(b, dtype=float).tolist()
    G = np.asarray(G, dtype=float).tolist()
    k = np.asarray(k, dtype=float).tolist()
    u, p, held = kernel_step(A, b, G, k, parallel_tol)
    return CoulombStep(np.array(u), np.array(p, dtype=float), np.array(held, dtype=bool))
