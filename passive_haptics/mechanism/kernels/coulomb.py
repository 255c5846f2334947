"""The implicit Coulomb step (C1) of ``mechanism.coulomb`` in plain floats, one problem (u ∈ R², m ≤ 5 brakes).

The one implementation of (C1): ``coulomb.coulomb_step`` (arrays in and out) calls ``step``; the five-bar's
simulated device (``kernels.fivebar``) calls it directly. The derivation, the candidates and the held brakes'
least-norm split are in ``mechanism.coulomb``'s docstring; the candidates are tried in its order (0, then the
lines, then the cells in ``itertools.product((−1, +1), repeat=m)`` order: ``_signs``), the first least one taken.
"""

from __future__ import annotations

import math

EPS = 2.220446049250313e-16  # double precision's unit roundoff ×2 (numpy's finfo(float).eps), as lstsq's rcond
_SIGNS: dict = {}
_SPLITS: dict = {}


def subsets(m: int):
    """Every m-tuple of bools, ``itertools.product((False, True), repeat=m)``'s order (the first slowest)."""
    return [tuple(bool(k >> (m - 1 - j) & 1) for j in range(m)) for k in range(1 << m)]


def _signs(m: int):
    """Every sign pattern of m entries, (−1, ..., −1) first, in ``subsets`` order."""
    if m not in _SIGNS:
        _SIGNS[m] = tuple(tuple(1.0 if b else -1.0 for b in use) for use in subsets(m))
    return _SIGNS[m]


def _splits(n: int):
    """(pair, rest) index tuples of the basic splits of n held brakes (pairs i < j, lexicographic)."""
    if n not in _SPLITS:
        _SPLITS[n] = tuple(((i, j), tuple(r for r in range(n) if r not in (i, j)))
                           for i in range(n) for j in range(i + 1, n))
    return _SPLITS[n]


def _sign(x: float) -> float:
    return 1.0 if x > 0 else -1.0 if x < 0 else 0.0


def objective(A, b, G, k, ux: float, uy: float) -> float:
    """f(u) = ½ uᵀ A u − bᵀ u + Σ_i k_i |g_i · u| of (C1)."""
    (a11, a12), (a21, a22) = A
    f = 0.5 * (ux * (a11 * ux + a12 * uy) + uy * (a21 * ux + a22 * uy)) - (b[0] * ux + b[1] * uy)
    for (gx, gy), kj in zip(G, k):
        f += kj * abs(gx * ux + gy * uy)
    return f


def step(A, b, G, k, parallel_tol: float = 1e-12):
    """Solve (C1) for A rows ((a11, a12), (a21, a22)) SPD, b (b1, b2), G rows (g_ix, g_iy), k_i ≥ 0.

    Returns ((ux, uy), impulses p_i (list, N·m·s), held (list of bool)), as ``coulomb.CoulombStep``'s fields.

    >>> u, p, held = step(((1.0, 0.0), (0.0, 1.0)), (2.0, 0.5), ((1.0, 0.0), (0.0, 1.0)), (1.0, 1.0))
    >>> [x + 0.0 for x in u], p, held
    ([1.0, 0.0], [-1.0, -0.5], [False, True])
    """
    (a11, a12), (a21, a22) = A
    b1, b2 = b
    m = len(G)
    norms = [math.hypot(gx, gy) for gx, gy in G]
    best_f, best_u, best = objective(A, b, G, k, 0.0, 0.0), (0.0, 0.0), 0
    # (b) one line held: the soft threshold along t_i ⊥ g_i
    for i, ((gx, gy), n) in enumerate(zip(G, norms)):
        n = max(n, 1e-300)
        tx, ty = -gy / n, gx / n
        a = tx * (a11 * tx + a12 * ty) + ty * (a21 * tx + a22 * ty)
        beta = tx * b1 + ty * b2
        C = 0.0
        for j, ((hx, hy), kj) in enumerate(zip(G, k)):
            if j != i:
                C += kj * abs(tx * hx + ty * hy)
        lam = _sign(beta) * max(abs(beta) - C, 0.0) / a
        ux, uy = lam * tx, lam * ty
        f = objective(A, b, G, k, ux, uy)
        if f < best_f:
            best_f, best_u, best = f, (ux, uy), 1 + i
    # (c) every cell: u = A⁻¹ (b − Σ k_j σ_j g_j)
    det = a11 * a22 - a12 * a21
    for sigma in _signs(m):
        rx, ry = b1, b2
        for (gx, gy), kj, sj in zip(G, k, sigma):
            rx -= sj * kj * gx
            ry -= sj * kj * gy
        ux, uy = (a22 * rx - a12 * ry) / det, (a11 * ry - a21 * rx) / det
        f = objective(A, b, G, k, ux, uy)
        if f < best_f:
            best_f, best_u, best = f, (ux, uy), -1
    ux, uy = best_u
    if best == 0:
        held = [True] * m
    elif best > 0:
        gix, giy = G[best - 1]
        ni = norms[best - 1]
        held = [abs(gx * giy - gy * gix) <= parallel_tol * n * ni for (gx, gy), n in zip(G, norms)]
        if ux == 0.0 and uy == 0.0:
            held = [True] * m
    else:
        held = [False] * m
    p = [0.0 if h else -kj * _sign(gx * ux + gy * uy) for (gx, gy), kj, h in zip(G, k, held)]
    # Σ_held p_i g_i must equal r = A u − b − Σ_slip p_i g_i
    rx, ry = a11 * ux + a12 * uy - b1, a21 * ux + a22 * uy - b2
    for (gx, gy), pj in zip(G, p):
        rx -= pj * gx
        ry -= pj * gy
    idx = [j for j in range(m) if held[j]]
    if idx:
        split = held_split([G[j] for j in idx], [k[j] for j in idx], rx, ry)
        for j, pj in zip(idx, split):
            p[j] = pj
    return (ux, uy), p, held


def _clip(p, k):
    return [min(max(pj, -kj), kj) for pj, kj in zip(p, k)]


def held_split(Gh, kh, rx: float, ry: float):
    """Least-norm p with Σ p_i g_i = r and |p_i| ≤ k_i (``mechanism.coulomb``'s docstring): the unconstrained
    least-norm split p_i = g_i · S⁺ r (S = Σ g_i g_iᵀ; rank 1 where its singular values' ratio is within lstsq's
    rcond) if it
    fits, else the least-norm of the basic splits (all but a pair at ±k, the pair by Cramer's rule)."""
    n = len(Gh)
    s11 = s12 = s22 = det = 0.0
    for i, (gx, gy) in enumerate(Gh):
        s11 += gx * gx
        s12 += gx * gy
        s22 += gy * gy
        for hx, hy in Gh[i + 1:]:
            det += (gx * hy - gy * hx) ** 2  # det S by Cauchy-Binet: accurate where the g's are near parallel
    tr = s11 + s22
    if det > (EPS * max(2, n)) ** 2 * tr * tr:
        wx, wy = (s22 * rx - s12 * ry) / det, (s11 * ry - s12 * rx) / det
    elif tr > 0:  # rank 1: S⁺ = S / tr²
        wx, wy = (s11 * rx + s12 * ry) / (tr * tr), (s12 * rx + s22 * ry) / (tr * tr)
    else:
        wx = wy = 0.0
    p0 = [gx * wx + gy * wy for gx, gy in Gh]
    if n == 1 or all(abs(pj) <= kj * (1 + 1e-12) for pj, kj in zip(p0, kh)):
        return _clip(p0, kh)
    best_norm, best = math.inf, None
    for (i, j), rest in _splits(n):
        (g0x, g0y), (g1x, g1y) = Gh[i], Gh[j]
        d = g0x * g1y - g0y * g1x
        if not abs(d) > 1e-12 * math.hypot(g0x, g0y) * math.hypot(g1x, g1y):
            continue
        for sigma in _signs(n - 2):
            qx, qy = rx, ry
            p = [0.0] * n
            for r, s in zip(rest, sigma):
                p[r] = s * kh[r]
                qx -= p[r] * Gh[r][0]
                qy -= p[r] * Gh[r][1]
            p[i] = (qx * g1y - qy * g1x) / d
            p[j] = (g0x * qy - g0y * qx) / d
            if all(abs(pj) <= kj * (1 + 1e-9) for pj, kj in zip(p, kh)):
                norm = sum(pj * pj for pj in p)
                if norm < best_norm:
                    best_norm, best = norm, p
    return _clip(p0 if best is None else best, kh)
