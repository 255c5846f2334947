"""Workspace maps: design indices over the reachable workspace (Section 6).

Indices, per configuration (all vectorised over leading axes):
  - ``displayable_fraction``: fraction of endpoint-force directions displayable
    (inside the passive FME), averaged over endpoint-velocity directions.
  - ``worst_angle``: worst case, over velocity and force directions, of the
    angle from a desired force to the nearest displayable direction (rad); the
    paper's "the nearest reference force is 90° away", taken to the worst.
  - ``isotropy``: FME isotropy σ_min/σ_max (Eq. 6).
  - ``manipulability``: √det(J Jᵀ).

Velocity directions become joint-velocity sign patterns through β̇ = J⁻¹ v.
A redundant arm (n > 2 brakes) realises v in many ways; the planner can hold
n − 2 brakes and let two move, so a force counts as displayable if some such
choice displays it (this is how the 3-link's six reference forces widen the
passive FME).

Input checks: ``workspace_grid`` and ``inverse_kinematics_2link`` validate
the link lengths (``MechanismError``); the indices take Jacobians from the
validated ``kinematics.jacobian`` and assume valid input.
"""

from __future__ import annotations

from itertools import combinations
from typing import Callable, NamedTuple

import numpy as np

from . import description as _general
from .description import BrakeKinematics
from .errors import MechanismError
from .fme import isotropy, manipulability
from .kinematics import validate_links
from .passive import CONE_TOL

INDEXES = ("displayable_fraction", "worst_angle", "isotropy", "manipulability")
# Which way is better, to pick the best posture of a redundant arm.
HIGHER_IS_BETTER = {"displayable_fraction": True, "worst_angle": False, "isotropy": True, "manipulability": True}


def _unit_circle(m: int) -> np.ndarray:
    a = (np.arange(m) + 0.5) * (2 * np.pi / m)
    return np.stack([np.cos(a), np.sin(a)], axis=-1)


def velocity_patterns(jacobian, velocity) -> np.ndarray:
    """Sign patterns (..., V, P, n) realising endpoint velocities (V, 2) with two free brakes.

    P = C(n, 2) choices of the free pair (the others held); a pair that cannot
    produce the velocity (singular 2x2 block) gives an all-NaN pattern.
    """
    if isinstance(jacobian, BrakeKinematics):  # f − 2 brakes held (module ``description``)
        return _general.velocity_patterns(_general.describe(jacobian), velocity)
    J = np.asarray(jacobian, dtype=float)
    n = J.shape[-1]
    v = np.asarray(velocity, dtype=float)
    pats = []
    for a, b in combinations(range(n), 2):
        ja, jb = J[..., :, a], J[..., :, b]
        det = ja[..., 0] * jb[..., 1] - ja[..., 1] * jb[..., 0]
        scale = (ja**2).sum(-1) + (jb**2).sum(-1)
        ok = np.abs(det) > 1e-9 * scale
        d = np.where(ok, det, np.nan)[..., None]
        # Cramer's rule for [J_a J_b] (β̇_a, β̇_b) = v, for every velocity direction.
        qa = (v[:, 0] * jb[..., None, 1] - v[:, 1] * jb[..., None, 0]) / d
        qb = (ja[..., None, 0] * v[:, 1] - ja[..., None, 1] * v[:, 0]) / d
        s = np.zeros(qa.shape + (n,))
        s[..., a], s[..., b] = np.sign(qa), np.sign(qb)
        s[~np.isfinite(qa)] = np.nan
        pats.append(s)
    return np.stack(pats, axis=-2)


def displayable_directions(jacobian, n_velocity: int = 24, n_force: int = 180) -> np.ndarray:
    """Which force directions are displayable, (..., n_velocity, n_force) bool (Section 4).

    A velocity direction no brake pair can produce (singular configuration)
    counts as nothing displayable; see ``realisable_velocities``.
    """
    f = _unit_circle(n_force)
    v = _unit_circle(n_velocity)
    if isinstance(jacobian, BrakeKinematics):
        desc = _general.describe(jacobian)
        pats = _general.velocity_patterns(desc, v)  # (..., V, P, m)
        out = np.zeros(pats.shape[:-2] + (n_force,), dtype=bool)
        lead = (slice(None),) * (pats.ndim - 3)
        for p in range(pats.shape[-2]):
            s = pats[..., p, :]  # (..., V, m)
            ok = _general.is_displayable(_general.BrakeKinematics(desc.endpoint[..., None, None, :, :],
                                                                  desc.brakes[..., None, None, :, :]),
                                         np.nan_to_num(s)[..., :, None, :], f[(None,) * (s.ndim - 1)])
            out |= ok & ~np.isnan(s).any(-1)[lead + (slice(None), None)]
        return out
    J = np.asarray(jacobian, dtype=float)
    jf = np.einsum("...kn,fk->...nf", J, f)  # brake torques of each unit force
    tol = CONE_TOL * np.sqrt((J**2).sum((-2, -1)))[..., None, None]
    pats = velocity_patterns(J, v)  # (..., V, P, n)
    out = np.zeros(pats.shape[:-2] + (n_force,), dtype=bool)
    for p in range(pats.shape[-2]):
        ok = np.ones(pats.shape[:-2] + (n_force,), dtype=bool)
        for i in range(J.shape[-1]):
            s = pats[..., :, p, i][..., None]
            t = jf[..., i, :][..., None, :]
            ok &= np.where(s > 0, t <= tol, np.where(s < 0, t >= -tol, ~np.isnan(s)))
        out |= ok
    return out


def realisable_velocities(jacobian, n_velocity: int = 24) -> np.ndarray:
    """Which sampled velocity directions some pair of free brakes produces, (..., n_velocity) bool."""
    pats = velocity_patterns(jacobian, _unit_circle(n_velocity))
    return np.any(np.all(np.isfinite(pats), axis=-1), axis=-1)


def _over_velocities(per_velocity, jacobian, n_velocity, reduce):
    # Average / worst over the velocity directions the arm can produce; NaN if none (singular).
    ok = realisable_velocities(jacobian, n_velocity)
    return np.where(ok.any(-1), reduce(np.where(ok, per_velocity, 0.0), ok), np.nan)


def displayable_fraction(jacobian, n_velocity: int = 24, n_force: int = 180) -> np.ndarray:
    """Fraction ∈ [0, 1] of force directions displayable, averaged over velocity directions.

    NaN at a singular configuration (no velocity direction realisable).

    Example: at the paper's θ = (45°, 90°), l1 = l2 = 1 m, a passive FME covers
    about a fifth of the force directions, the redundant 3-link of
    ``docs/analysis.md`` (six reference forces) about a quarter:

    >>> import numpy as np
    >>> from passive_haptics.mechanism import displayable_fraction, jacobian
    >>> round(float(displayable_fraction(jacobian([1.0, 1.0], np.radians([45, 90])))), 4)
    0.1903
    >>> round(float(displayable_fraction(jacobian([1.0, 0.8, 0.5], np.radians([30, 50, 40])))), 4)
    0.2417
    """
    per_v = displayable_directions(jacobian, n_velocity, n_force).mean(axis=-1)
    return _over_velocities(per_v, jacobian, n_velocity,
                            lambda x, ok: x.sum(-1) / np.maximum(ok.sum(-1), 1))


def worst_angle(jacobian, n_velocity: int = 24, n_force: int = 180) -> np.ndarray:
    """Worst angle (rad) from a desired force direction to the nearest displayable one.

    Per velocity direction it is half the widest gap between displayable
    directions (a wedge of width w gives π − w/2); the maximum over velocity
    directions is returned; π when nothing is displayable, NaN at a singular
    configuration. Resolution π/n_force.

    Example (the paper's θ = (45°, 90°), l1 = l2 = 1 m; degrees):

    >>> import numpy as np
    >>> from passive_haptics.mechanism import jacobian, worst_angle
    >>> round(float(np.degrees(worst_angle(jacobian([1.0, 1.0], np.radians([45, 90]))))), 1)
    158.0
    """
    ok = displayable_directions(jacobian, n_velocity, n_force)
    m = ok.shape[-1]
    doubled = np.concatenate([ok, ok], axis=-1)
    idx = np.arange(2 * m)
    last_true = np.maximum.accumulate(np.where(doubled, idx, -1), axis=-1)
    run = np.where(last_true >= 0, idx - last_true, 0).max(axis=-1)  # longest run of misses
    gap = np.where(ok.any(-1), (run + 1) * (2 * np.pi / m), 2 * np.pi)
    gap = np.where(ok.all(-1), 0.0, gap)
    return _over_velocities(gap / 2, jacobian, n_velocity, lambda x, ok: x.max(-1))


INDEX_FUNCTIONS: dict[str, Callable] = {
    "displayable_fraction": displayable_fraction,
    "worst_angle": worst_angle,
    "isotropy": lambda J, *a: isotropy(J),
    "manipulability": lambda J, *a: manipulability(J),
}


def inverse_kinematics_2link(l1: float, l2: float, point, elbow: int = +1) -> np.ndarray:
    """Joint angles (..., 2) in rad reaching ``point`` (..., 2) m; NaN where out of reach.

    ``elbow`` = +1 takes θ2 ≥ 0 (the paper's θ2 = 90° posture), −1 θ2 ≤ 0.

    Example: back from the paper's endpoint P = (0, √2) m to θ = (45°, 90°):

    >>> import numpy as np
    >>> from passive_haptics.mechanism import inverse_kinematics_2link
    >>> np.degrees(inverse_kinematics_2link(1.0, 1.0, [0.0, np.sqrt(2.0)])).round(3).tolist()
    [45.0, 90.0]
    """
    l1, l2 = validate_links([l1, l2])
    p = np.asarray(point, dtype=float)
    r2 = (p**2).sum(-1)
    c2 = (r2 - l1 * l1 - l2 * l2) / (2 * l1 * l2)
    reach = np.abs(c2) <= 1.0 + 1e-12
    t2 = elbow * np.arccos(np.clip(np.where(reach, c2, np.nan), -1.0, 1.0))
    t1 = np.arctan2(p[..., 1], p[..., 0]) - np.arctan2(l2 * np.sin(t2), l1 + l2 * np.cos(t2))
    return np.stack([t1, t2], axis=-1)


class WorkspaceGrid(NamedTuple):
    """x, y: (N,) grid coordinates, m; theta: (N, N, P, n) joint angles rad (NaN: unreachable), indexed [iy, ix]."""

    x: np.ndarray
    y: np.ndarray
    theta: np.ndarray


def workspace_grid(links, grid: int, postures: int = 12, elbow: int = +1, seed: int = 0) -> WorkspaceGrid:
    """Configurations over an N × N grid of endpoint positions covering the reach Σ l (m).

    Two links: the inverse kinematics of ``elbow``. More links: ``postures``
    orientations of the links beyond the second (evenly spaced for three links,
    seeded random for more), each solved for the first two by inverse kinematics.
    """
    links = validate_links(links)
    n = links.size
    if n == 1:
        raise MechanismError("links", "a workspace map needs at least two links")
    for name, value in (("grid", grid), ("postures", postures)):
        if isinstance(value, bool) or int(value) != value or value < 1:
            raise MechanismError(name, f"must be a whole number ≥ 1, got {value}")
    reach = links.sum()
    xs = np.linspace(-reach, reach, int(grid))
    X, Y = np.meshgrid(xs, xs)
    P = np.stack([X, Y], axis=-1)
    if n == 2:
        return WorkspaceGrid(xs, xs, inverse_kinematics_2link(links[0], links[1], P, elbow)[:, :, None, :])
    if n == 3:
        phis = ((np.arange(postures) + 0.5) * (2 * np.pi / postures))[:, None]
    else:
        phis = np.random.default_rng(seed).uniform(0, 2 * np.pi, (postures, n - 2))
    tail = (links[2:] * np.cos(phis)).sum(-1), (links[2:] * np.sin(phis)).sum(-1)
    wrist = P[:, :, None, :] - np.stack(tail, axis=-1)
    t12 = inverse_kinematics_2link(links[0], links[1], wrist, elbow)
    absolute = np.concatenate([np.cumsum(t12, -1), np.broadcast_to(phis, wrist.shape[:-1] + (n - 2,))], -1)
    theta = np.diff(absolute, axis=-1, prepend=0.0)
    return WorkspaceGrid(xs, xs, theta)
