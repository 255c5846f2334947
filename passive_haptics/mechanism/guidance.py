"""Path guidance along a virtual wall (Section 5): SDOF lines, Eq. 9, Fig. 9, Fig. 7.

SDOF line i is the endpoint path traced when brake i alone is free and every
other brake is locked. Its unit tangent is t_i = J_i / ‖J_i‖ (J_i the i-th
column of the Jacobian w.r.t. the brake coordinates) and its normal
n_i = R(+90°) t_i, which is the direction of the reference forces with brake i
released. With this indexing the factor k_i of Eq. 9, v_r = Σ k_i t_i, is
‖J_i‖ β̇_i and carries the sign of the joint velocity, as the paper states;
for the 2-link, SDOF1 is the circle about joint 1 (the paper's path cd in
Fig. 8) and SDOF2 the circle of radius l2 about joint 2. The paper's wording
"SDOF_i: the endpoint path with brake i locked" would swap the two indices;
Fig. 8 and the signs of k_i in Eq. 9 and Fig. 9 (set by τ_Hi) agree with the
indexing used here.

Input checks: ``simulate_guidance`` validates its arguments (``MechanismError``
naming the argument). ``sdof_tangents``, ``sdof_coefficients`` and
``guidance_verdict`` take a Jacobian from the validated
``kinematics.jacobian`` and assume valid input: the verdict is the planner's
per-tick locking guard.
"""

from __future__ import annotations

import math
from typing import NamedTuple, Protocol

import numpy as np

from . import description as _general
from .description import BrakeKinematics
from .errors import MechanismError
from .kernels.sdof import TANGENT_TOL
from .kinematics import _forward_kinematics, _jacobian, joint_angles, validate_angles, validate_links, validate_transmission
from .passive import FREE, RELEASED, SLIP, STICK, passive_constraint


class SDOFLines(NamedTuple):
    """tangents, normals: (..., n, 2) unit vectors t_i and n_i = R(+90°) t_i (NaN where J_i = 0)."""

    tangents: np.ndarray
    normals: np.ndarray


def sdof_tangents(jacobian) -> SDOFLines:
    """Unit tangents and normals of the SDOF lines (Fig. 8) from J (..., 2, n) in m/rad.

    Example: the paper's θ = (45°, 90°), l1 = l2 = 1 m. t1 (the circle about
    joint 1) is −x at P, t2 (the circle of radius l2 about joint 2) is
    (−1, −1)/√2; n_i is the direction of the reference forces with brake i
    released (n1 along C, n2 along D):

    >>> import numpy as np
    >>> from passive_haptics.mechanism import jacobian, sdof_tangents
    >>> lines = sdof_tangents(jacobian([1.0, 1.0], np.radians([45, 90])))
    >>> (lines.tangents.round(3) + 0.0).tolist()
    [[-1.0, 0.0], [-0.707, -0.707]]
    >>> (lines.normals.round(3) + 0.0).tolist()
    [[0.0, -1.0], [0.707, -0.707]]
    """
    if isinstance(jacobian, BrakeKinematics):  # any mechanism: J q̇_ℓ along each SDOF line (module ``description``)
        cols = _general.sdof_lines(_general.describe(jacobian)).velocity
    else:
        cols = np.swapaxes(np.asarray(jacobian, dtype=float), -1, -2)
    norm = np.sqrt((cols**2).sum(-1, keepdims=True))
    with np.errstate(invalid="ignore", divide="ignore"):
        t = np.where(norm > 0, cols / norm, np.nan)
    return SDOFLines(t, np.stack([-t[..., 1], t[..., 0]], axis=-1))


def sdof_coefficients(jacobian, velocity) -> np.ndarray:
    """Factors k (..., n) of Eq. 9, v_r = Σ k_i t_i, for an endpoint velocity (..., 2) in m/s.

    Two brakes: the unique solution (NaN where t1 ∥ t2). More: the minimum-norm one.
    k_i is in m/s; k_i = ‖J_i‖ β̇_i when v_r = J β̇.

    Example: at the paper's θ = (45°, 90°), l1 = l2 = 1 m, the region-2 motion
    θ̇ = (−1, 2) rad/s moves P in −y; k = (‖J_1‖·(−1), ‖J_2‖·2) = (−√2, 2),
    each k_i of the sign of θ̇_i:

    >>> import numpy as np
    >>> from passive_haptics.mechanism import jacobian, sdof_coefficients
    >>> J = jacobian([1.0, 1.0], np.radians([45, 90]))
    >>> sdof_coefficients(J, J @ [-1.0, 2.0]).round(3).tolist()
    [-1.414, 2.0]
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
    outward: the signed tangent leaves the wall, or runs along it while bending outwards, or runs
    along it without bending at all (a straight SDOF line on the wall's surface: the endpoint slides
    on it at constant penetration, so the braking does not grow and nothing locks).
    possible: (...) guidance possible — some signed tangent points out of the wall; impossible when
    every signed tangent points into it. Also False where τ_H = 0 (every sign 0): with no push there
    is nothing to guide, and a front end should report "not applicable" (see ``signs``).
    """

    tangents: np.ndarray
    normals: np.ndarray
    signs: np.ndarray
    signed_tangents: np.ndarray
    outward: np.ndarray
    possible: np.ndarray
    bend: np.ndarray | None = None  # (..., n) curvature · n_s of each SDOF line, m/rad² (None: not given)


def guidance_verdict(jacobian, wall_normal, tau_h, curvature=None) -> GuidanceVerdict:
    """Locking guard of Section 5: decompose along the SDOF tangents (Eq. 9) and apply Fig. 9.

    jacobian: (..., 2, n) m/rad; wall_normal: (..., 2) outward wall normal n_s;
    tau_h: (..., n) human torques N·m (their signs set the signs of k_i); for a ``BrakeKinematics``
    (module ``description``) the generalised human force Jᵀ F_H (..., f), whose power on each
    line's q̇_ℓ sets the sign (the five-bar, q = P: F_H itself, in N);
    curvature: optional (..., n, 2) from ``kinematics.sdof_acceleration``, m/rad²,
    deciding a tangent that runs exactly along the wall (Fig. 7: the stick-mode
    circle is tangent to the wall, and bends into it in (a), out of it in (b)).
    Guidance is impossible when every signed tangent points into the wall (none points out of it),
    possible when at least one points out.

    One configuration in plain floats: ``kernels.sdof.verdict`` (the planner's per-sample guard,
    ``guard.lock_verdict``), which agrees with this within ``kernels.BOUND``.

    Example: Fig. 7 at the paper's θ = (45°, 90°), l1 = l2 = 1 m, τ_H = (1, 1) N·m.
    In (a) the wall is below P (n_s along A, +y): t1 runs along the wall and
    bends into it, t2 points into it, so guidance is impossible (the device
    locks). In (b) the wall is above P (n_s along C, −y) and both leave it:

    >>> import numpy as np
    >>> from passive_haptics.mechanism import guidance_verdict, jacobian, sdof_acceleration
    >>> q = np.radians([45, 90])
    >>> J, bend = jacobian([1.0, 1.0], q), sdof_acceleration([1.0, 1.0], q)
    >>> a = guidance_verdict(J, [0.0, 1.0], [1.0, 1.0], bend)
    >>> a.outward.tolist(), bool(a.possible)
    ([False, False], False)
    >>> b = guidance_verdict(J, [0.0, -1.0], [1.0, 1.0], bend)
    >>> b.outward.tolist(), bool(b.possible)
    ([True, True], True)

    Fig. 9's case F_HB: n_s in region 2 (between A and B), τ_H1 < 0 < τ_H2, so
    −t1 and t2 both point into the wall:

    >>> c = guidance_verdict(J, [-0.38268, 0.92388], [-1.0, 1.0], bend)
    >>> c.signs.tolist(), c.outward.tolist(), bool(c.possible)
    ([-1.0, 1.0], [False, False], False)
    """
    lines = sdof_tangents(jacobian)
    n_s = np.asarray(wall_normal, dtype=float)
    n_s = n_s / np.sqrt((n_s**2).sum(-1, keepdims=True))
    if isinstance(jacobian, BrakeKinematics):
        # tau_h is the generalised human force Jᵀ F_H (f,); line ℓ moves with the sign of its power on q̇_ℓ
        q = _general.sdof_lines(_general.describe(jacobian)).qdot
        signs = np.sign((q * np.asarray(tau_h, dtype=float)[..., None, :]).sum(-1))
    else:
        signs = np.sign(np.asarray(tau_h, dtype=float))
    signed = np.nan_to_num(lines.tangents) * signs[..., None]
    along = (signed * n_s[..., None, :]).sum(-1)
    outward = along > TANGENT_TOL
    bend = None
    if curvature is not None:
        bend = (np.asarray(curvature, dtype=float) * n_s[..., None, :]).sum(-1)
        # along the wall: the bend decides; a straight line (no bend either way) stays on the surface
        outward |= (np.abs(along) <= TANGENT_TOL) & (signs != 0) & (bend >= -TANGENT_TOL)
    return GuidanceVerdict(lines.tangents, lines.normals, signs, signed, outward, np.any(outward, axis=-1), bend)


class GuidanceRun(NamedTuple):
    """Quasi-static guidance run, one row per step run (``steps`` rows, fewer with ``until_rest``).

    endpoint: (steps, 2) m, at the start of each step; penetration: (steps,) m ≥ 0;
    modes: (steps, n) FREE/SLIP/STICK/RELEASED; velocity: (steps, n) brake-coordinate
    velocities rad/s; brake_torque, human_torque: (steps, n) N·m; beta: (steps, n) rad;
    locked: every brake stuck while penetrating at some step; locked_step: the first such step (−1: never).
    at_rest: the run ended at a fixed point — every velocity 0 for two steps running, so every later
    step would repeat the last one (only with ``until_rest``).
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
    at_rest: bool = False


def simulate_guidance(links, beta0, wall_point, wall_normal, *, human_force=None, human_torque=None,
                      stiffness: float = 1000.0, damping=1.0, dt: float = 1e-3, steps: int = 600,
                      delta: float = 1e-3, transmission=None, until_rest: bool = False) -> GuidanceRun:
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
    until_rest: stop early, after the first step at which the run reaches a fixed point (every
    velocity 0 for two steps running: the same state and inputs again, so nothing changes any
    more, e.g. once locked); ``steps`` is then the limit. Every argument is validated
    (``MechanismError`` naming it); the loop itself then checks nothing.

    Example: Fig. 7(a), the paper's θ = (45°, 90°), l1 = l2 = 1 m, a wall through
    P with its normal along A (+y), τ_H = (1, 1) N·m; both brakes end stuck
    while P is inside the wall (``phd guide --links 1,1`` runs the same case):

    >>> import numpy as np
    >>> from passive_haptics.mechanism import MODE_NAMES, forward_kinematics, simulate_guidance
    >>> q = np.radians([45, 90])
    >>> run = simulate_guidance([1.0, 1.0], q, forward_kinematics([1.0, 1.0], q), [0.0, 1.0],
    ...                         human_torque=[1.0, 1.0], steps=5000, until_rest=True)
    >>> run.locked, run.locked_step, round(float(run.penetration.max()) * 1e3, 2)
    (True, 321, 7.56)
    >>> [MODE_NAMES[m] for m in run.modes[-1].tolist()]
    ['stick', 'stick']
    """
    if (human_force is None) == (human_torque is None):
        raise MechanismError("human", "give exactly one of human_force and human_torque")
    links = validate_links(links)
    n = links.size
    beta = validate_angles(beta0, n, "beta0").astype(float, copy=True)
    if beta.ndim != 1:
        raise MechanismError("beta0", f"expected one configuration of {n} brake coordinates, got shape {beta.shape}")
    T = None if transmission is None else validate_transmission(transmission, n)
    p_w = _vector(wall_point, 2, "wall_point", "coordinates (x, y) in m")
    n_s = _vector(wall_normal, 2, "wall_normal", "components")
    # Scale first: hypot of two huge components would overflow to inf and give a zero normal.
    top = float(np.abs(n_s).max())
    if not top > 0:
        raise MechanismError("wall_normal", "must be a non-zero vector")
    n_s = n_s / top
    n_s = n_s / float(np.hypot(*n_s))
    if human_force is not None:
        human_force = _vector(human_force, 2, "human_force", "force components in N")
    else:
        human_torque = _vector(human_torque, n, "human_torque", "torques in N·m (one per brake)")
    b = _as_positive(damping, "damping", n)
    for name, value, low_ok in (("stiffness", stiffness, True), ("dt", dt, False), ("delta", delta, True)):
        v = _scalar(value, name)
        if not (math.isfinite(v) and (v >= 0 if low_ok else v > 0)):
            raise MechanismError(name, f"must be a finite number {'≥' if low_ok else '>'} 0, got {value}")
    if isinstance(steps, bool) or not _scalar(steps, "steps").is_integer() or steps < 1:
        raise MechanismError("steps", f"must be a whole number ≥ 1, got {steps}")
    return guidance_loop(SerialGuidance(links, beta, T, human_force, human_torque, b), p_w, n_s, stiffness, dt,
                         int(steps), delta, until_rest)


class GuidanceStep(Protocol):
    """One mechanism in the quasi-static guidance loop (``guidance_loop``): m brakes, one configuration.

    pose(): the endpoint (2,) m at the current configuration, its description made ready for the
    calls below; None at the edge of the workspace (the run ends there).
    brake_torques(force): the brake torques (m,) N·m displaying the endpoint force (2,) N (Eq. 5).
    human_torques(): the user's torques τ_H (m,) N·m on the brakes.
    move(tau_h, capacity, delta): the quasi-static Coulomb step under brake capacities (m,) N·m:
    (rates (m,) rad/s, inside the stick band δ already 0; brake torques (m,) N·m; stuck (m,) bool).
    advance(rates, dt): the configuration after the step of ``move``.
    coordinates(): the braked coordinates (m,) rad, recorded as ``GuidanceRun.beta``.
    """

    def pose(self) -> np.ndarray | None: ...
    def brake_torques(self, force) -> np.ndarray: ...
    def human_torques(self) -> np.ndarray: ...
    def move(self, tau_h, capacity, delta: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]: ...
    def advance(self, rates, dt: float) -> None: ...
    def coordinates(self) -> np.ndarray: ...


class SerialGuidance:
    """``GuidanceStep`` of a serial arm with brakes on β (θ = T β): J of the brake coordinates, τ = Jᵀ F, and
    each brake decoupled, β̇_i = (τ_H,i − sgn(τ_H,i) c_i) / b_i beyond its capacity, else 0 (stuck)."""

    def __init__(self, links, beta, transmission, human_force, human_torque, damping):
        self.links, self.beta, self.T = links, beta, transmission
        self.F_H, self.tau_H, self.b = human_force, human_torque, damping

    def pose(self):
        theta = joint_angles(self.beta, self.T)
        self.J = _jacobian(self.links, theta, self.T)
        return _forward_kinematics(self.links, theta)

    def brake_torques(self, force):
        return self.J.T @ force

    def human_torques(self):
        return self.tau_H if self.F_H is None else self.J.T @ self.F_H

    def move(self, tau_h, capacity, delta):
        excess = np.abs(tau_h) - capacity
        new = np.where(excess > 0, np.sign(tau_h) * excess / self.b, 0.0)
        stuck = np.abs(new) < delta
        new[stuck] = 0.0
        torque = np.where(stuck, -tau_h, -np.sign(tau_h) * np.minimum(capacity, np.abs(tau_h)))
        return new, np.where((capacity > 0) | stuck, torque, 0.0), stuck

    def advance(self, rates, dt):
        self.beta = self.beta + rates * dt

    def coordinates(self):
        return self.beta


def guidance_loop(mech: GuidanceStep, p_w, n_s, stiffness: float, dt: float, steps: int, delta: float,
                  until_rest: bool) -> GuidanceRun:
    """The stepping and recording of ``simulate_guidance`` for any mechanism (``GuidanceStep``), arguments valid.

    Per step: d = max(0, (p_w − x) · n_s), τ_Cd = the brake torques of F_Cd = k d n_s, capacities from the
    passive constraint with the previous rates (Eqs. 3-4), the mechanism's Coulomb step, one row; the run is
    locked at the first step every brake is stuck while penetrating, at rest (``until_rest``) after the first
    step whose rates and the previous ones are all 0, and ends early where ``pose`` reports the edge.
    """
    m = mech.coordinates().size
    qdot = np.zeros(m)
    out = {k: np.zeros((steps, m)) for k in ("velocity", "brake_torque", "human_torque", "beta")}
    endpoint = np.zeros((steps, 2))
    penetration = np.zeros(steps)
    modes = np.zeros((steps, m), dtype=np.int8)
    locked_step = -1
    rows, at_rest = steps, False
    for k in range(steps):
        x = mech.pose()
        if x is None:
            rows = k
            break
        d = max(0.0, float((p_w - x) @ n_s))
        tau_h = mech.human_torques()
        pc = passive_constraint(qdot, mech.brake_torques(stiffness * d * n_s), tau_h, delta)
        new, torque, stuck = mech.move(tau_h, pc.capacity, delta)
        engaged = pc.capacity > 0
        mode = np.where(engaged, np.where(stuck, STICK, SLIP), np.where(pc.mode == FREE, FREE, RELEASED))
        if locked_step < 0 and d > 0 and stuck.all():
            locked_step = k
        endpoint[k], penetration[k], modes[k] = x, d, mode
        out["velocity"][k], out["brake_torque"][k] = new, torque
        out["human_torque"][k], out["beta"][k] = tau_h, mech.coordinates()
        if until_rest and not new.any() and not qdot.any():
            # Step k + 1 would see the same state and rates as step k: a fixed point, nothing changes any more.
            rows, at_rest = k + 1, True
            break
        mech.advance(new, dt)
        qdot = new
    return GuidanceRun(endpoint[:rows], penetration[:rows], modes[:rows], out["velocity"][:rows],
                       out["brake_torque"][:rows], out["human_torque"][:rows], out["beta"][:rows],
                       locked_step >= 0, locked_step, at_rest)


def _scalar(value, argument: str) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        raise MechanismError(argument, f"expected a number, got {value!r}") from None


def _vector(value, size: int, argument: str, what: str) -> np.ndarray:
    """A finite float vector of ``size`` entries."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise MechanismError(argument, f"expected {size} numbers, got {value!r}") from None
    if arr.shape != (size,):
        raise MechanismError(argument, f"expected {size} {what}, got shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise MechanismError(argument, "values must be finite numbers")
    return arr


def _as_positive(value, argument: str, n: int) -> np.ndarray:
    """A scalar or (n,) of finite numbers > 0, broadcast to (n,)."""
    try:
        arr = np.broadcast_to(np.asarray(value, dtype=float), (n,))
    except (TypeError, ValueError):
        raise MechanismError(argument, f"expected a number or {n} numbers, got {value!r}") from None
    if not ((arr > 0) & (arr < np.inf)).all():
        raise MechanismError(argument, f"must be finite and > 0, got {np.asarray(value).tolist()}")
    return arr
