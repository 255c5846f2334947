"""Passive constraint, reference forces, passive FME and displayability (Sections 2 and 4).

A brake can only dissipate: its torque opposes the joint velocity (slip) or
holds against the user's push (stick). Mapping the allowed brake torques
through τ = Jᵀ F (Eq. 5) gives the passive FME, a sector of the FME bounded by
*reference forces*: the endpoint forces with one brake released and the
others giving ‖τ‖ = 1 N·m. A reference force with brake i released is normal
to the i-th column J_i of the Jacobian (w.r.t. the brake coordinates).

Labels: for two brakes, exactly the paper's A: τ = (0, −1), B: (+1, 0),
C: (0, +1), D: (−1, 0). For n brakes, ``R{i}{±}``: brake i released, ± the
sign of the torque of the lowest-numbered other brake (so for n = 2,
A = R1−, B = R2+, C = R1+, D = R2−).

Velocity sign patterns s ∈ {−1, 0, +1}ⁿ (3ⁿ of them) select the passive FME:
a moving brake (s_i ≠ 0) needs s_i τ_i ≤ 0; a brake at rest may take either
sign (Eq. 4). With no brake moving the passive FME is the whole ellipse.
For the 2-link the paper's regions (Section 4: Fig. 3 numbers them, Fig. 4
shows their torques, Fig. 5 their passive FMEs) are the patterns
1: (+1, +1), 2: (−1, +1), 3: (−1, −1), 4: (+1, −1), bounded by A-D, A-B, B-C
and C-D respectively.

These functions take a Jacobian from the validated ``kinematics.jacobian``
and assume valid, finite input (the planner calls them per tick).
"""

from __future__ import annotations

from functools import lru_cache
from typing import NamedTuple

import numpy as np

from . import description as _general
from .description import BrakeKinematics
from .kernels import two_brakes
from .kernels.two_brakes import CONE_TOL
from .modes import MODE_NAMES, BrakeMode  # noqa: F401 - MODE_NAMES re-exported

# Per-joint brake modes returned by ``passive_constraint`` (see ``modes.BrakeMode``), as plain
# ints: the per-tick code hands them on into messages, whose int fields are exactly int.
FREE = BrakeMode.FREE.value
SLIP = BrakeMode.SLIP.value
STICK = BrakeMode.STICK.value
RELEASED = BrakeMode.RELEASED.value


class PassiveConstraint(NamedTuple):
    """Result of ``passive_constraint``; all arrays (..., n).

    torque: brake torques τ_C in N·m (never of the sign of a joint velocity outside the stick band).
    mode: per-joint FREE / SLIP / STICK / RELEASED.
    capacity: friction capacity to command in N·m (≥ 0): |τ_Cd| where the brake engages, else 0.
    """

    torque: np.ndarray
    mode: np.ndarray
    capacity: np.ndarray


def passive_constraint(qdot, tau_cd, tau_h, delta: float = 0.0) -> PassiveConstraint:
    """Brake torques from desired torques under the stick-slip model, Eqs. 3-4.

    qdot: joint (brake-coordinate) velocities (..., n), rad/s.
    tau_cd: desired brake torques (..., n), N·m, e.g. Jᵀ F_Cd (Eq. 5).
    tau_h: human joint torques (..., n), N·m, from the torque sensors.
    delta: stick band in rad/s; |θ̇| < δ counts as at rest.

    Slip (|θ̇| ≥ δ): τ_C = τ_Cd if sgn θ̇ ≠ sgn τ_Cd, else 0 (Eq. 3).
    Stick (|θ̇| < δ): τ_C = −τ_H if sgn τ_H ≠ sgn τ_Cd, else 0 (Eq. 4) — the
    pullback release: the brake lets go the moment the user pulls away. The
    stick reaction is bounded by the capacity |τ_Cd|; past it the joint breaks
    away and τ_C = τ_Cd.

    Example, slip (Eq. 3): the paper's configuration moving in region 2,
    θ̇ = (−1, 1) rad/s, asked for F_Cd = (−1, 0) N, so τ_Cd = Jᵀ F_Cd (Eq. 5).
    Brake 1 opposes its joint's motion and applies τ_Cd1; brake 2 would push
    joint 2 along its motion and is released:

    >>> import numpy as np
    >>> from passive_haptics.mechanism import MODE_NAMES, jacobian, passive_constraint
    >>> J = jacobian([1.0, 1.0], np.radians([45, 90]))
    >>> tau_cd = J.T @ [-1.0, 0.0]
    >>> pc = passive_constraint([-1.0, 1.0], tau_cd, [0.0, 0.0])
    >>> pc.torque.round(3).tolist(), [MODE_NAMES[m] for m in pc.mode.tolist()]
    ([1.414, 0.0], ['slip', 'released'])

    Stick (Eq. 4), both joints at rest within δ: brake 1 holds against the
    push τ_H1 = −0.2 N·m (τ_C1 = −τ_H1) with capacity |τ_Cd1|; on joint 2 the
    user pulls back (sgn τ_H2 = sgn τ_Cd2), so brake 2 lets go:

    >>> pc = passive_constraint([0.0, 0.0], [0.5, -0.5], [-0.2, -0.2], delta=0.01)
    >>> pc.torque.tolist(), pc.capacity.tolist(), [MODE_NAMES[m] for m in pc.mode.tolist()]
    ([0.2, 0.0], [0.5, 0.0], ['stick', 'released'])

    A push beyond the capacity breaks the joint away (slip at τ_Cd):

    >>> pc = passive_constraint([0.0], [0.5], [-0.7], delta=0.01)
    >>> pc.torque.tolist(), [MODE_NAMES[m] for m in pc.mode.tolist()]
    ([0.5], ['slip'])
    """
    qdot = np.asarray(qdot, dtype=float)
    tau_cd = np.asarray(tau_cd, dtype=float)
    tau_h = np.asarray(tau_h, dtype=float)
    moving = (np.abs(qdot) >= delta) & (qdot != 0)
    s_v, s_d, s_h = np.sign(qdot), np.sign(tau_cd), np.sign(tau_h)
    wanted = s_d != 0
    opposes = moving & wanted & (s_v != s_d)
    holds = ~moving & wanted & (s_h != s_d)
    breakaway = holds & (np.abs(tau_h) > np.abs(tau_cd))
    torque = np.where(opposes | breakaway, tau_cd, np.where(holds, -tau_h, 0.0))
    capacity = np.where(opposes | holds, np.abs(tau_cd), 0.0)
    mode = np.full(np.broadcast(qdot, tau_cd, tau_h).shape, RELEASED, dtype=np.int8)
    mode[~wanted] = FREE
    mode[opposes | breakaway] = SLIP
    mode[holds & ~breakaway] = STICK
    return PassiveConstraint(torque, mode, capacity)


def velocity_pattern(qdot, delta: float = 0.0) -> np.ndarray:
    """Sign pattern s ∈ {−1, 0, +1} (..., n) of the joint velocities (rad/s); |θ̇| < δ gives 0.

    For two joints, (−1, +1) is the paper's region 2 (Section 4; see the module docstring).

    Example:

    >>> from passive_haptics.mechanism import velocity_pattern
    >>> velocity_pattern([-1.0, 2.0, 0.0005], delta=1e-3).tolist()
    [-1, 1, 0]
    """
    qdot = np.asarray(qdot, dtype=float)
    moving = (np.abs(qdot) >= delta) & (qdot != 0)
    return np.where(moving, np.sign(qdot), 0.0).astype(np.int8)


@lru_cache(maxsize=None)
def reference_order(n: int) -> tuple[tuple[int, int], ...]:
    """(released brake index, sign) of each reference force, in label order."""
    if n == 2:
        return ((0, -1), (1, +1), (0, +1), (1, -1))  # A, B, C, D
    return tuple((i, s) for i in range(n) for s in (-1, +1))


@lru_cache(maxsize=None)
def reference_labels(n: int) -> tuple[str, ...]:
    """Labels of the 2n reference forces: A-D for two brakes, else R1-, R1+, R2-, ..."""
    if n == 2:
        return ("A", "B", "C", "D")
    return tuple(f"R{i + 1}{'+' if s > 0 else '-'}" for i, s in reference_order(n))


class ReferenceForces(NamedTuple):
    """The 2n reference forces of a configuration (Section 4).

    forces: (..., 2n, 2) endpoint forces, N, normal to the released brake's Jacobian column.
    torques: (..., 2n, n) their brake torques, N·m, unit norm, the released one 0.
    released: (2n,) index of the released brake of each.
    labels: (2n,) labels, see the module docstring.
    NaN where the configuration is singular (no force has ‖Jᵀ F‖ = 1 there).
    """

    forces: np.ndarray
    torques: np.ndarray
    released: np.ndarray
    labels: tuple[str, ...]


def reference_forces(jacobian) -> ReferenceForces:
    """Reference forces: brake i released (τ_i = 0, so F ⊥ J_i) and ‖Jᵀ F‖ = 1 (Eqs. 5-6, Fig. 5).

    ``jacobian``: (..., 2, n) w.r.t. the brake coordinates, m/rad.

    Example: the paper's θ = (45°, 90°), l1 = l2 = 1 m. A points along +y and
    B along (−1, 1); their brake torques are exactly the paper's A: τ = (0, −1),
    B: (+1, 0), C: (0, +1), D: (−1, 0):

    >>> import numpy as np
    >>> from passive_haptics.mechanism import jacobian, reference_forces
    >>> r = reference_forces(jacobian([1.0, 1.0], np.radians([45, 90])))
    >>> r.labels
    ('A', 'B', 'C', 'D')
    >>> (r.forces.round(3) + 0.0).tolist()
    [[0.0, 1.414], [-0.707, 0.707], [0.0, -1.414], [0.707, -0.707]]
    >>> r.torques.tolist()
    [[0.0, -1.0], [1.0, 0.0], [0.0, 1.0], [-1.0, 0.0]]
    """
    if isinstance(jacobian, BrakeKinematics):  # any mechanism (module ``description``)
        return _general.reference_forces(_general.describe(jacobian))
    J = np.asarray(jacobian, dtype=float)
    if J.shape[-1] == 2:
        return _reference_forces_two(J)
    return _reference_forces_general(J)


_TWO_TORQUES = np.array([[0.0, -1.0], [1.0, 0.0], [0.0, 1.0], [-1.0, 0.0]])


def _reference_forces_two(J):
    j00, j01, j10, j11 = J[..., 0, 0], J[..., 0, 1], J[..., 1, 0], J[..., 1, 1]
    rows = ((j00, j01), (j10, j11))
    det = two_brakes.determinant(rows)
    scale = np.abs(j00) + np.abs(j01) + np.abs(j10) + np.abs(j11)
    det = np.where(np.abs(det) > 1e-12 * scale**2, det, np.nan)  # singular: NaN forces
    with np.errstate(invalid="ignore", over="ignore"):  # NaN where singular; a tiny J may overflow to inf
        forces = np.stack([np.stack(f, -1) for f in two_brakes.reference_forces(rows, det)], -2)
    torques = np.where(np.isnan(det)[..., None, None], np.nan, _TWO_TORQUES)
    return ReferenceForces(forces, torques, np.array([0, 1, 0, 1]), reference_labels(2))


def _reference_forces_general(J):
    n = J.shape[-1]
    order = reference_order(n)
    released = np.array([i for i, _ in order])
    signs = np.array([s for _, s in order], dtype=float)
    Jc = J[..., :, released]
    # Rotating the released column by +90° gives the one direction with τ_i = 0.
    fx, fy = -Jc[..., 1, :], Jc[..., 0, :]
    tau0 = fx[..., :, None] * J[..., 0, None, :] + fy[..., :, None] * J[..., 1, None, :]
    norm = np.sqrt((tau0**2).sum(-1))
    # The label's sign is that of the lowest-numbered other brake's torque...
    rows = np.arange(2 * n)
    ref = tau0[..., rows, np.where(released == 0, 1, 0)]
    weak = np.abs(ref) <= CONE_TOL * norm
    if n > 2 and np.any(weak):
        # ...or, where that one is 0 at this configuration, of the next one that is not.
        others = np.ones((2 * n, n), dtype=bool)
        others[rows, released] = False
        significant = (np.abs(tau0) > CONE_TOL * norm[..., None]) & others
        first = np.argmax(significant, axis=-1)
        ref = np.where(weak, np.take_along_axis(tau0, first[..., None], -1)[..., 0], ref)
    with np.errstate(invalid="ignore", divide="ignore"):
        scale = np.where(norm > 0, signs * np.sign(ref) / norm, np.nan)
    forces = np.stack([fx * scale, fy * scale], axis=-1)
    return ReferenceForces(forces, tau0 * scale[..., None], released, reference_labels(n))


class PassiveCone(NamedTuple):
    """Passive FME of a velocity sign pattern: the cone of displayable forces (Section 4).

    edges: (..., 2n, 2) the reference forces (N); ``mask`` marks those bounding the cone.
    mask: (..., 2n) bool.
    full: (...,) bool, no brake moving: every force is displayable (the whole FME).
    labels: (2n,) labels of ``edges``.
    """

    edges: np.ndarray
    mask: np.ndarray
    full: np.ndarray
    labels: tuple[str, ...]


def passive_cone(jacobian, pattern, refs: ReferenceForces | None = None) -> PassiveCone:
    """Bounding reference forces of the passive FME for the sign pattern ``pattern`` (..., n).

    A moving brake i (s_i ≠ 0) allows s_i τ_i ≤ 0, a half-plane of forces whose
    boundary is normal to J_i; the cone is their intersection, bounded by the
    reference forces of moving brakes that satisfy every other constraint
    (e.g. region 2 of the 2-link, s = (−1, +1), is bounded by A and B).

    Example: region 2 at the paper's θ = (45°, 90°), l1 = l2 = 1 m:

    >>> import numpy as np
    >>> from passive_haptics.mechanism import jacobian, passive_cone
    >>> cone = passive_cone(jacobian([1.0, 1.0], np.radians([45, 90])), [-1, 1])
    >>> [label for label, bounds in zip(cone.labels, cone.mask.tolist()) if bounds], bool(cone.full)
    (['A', 'B'], False)
    """
    if isinstance(jacobian, BrakeKinematics):
        return _general.passive_cone(_general.describe(jacobian), pattern, refs)
    refs = reference_forces(jacobian) if refs is None else refs
    s = np.asarray(pattern, dtype=float)
    allowed = np.all(s[..., None, :] * refs.torques <= CONE_TOL, axis=-1)
    boundary = s[..., refs.released] != 0
    return PassiveCone(refs.forces, allowed & boundary, np.all(s == 0, axis=-1), refs.labels)


def is_displayable(jacobian, pattern, force) -> np.ndarray:
    """Whether ``force`` (..., 2) in N lies in the passive FME of ``pattern`` (Section 4).

    Membership means s_i (Jᵀ F)_i ≤ 0 for every moving brake, so
    F · v = (Jᵀ F) · θ̇ ≤ 0 for any velocity with that pattern (Eq. 8).

    Example: Section 4's worked example, region 2 at θ = (45°, 90°), l1 = l2 = 1 m.
    Neither +x nor −x is displayable; a force between A (+y) and B is. With
    θ̇ = (−1, 1) the +x force would do positive work, F · v > 0 (Eq. 8 fails):

    >>> import numpy as np
    >>> from passive_haptics.mechanism import is_displayable, jacobian
    >>> J = jacobian([1.0, 1.0], np.radians([45, 90]))
    >>> [bool(is_displayable(J, [-1, 1], F)) for F in ([1.0, 0.0], [-1.0, 0.0], [-0.3, 1.0])]
    [False, False, True]
    >>> round(float(np.dot([1.0, 0.0], J @ [-1.0, 1.0])), 3)
    0.707
    """
    if isinstance(jacobian, BrakeKinematics):
        return _general.is_displayable(_general.describe(jacobian), pattern, force)
    J = np.asarray(jacobian, dtype=float)
    F = np.asarray(force, dtype=float)
    tau = F[..., 0, None] * J[..., 0, :] + F[..., 1, None] * J[..., 1, :]
    scale = np.sqrt((J**2).sum((-2, -1))) * np.hypot(F[..., 0], F[..., 1])
    s = np.asarray(pattern, dtype=float)
    return np.all(s * tau <= CONE_TOL * scale[..., None], axis=-1)


class Approximation(NamedTuple):
    """Best displayable approximation of a desired force (Section 4); arrays over (...).

    force: (..., 2) the approximation in N (F_Cd itself when displayable).
    displayable: F_Cd lies in the passive cone.
    nearest: index of the bounding reference force nearest to F_Cd in angle (−1: cone has no edge).
    angle_to_nearest: angle from F_Cd to it, rad (NaN when the cone has no edge).
    edge: index of the reference force the approximation lies along (−1 when F_Cd is displayable).
    angle_error: angle between F_Cd and the approximation's direction, rad.
    magnitude_error: ‖approximation‖ − ‖F_Cd‖, N.
    """

    force: np.ndarray
    displayable: np.ndarray
    nearest: np.ndarray
    angle_to_nearest: np.ndarray
    edge: np.ndarray
    angle_error: np.ndarray
    magnitude_error: np.ndarray


STRATEGIES = ("nearest_reference", "projection")


def approximate_force(jacobian, pattern, force, strategy: str = "nearest_reference",
                      cone: PassiveCone | None = None) -> Approximation:
    """Displayable approximation of ``force`` (..., 2, N) in the passive cone of ``pattern``.

    Strategies:
      - ``"nearest_reference"`` (Section 4): the bounding reference force nearest
        in angle, scaled by the projection of F_Cd onto it, max(F_Cd·ê, 0) ê.
        In the plane this is also the Euclidean least-squares projection onto
        the (convex) cone.
      - ``"projection"``: least-squares projection onto the cone in the torque
        metric, the displayable F minimising ‖Jᵀ(F − F_Cd)‖ (brake torques
        closest to the desired ones). For two brakes this is exactly what the
        bare passive constraint (Eq. 3) displays when it zeroes the forbidden
        torques.
    Either is displayable and equals F_Cd when F_Cd is displayable.

    Example: Section 4's worked example, region 2 at θ = (45°, 90°),
    l1 = l2 = 1 m. A force in −x is roughly displayed by B, 45° away; a force
    in +x cannot be displayed at all (the nearest reference force, A, is 90° away):

    >>> import numpy as np
    >>> from passive_haptics.mechanism import approximate_force, jacobian, reference_labels
    >>> J = jacobian([1.0, 1.0], np.radians([45, 90]))
    >>> a = approximate_force(J, [-1, 1], [-1.0, 0.0])
    >>> bool(a.displayable), reference_labels(2)[a.edge], round(float(np.degrees(a.angle_error)), 1)
    (False, 'B', 45.0)
    >>> a.force.round(3).tolist()
    [-0.5, 0.5]
    >>> a = approximate_force(J, [-1, 1], [1.0, 0.0])
    >>> reference_labels(2)[a.nearest], round(float(np.degrees(a.angle_to_nearest)), 1)
    ('A', 90.0)
    >>> (a.force.round(3) + 0.0).tolist()
    [0.0, 0.0]
    """
    if strategy not in STRATEGIES:
        raise ValueError(f"strategy: expected one of {STRATEGIES}, got {strategy!r}")
    general = isinstance(jacobian, BrakeKinematics)
    F = np.asarray(force, dtype=float)
    cone = passive_cone(jacobian, pattern) if cone is None else cone
    inside = is_displayable(jacobian, pattern, F) | cone.full
    # The torque metric: Ĵ Ĵᵀ = M of the FME (a bare J is its own, ‖Jᵀ F‖; module ``description``).
    J = _general.metric_jacobian(jacobian)
    edges = np.nan_to_num(cone.edges)
    enorm = np.hypot(edges[..., 0], edges[..., 1])
    unit = edges / np.where(enorm > 0, enorm, 1.0)[..., None]
    fnorm = np.hypot(F[..., 0], F[..., 1])  # hypot: no underflow for tiny forces
    fhat = F / np.where(fnorm > 0, fnorm, 1.0)[..., None]
    cos = np.where(cone.mask, (unit * fhat[..., None, :]).sum(-1), -np.inf)
    has_edge = np.any(cone.mask, axis=-1)
    nearest = np.where(has_edge, np.argmax(cos, axis=-1), -1)
    cos_near = np.take_along_axis(cos, np.maximum(nearest, 0)[..., None], -1)[..., 0]
    angle_to_nearest = np.where(has_edge, np.arccos(np.clip(cos_near, -1.0, 1.0)), np.nan)

    if strategy == "nearest_reference":
        edge = nearest
        e = _pick(unit, edge)
        along = np.maximum((F * e).sum(-1), 0.0)[..., None] * e
    else:
        tau_d = F[..., 0, None] * J[..., 0, :] + F[..., 1, None] * J[..., 1, :]
        tau_ref = np.nan_to_num(np.asarray(cone.edges) @ J)  # (..., 2n, n), unit norm
        # On the ray β F_k (‖Jᵀ F_k‖ = 1) the torque error is least at β = τ_k · τ_Cd.
        gain = (tau_ref * tau_d[..., None, :]).sum(-1)
        if general:  # ‖Ĵᵀ F_k‖ ≤ 1 there (other torques may hold F_k with less): β = τ_k · τ_Cd / ‖τ_k‖²
            gain = gain / np.maximum((tau_ref**2).sum(-1), 1e-300)
        gain = np.where(cone.mask, gain, -np.inf)
        best = np.argmax(gain, axis=-1)
        best_gain = np.take_along_axis(gain, best[..., None], -1)[..., 0]
        # Nothing positive: the approximation is 0; report the angularly nearest edge.
        edge = np.where(best_gain > 0, best, nearest)
        e_raw = _pick(edges, edge)
        along = np.maximum(best_gain, 0.0)[..., None] * e_raw
        e = _pick(unit, edge)
    approx = np.where(inside[..., None], F, np.where(has_edge[..., None], along, 0.0))
    edge = np.where(inside, -1, edge)
    cos_err = np.where(has_edge, (fhat * e).sum(-1), -1.0)
    angle_error = np.where(inside | (fnorm == 0), 0.0, np.arccos(np.clip(cos_err, -1.0, 1.0)))
    magnitude_error = np.hypot(approx[..., 0], approx[..., 1]) - fnorm
    return Approximation(approx, inside, nearest, angle_to_nearest, edge, angle_error, magnitude_error)


def _pick(vectors, index):
    # vectors (..., k, 2), index (...,) with −1 meaning none (any row; masked by the caller).
    return np.take_along_axis(vectors, np.maximum(index, 0)[..., None, None], -2)[..., 0, :]
