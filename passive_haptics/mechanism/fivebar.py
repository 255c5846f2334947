"""The planar five-bar with brakes on any of its five joints (Section 5's parallel mechanism).

Geometry (``FiveBar``): base joints B_0 = (−d/2, 0) and B_1 = (+d/2, 0); leg k has a proximal link
a_k from B_k to its elbow E_k and a distal link b_k from E_k to the endpoint P, where the two distal
links meet. Absolute link angles: α_k (proximal), φ_k (distal), so

    E_k = B_k + a_k u(α_k),   P = E_k + b_k u(φ_k),   u(x) = (cos x, sin x).

The five joints (``JOINTS``), angles in rad, in this order: 0 the left base (α_0), 1 the right base
(α_1), 2 the left elbow (φ_0 − α_0), 3 the right elbow (φ_1 − α_1), 4 the endpoint joint
(φ_1 − φ_0); relative angles wrapped to (−π, π].

Modes. Forward kinematics (base angles → P) has two solutions, the endpoint on either side of the
line E_0 → E_1: ``assembly`` = +1 takes the left side (for E_0 left of E_1, P above the elbows),
−1 the right. Inverse kinematics (P → angles) has two per leg: ``working`` = (w_0, w_1) with
α_k = atan2(P − B_k) + w_k arccos(...); (+1, −1), the default, puts both elbows outwards.

Joint rates (virtual work, the issue's θ̇_i = g_i · v). Differentiating P = B_k + a_k u(α_k) +
b_k u(φ_k) and projecting on u(φ_k) and u(α_k), with s_k = sin(φ_k − α_k):

    α̇_k = u(φ_k) · v / (a_k s_k),   φ̇_k = −u(α_k) · v / (b_k s_k)                      (F1)

so g_0 = u(φ_0)/(a_0 s_0), g_1 = u(φ_1)/(a_1 s_1), g_2 = g_φ0 − g_0, g_3 = g_φ1 − g_1, g_4 = g_φ1 − g_φ0.
A brake torque τ_i on joint i does the work τ_i θ̇_i = τ_i g_i · v: it is the endpoint force
F = τ_i g_i, so m brakes give the 2m reference forces ±g_i (Section 4; ``description``).

Singularities (``singularities``), never divided by:
  - type 1 (serial): s_k = 0, leg k stretched or folded; P is on the workspace boundary, the rates
    of (F1) are unbounded (the endpoint cannot move along the leg). Reported per leg; g is NaN there.
  - type 2 (parallel): sin(φ_1 − φ_0) = 0, the distal links collinear; the endpoint can move with the
    base joints held, and brakes on the base joints alone cannot resist a force across the distal
    line (their g's are parallel). The rates (F1) stay finite; whether a brake set loses a force
    direction is ``brake_rank`` (rank of its g's < 2) — elbow brakes cure it.

As a mechanism description (``brake_kinematics``) the generalised coordinates are the endpoint
itself, q = P: J = I and K has rows g_i of the braked joints (``description.BrakeKinematics``), so
the passive FME, displayability, the approximations, the SDOF lines (one brake locked: the endpoint
moves perpendicular to g_i) and the Eq. 9 verdict are the library's, unchanged.

Lengths in m, angles in rad, rates per m (rad/m), vectorised over leading axes.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .description import BrakeKinematics
from .errors import MechanismError, SingularConfigurationError

JOINTS = ("left base", "right base", "left elbow", "right elbow", "endpoint")
# |sin| at or below which a configuration counts as singular (a relative measure: sines are unitless).
SINGULAR_TOL = 1e-6


class FiveBar(NamedTuple):
    """A five-bar: base distance d (m), proximal a (2,) and distal b (2,) link lengths (m), modes."""

    base_m: float
    proximal_m: tuple
    distal_m: tuple
    assembly: int = 1
    working: tuple = (1, -1)


def make_fivebar(base_m=0.1, proximal_m=(0.15, 0.15), distal_m=(0.2, 0.2), assembly: int = 1,
                 working=(1, -1)) -> FiveBar:
    """A validated ``FiveBar`` (``MechanismError`` naming the bad field)."""
    d = float(base_m)
    if not (np.isfinite(d) and d >= 0):
        raise MechanismError("base", f"base distance must be a finite number ≥ 0 m, got {base_m}")
    out = []
    for name, value in (("proximal", proximal_m), ("distal", distal_m)):
        try:
            arr = np.broadcast_to(np.asarray(value, dtype=float), (2,))
        except (TypeError, ValueError):
            raise MechanismError(name, f"expected one or two lengths in m, got {value!r}") from None
        if not (np.isfinite(arr).all() and (arr > 0).all()):
            raise MechanismError(name, f"link lengths must be finite and > 0 m, got {np.asarray(value).tolist()}")
        out.append(tuple(float(x) for x in arr))
    if assembly not in (1, -1):
        raise MechanismError("assembly", f"expected +1 or −1, got {assembly!r}")
    working = tuple(int(w) for w in working)
    if len(working) != 2 or any(w not in (1, -1) for w in working):
        raise MechanismError("working", f"expected two of +1 / −1, got {working!r}")
    return FiveBar(d, out[0], out[1], int(assembly), working)


def _bases(fb: FiveBar) -> np.ndarray:
    return np.array([[-0.5 * fb.base_m, 0.0], [0.5 * fb.base_m, 0.0]])


def _u(x):
    return np.stack([np.cos(x), np.sin(x)], axis=-1)


def _wrap(x):
    return np.mod(x + np.pi, 2 * np.pi) - np.pi


class Pose(NamedTuple):
    """A five-bar configuration.

    endpoint: (..., 2) P in m; elbows: (..., 2, 2) E_0, E_1 in m; theta: (..., 5) joint angles in rad
    (``JOINTS``); reachable: (...) bool (NaN elsewhere).
    """

    endpoint: np.ndarray
    elbows: np.ndarray
    theta: np.ndarray
    reachable: np.ndarray


def _pose(fb: FiveBar, alpha, P) -> Pose:
    a = np.asarray(fb.proximal_m)
    E = _bases(fb) + a[:, None] * _u(alpha)
    r = P[..., None, :] - E
    phi = np.arctan2(r[..., 1], r[..., 0])
    theta = np.stack([_wrap(alpha[..., 0]), _wrap(alpha[..., 1]), _wrap(phi[..., 0] - alpha[..., 0]),
                      _wrap(phi[..., 1] - alpha[..., 1]), _wrap(phi[..., 1] - phi[..., 0])], axis=-1)
    ok = np.isfinite(P).all(-1)
    return Pose(P, E, theta, ok)


def forward_kinematics(fb: FiveBar, q_base) -> Pose:
    """Pose from the base angles q_base = (α_0, α_1) (..., 2) rad, in ``fb.assembly`` mode.

    P is where circles of radii b_0, b_1 about the elbows meet: with c = E_1 − E_0, ρ = ‖c‖,
    p = (ρ² + b_0² − b_1²)/(2ρ), h = √(b_0² − p²), P = E_0 + p ĉ + assembly · h R(+90°) ĉ.
    NaN (``reachable`` False) where the circles do not meet.

    Example: a symmetric five-bar, d = 0.1 m, a = 0.15 m, b = 0.2 m; base angles (120°, 60°):

    >>> import numpy as np
    >>> from passive_haptics.mechanism import fivebar
    >>> fb = fivebar.make_fivebar(0.1, 0.15, 0.2)
    >>> pose = fivebar.forward_kinematics(fb, np.radians([120, 60]))
    >>> (pose.endpoint.round(4) + 0.0).tolist()
    [0.0, 0.286]
    """
    q = np.asarray(q_base, dtype=float)
    a = np.asarray(fb.proximal_m)
    b0, b1 = fb.distal_m
    E = _bases(fb) + a[:, None] * _u(q)
    c = E[..., 1, :] - E[..., 0, :]
    rho = np.hypot(c[..., 0], c[..., 1])
    with np.errstate(invalid="ignore", divide="ignore"):
        chat = c / rho[..., None]
        p = (rho**2 + b0 * b0 - b1 * b1) / (2 * rho)
        h2 = b0 * b0 - p * p
        h = np.sqrt(np.where(h2 >= 0, h2, np.nan))
    perp = np.stack([-chat[..., 1], chat[..., 0]], axis=-1)
    P = E[..., 0, :] + p[..., None] * chat + (fb.assembly * h)[..., None] * perp
    return _pose(fb, q, P)


def inverse_kinematics(fb: FiveBar, endpoint) -> Pose:
    """Pose reaching ``endpoint`` (..., 2) m in ``fb.working`` modes; NaN where a leg cannot reach.

    Leg k: r = P − B_k, α_k = atan2(r) + w_k arccos((‖r‖² + a_k² − b_k²)/(2 a_k ‖r‖)).

    >>> import numpy as np
    >>> from passive_haptics.mechanism import fivebar
    >>> fb = fivebar.make_fivebar(0.1, 0.15, 0.2)
    >>> np.degrees(fivebar.inverse_kinematics(fb, [0.0, 0.28602876]).theta[:2]).round(2).tolist()
    [120.0, 60.0]
    """
    P = np.asarray(endpoint, dtype=float)
    a, b = np.asarray(fb.proximal_m), np.asarray(fb.distal_m)
    r = P[..., None, :] - _bases(fb)
    R = np.hypot(r[..., 0], r[..., 1])
    with np.errstate(invalid="ignore", divide="ignore"):
        c = (R**2 + a**2 - b**2) / (2 * a * R)
    c = np.clip(np.where(np.abs(c) <= 1.0 + 1e-12, c, np.nan), -1.0, 1.0)  # a leg exactly at its reach: rounding
    alpha = np.arctan2(r[..., 1], r[..., 0]) + np.asarray(fb.working) * np.arccos(c)
    P = np.where(np.isfinite(alpha).all(-1, keepdims=True), P, np.nan)
    return _pose(fb, alpha, P)


def _angles(theta):
    th = np.asarray(theta, dtype=float)
    alpha = th[..., :2]
    phi = alpha + th[..., 2:4]
    return alpha, phi


class Singularities(NamedTuple):
    """Distances from both kinds of singularity (see the module docstring).

    leg_sine: (..., 2) s_k = sin(φ_k − α_k), 0 at a type-1 singularity of leg k.
    distal_sine: (...) sin(φ_1 − φ_0), 0 at a type-2 singularity.
    type1: (..., 2) bool, |s_k| ≤ tol; type2: (...) bool, |sin(φ_1 − φ_0)| ≤ tol.
    """

    leg_sine: np.ndarray
    distal_sine: np.ndarray
    type1: np.ndarray
    type2: np.ndarray


def singularities(theta, tol: float = SINGULAR_TOL) -> Singularities:
    """Both kinds of singularity of a pose's joint angles ``theta`` (..., 5) rad."""
    alpha, phi = _angles(theta)
    s = np.sin(phi - alpha)
    s2 = np.sin(phi[..., 1] - phi[..., 0])
    return Singularities(s, s2, ~(np.abs(s) > tol), ~(np.abs(s2) > tol))


class Rates(NamedTuple):
    """θ̇_i = g_i · v for the five joints (F1).

    gradients: (..., 5, 2) g_i in rad/m (NaN at a type-1 singularity: never divided by).
    singular: (...) bool, a type-1 singularity (some leg stretched or folded).
    """

    gradients: np.ndarray
    singular: np.ndarray


def rate_gradients(fb: FiveBar, theta, tol: float = SINGULAR_TOL) -> Rates:
    """The rate gradients g_i of all five joints at ``theta`` (..., 5) rad, (F1).

    Example: at the symmetric pose above, the two base joints turn alike for sideways motion
    and oppositely for vertical motion:

    >>> import numpy as np
    >>> from passive_haptics.mechanism import fivebar
    >>> fb = fivebar.make_fivebar(0.1, 0.15, 0.2)
    >>> th = fivebar.forward_kinematics(fb, np.radians([120, 60])).theta
    >>> fivebar.rate_gradients(fb, th).gradients[:2].round(2).tolist()
    [[-4.47, -5.59], [-4.47, 5.59]]
    """
    alpha, phi = _angles(theta)
    a, b = np.asarray(fb.proximal_m), np.asarray(fb.distal_m)
    s = np.sin(phi - alpha)
    bad = ~(np.abs(s) > tol)
    safe = np.where(bad, 1.0, s)
    g_alpha = _u(phi) / (a * safe)[..., None]
    g_phi = -_u(alpha) / (b * safe)[..., None]
    g = np.stack([g_alpha[..., 0, :], g_alpha[..., 1, :], g_phi[..., 0, :] - g_alpha[..., 0, :],
                  g_phi[..., 1, :] - g_alpha[..., 1, :], g_phi[..., 1, :] - g_phi[..., 0, :]], axis=-2)
    singular = bad.any(-1)
    return Rates(np.where(singular[..., None, None], np.nan, g), singular)


def second_rates(fb: FiveBar, theta, velocity, tol: float = SINGULAR_TOL) -> np.ndarray:
    """θ̈ (..., 5) in rad/s² when the endpoint moves on a straight line at ``velocity`` (..., 2) m/s (P̈ = 0).

    From P̈ = 0: a_k α̈_k u'(α_k) + b_k φ̈_k u'(φ_k) = a_k α̇_k² u(α_k) + b_k φ̇_k² u(φ_k) =: w_k, solved as
    (F1) with v → w_k. NaN at a type-1 singularity.
    """
    alpha, phi = _angles(theta)
    a, b = np.asarray(fb.proximal_m), np.asarray(fb.distal_m)
    v = np.asarray(velocity, dtype=float)[..., None, :]
    s = np.sin(phi - alpha)
    bad = ~(np.abs(s) > tol)
    safe = np.where(bad, 1.0, s)
    ua, up = _u(alpha), _u(phi)
    ad = (up * v).sum(-1) / (a * safe)
    pd = -(ua * v).sum(-1) / (b * safe)
    w = (a * ad**2)[..., None] * ua + (b * pd**2)[..., None] * up
    add = (up * w).sum(-1) / (a * safe)
    pdd = -(ua * w).sum(-1) / (b * safe)
    out = np.stack([add[..., 0], add[..., 1], pdd[..., 0] - add[..., 0], pdd[..., 1] - add[..., 1],
                    pdd[..., 1] - pdd[..., 0]], axis=-1)
    return np.where(bad.any(-1)[..., None], np.nan, out)


def parse_brakes(brakes) -> tuple[int, ...]:
    """Braked joints as a sorted tuple of 2-5 distinct indices in 0..4 (``MechanismError`` 'brakes')."""
    try:
        out = tuple(sorted(int(i) for i in brakes))
    except (TypeError, ValueError):
        raise MechanismError("brakes", f"expected joint indices 0-4, got {brakes!r}") from None
    if len(set(out)) != len(out) or not 2 <= len(out) <= 5 or any(not 0 <= i <= 4 for i in out):
        raise MechanismError("brakes", f"expected 2 to 5 distinct joints out of 0-4 ({', '.join(JOINTS)}), got {list(out)}")
    return out


def brake_kinematics(fb: FiveBar, theta, brakes) -> BrakeKinematics:
    """The mechanism description of the five-bar with brakes on ``brakes``: q = P, J = I, K = (g_i) (..., m, 2)."""
    brakes = parse_brakes(brakes)
    g = rate_gradients(fb, theta).gradients[..., list(brakes), :]
    return BrakeKinematics(np.broadcast_to(np.eye(2), g.shape[:-2] + (2, 2)), g)


def brake_rank(desc: BrakeKinematics, tol: float = SINGULAR_TOL) -> np.ndarray:
    """Rank (..., ) of a five-bar brake set's g's: 2 when the brakes can resist every force direction."""
    K = np.asarray(desc.brakes, dtype=float)
    Gm = np.swapaxes(K, -1, -2) @ K
    det = Gm[..., 0, 0] * Gm[..., 1, 1] - Gm[..., 0, 1] ** 2
    tr = Gm[..., 0, 0] + Gm[..., 1, 1]
    return np.where(det > tol * tr**2, 2, np.where(tr > 0, 1, 0))


def require_regular(fb: FiveBar, theta, brakes, argument: str = "q") -> BrakeKinematics:
    """``brake_kinematics`` or ``SingularConfigurationError`` naming the kind (type 1, type 2 for this brake set)."""
    sing = singularities(theta)
    if np.any(sing.type1):
        legs = sorted({k for k in range(2) if np.any(sing.type1[..., k])})
        raise SingularConfigurationError(argument, "type-1 singularity: the " + " and ".join(("left", "right")[k] for k in legs)
                                         + " leg is stretched or folded (the joint rates are unbounded)")
    desc = brake_kinematics(fb, theta, brakes)
    if np.any(brake_rank(desc) < 2):
        raise SingularConfigurationError(argument, "type-2 singularity for these brakes: their reference forces ±g_i are "
                                         "parallel, so some endpoint force cannot be resisted")
    return desc


def sdof_curvature(fb: FiveBar, theta, brakes) -> np.ndarray:
    """Curvature vectors x'' (..., m, 2), 1/m, of the SDOF lines (brake ℓ locked) at unit speed.

    Along the line θ_ℓ is constant: g_ℓ · x' = 0 and, differentiating, x'ᵀ H_ℓ x' + g_ℓ · x'' = 0
    (H_ℓ the Hessian of θ_ℓ(P)); x'' ⊥ x' so x'' = −(θ̈_ℓ / ‖g_ℓ‖²) g_ℓ, θ̈_ℓ from ``second_rates`` at
    v = t_ℓ. For ``guidance_verdict``'s ``curvature`` (only its sign across the wall counts): rows in the
    description's line order (``description.sdof_lines``; two brakes: line 0 locks the second brake).
    """
    from .description import _line_sets

    brakes = parse_brakes(brakes)
    locked = [brakes[i] for i in _line_sets(len(brakes), 2)[0][:, 0]]
    g = rate_gradients(fb, theta).gradients[..., locked, :]
    t = np.stack([-g[..., 1], g[..., 0]], axis=-1)
    t = t / np.sqrt((t**2).sum(-1, keepdims=True))
    th = np.asarray(theta, dtype=float)[..., None, :]
    acc = second_rates(fb, th, t)[..., np.arange(len(brakes)), locked]
    return -(acc / (g**2).sum(-1))[..., None] * g


def reach_grid(fb: FiveBar, grid: int):
    """(xs, ys, theta (N, N, 1, 5)) over an N × N grid covering the reach (NaN where unreachable), for workspace maps."""
    reach = max(fb.proximal_m) + max(fb.distal_m) + 0.5 * fb.base_m
    xs = np.linspace(-reach, reach, int(grid))
    ys = np.linspace(-reach, reach, int(grid))
    X, Y = np.meshgrid(xs, ys)
    pose = inverse_kinematics(fb, np.stack([X, Y], axis=-1))
    return xs, ys, pose.theta[:, :, None, :]


def working_modes(fb: FiveBar, pose: Pose) -> tuple[int, int]:
    """The leg modes (w_0, w_1) of a pose: the side of the line B_k → P its elbow E_k is on (+1 left)."""
    r = np.asarray(pose.endpoint, dtype=float) - _bases(fb)
    e = np.asarray(pose.elbows, dtype=float) - _bases(fb)
    return tuple(1 if r[k, 0] * e[k, 1] - r[k, 1] * e[k, 0] >= 0 else -1 for k in range(2))


def least_torques(desc: BrakeKinematics, force) -> np.ndarray:
    """The least-norm brake torques (..., m), N·m, displaying the endpoint force ``force`` (..., 2) N:
    τ = K (KᵀK)⁻¹ Jᵀ F, the solution of Kᵀ τ = Jᵀ F (Eq. 5 by virtual work) nearest to zero."""
    J, K = np.asarray(desc.endpoint, dtype=float), np.asarray(desc.brakes, dtype=float)
    w = np.einsum("...af,...a->...f", J, np.asarray(force, dtype=float))
    return np.einsum("...mf,...f->...m", K, np.linalg.solve(np.swapaxes(K, -1, -2) @ K, w[..., None])[..., 0])


class FiveBarGuidance:
    """``guidance.GuidanceStep`` of the five-bar (q = P): the brakes' description from the pose, τ = ``least_torques``,
    and the quasi-static Coulomb step of ``coulomb.coulomb_step`` with A = D = b Σ_j g_j g_jᵀ (viscous damping b on
    all five joints), b = F_H and the capacities as bounds (its impulses are the torques: no time in a quasi-static
    step). Braked rates all inside the stick band δ: the endpoint is at rest (every brake stuck). The edge of the
    workspace: a type-1 singularity."""

    def __init__(self, fb: FiveBar, P, brakes, human_force, damping: float):
        self.fb, self.P, self.brakes = fb, P, brakes
        self.F_H, self.damping = human_force, damping
        self.pose()

    def pose(self):
        self.theta = inverse_kinematics(self.fb, self.P).theta
        self.g = rate_gradients(self.fb, self.theta).gradients
        if not np.isfinite(self.g).all():
            return None
        self.desc = BrakeKinematics(np.eye(2), self.g[self.brakes])
        return self.P

    def brake_torques(self, force):
        return least_torques(self.desc, force)

    def human_torques(self):
        return least_torques(self.desc, self.F_H)

    def move(self, tau_h, capacity, delta):
        from .coulomb import coulomb_step

        step = coulomb_step(self.damping * self.g.T @ self.g, self.F_H, self.desc.brakes, capacity)
        new, self.v = self.desc.brakes @ step.u, step.u
        if np.all(np.abs(new) < delta) or not step.u.any():
            self.v, new = np.zeros(2), np.zeros(len(self.brakes))
            return new, step.impulse, np.ones(len(self.brakes), dtype=bool)
        return new, step.impulse, np.abs(new) < delta

    def advance(self, rates, dt):
        self.P = self.P + self.v * dt

    def coordinates(self):
        return self.theta[self.brakes]


def simulate_guidance(fb: FiveBar, q_base, brakes, wall_point, wall_normal, human_force, *, stiffness: float = 1000.0,
                      damping: float = 1.0, dt: float = 1e-3, steps: int = 600, delta: float = 1e-3,
                      until_rest: bool = False):
    """Quasi-static wall following of the five-bar (Section 5, Fig. 7): ``guidance.guidance_loop`` with
    ``FiveBarGuidance``, from the base angles ``q_base`` (rad).

    Per step: penetration d = max(0, (p_w − P) · n_s), F_Cd = k d n_s (Eq. 1 generalised), brake torques
    τ_Cd = ``least_torques`` of F_Cd, capacities from the passive constraint with the previous rates
    (Eqs. 3-4, τ_H the least-norm torques of F_H), the step of ``FiveBarGuidance`` — for a serial arm with
    brakes on its joints this is the decoupled β̇ = (τ_H − sgn(τ_H) c)/b of ``guidance.SerialGuidance``.
    Returns ``guidance.GuidanceRun`` (``beta``, ``velocity``, the torques: the braked joints'). Stops early at a
    type-1 singularity (the edge of the workspace).
    """
    from .guidance import guidance_loop

    brakes = list(parse_brakes(brakes))
    pose = forward_kinematics(fb, q_base)
    fb = fb._replace(working=working_modes(fb, pose))
    n_s = np.asarray(wall_normal, dtype=float)
    n_s = n_s / np.hypot(*n_s)
    mech = FiveBarGuidance(fb, np.asarray(pose.endpoint, dtype=float).copy(), brakes,
                           np.asarray(human_force, dtype=float), damping)
    return guidance_loop(mech, np.asarray(wall_point, dtype=float), n_s, stiffness, dt, steps, delta, until_rest)


class SensedPose(NamedTuple):
    """The five-bar from its braked joints' sensors: endpoint (2,) m, velocity (2,) m/s, desc its description,
    theta (5,) rad the joint angles of the pose."""

    endpoint: np.ndarray
    velocity: np.ndarray
    desc: BrakeKinematics
    theta: np.ndarray


class SensedFiveBar:
    """The pose of a five-bar whose braked joints ``brakes`` (both base joints first) carry the encoders:
    P by forward kinematics from the base angles, K = (g_i) of the braked joints, and v the least-squares
    solution of K v = θ̇ (the m measured rates, 2 unknowns: (F1) read backwards). One sample per planner tick:
    the pose and rates in plain floats (``kernels.fivebar.forward``, ``gradients``)."""

    def __init__(self, fb: FiveBar, brakes):
        self.fb, self.brakes = fb, list(parse_brakes(brakes))
        if self.brakes[:2] != [0, 1]:
            raise MechanismError("brakes", f"the pose needs both base joints' encoders: brakes 0 and 1, got {self.brakes}")

    def sense(self, q_rad, qdot_rad_s) -> SensedPose | None:
        """The pose of one sample (angles and rates of the braked joints, rad and rad/s); None where it is not
        regular (out of reach, a type-1 singularity, or the brakes' reference forces parallel: type 2)."""
        from .kernels import fivebar as kernel

        fb = self.fb
        pose = kernel.forward(fb.base_m, fb.proximal_m, fb.distal_m, fb.assembly, float(q_rad[0]), float(q_rad[1]))
        if pose is None:
            return None
        P, legs = pose
        if not all(abs(s) > SINGULAR_TOL for s in kernel.leg_sines(legs)):
            return None  # type 1
        g = kernel.gradients(fb.proximal_m, fb.distal_m, legs)[2]
        K = [g[i] for i in self.brakes]
        s11 = sum(gx * gx for gx, _ in K)
        s12 = sum(gx * gy for gx, gy in K)
        s22 = sum(gy * gy for _, gy in K)
        det, tr = s11 * s22 - s12 * s12, s11 + s22
        if not det > SINGULAR_TOL * tr * tr:
            return None  # type 2 for these brakes (``brake_rank`` < 2)
        # v = (KᵀK)⁻¹ Kᵀ θ̇, the least-squares solution of K v = θ̇
        wx = sum(gx * float(r) for (gx, _), r in zip(K, qdot_rad_s))
        wy = sum(gy * float(r) for (_, gy), r in zip(K, qdot_rad_s))
        v = np.array([(s22 * wx - s12 * wy) / det, (s11 * wy - s12 * wx) / det])
        desc = BrakeKinematics(np.eye(2), np.array(K))
        return SensedPose(np.array(P), v, desc, np.array(kernel.joint_angles(legs)))


def lock_verdict(fb: FiveBar, brakes, sensed: "SensedPose", normal, tau_h):
    """The Fig. 9 verdict of a sensed five-bar state (``guidance.guidance_verdict`` of its description, the
    wall's ``normal`` and F_H = Kᵀ τ_H, the SDOF lines' bend from ``sdof_curvature``) in plain floats, one
    state per planner tick: the lines' q̇_ℓ (``kernels.fivebar.sdof_velocities``) are the columns of
    ``kernels.sdof.verdict``'s J (q = P: J q̇_ℓ = q̇_ℓ) and q̇_ℓ · F_H its torques (the sign of the line's
    power). Agrees with the general path within ``kernels.BOUND`` (``tests/test_kernels.py``)."""
    from .description import TOL
    from .guidance import GuidanceVerdict
    from .kernels import fivebar as kernel
    from .kernels import sdof

    K = sensed.desc.brakes.tolist()
    th = sensed.theta.tolist()
    legs = (th[0], th[1], th[0] + th[2], th[1] + th[3])
    fx = sum(gx * float(t) for (gx, _), t in zip(K, tau_h))
    fy = sum(gy * float(t) for (_, gy), t in zip(K, tau_h))
    lines = kernel.sdof_velocities(K, TOL)
    J = [[q[0] for q in lines], [q[1] for q in lines]]
    power = [qx * fx + qy * fy for qx, qy in lines]
    bend = kernel.sdof_curvature(fb.proximal_m, fb.distal_m, legs, list(brakes))
    tangents, normals, signs, signed, outward, possible, b = sdof.verdict(J, normal, power, bend)
    return GuidanceVerdict(np.array(tangents), np.array(normals), np.array(signs), np.array(signed),
                           np.array(outward), np.bool_(possible), np.array(b))


class FiveBarPlan(NamedTuple):
    """One planner tick of a five-bar (Eqs. 3-5, 8 through its description).

    torque: (m,) brake torques, N·m, never of the sign of a moving joint's rate (s_i τ_i ≤ 0);
    capacity: (m,) |torque|, the friction to command, N·m; force: (2,) the displayed endpoint force
    Σ τ_i g_i, N (F_Cd when displayable, else ``approximate_force``'s); displayable: F_Cd was;
    pattern: (m,) the rates' sign pattern.
    """

    torque: np.ndarray
    capacity: np.ndarray
    force: np.ndarray
    displayable: bool
    pattern: np.ndarray


def plan_brake_torques(desc: BrakeKinematics, rates, force, delta: float = 0.0,
                       strategy: str = "nearest_reference") -> FiveBarPlan:
    """Brake torques displaying the desired endpoint force ``force`` (2,) N with the braked joints turning
    at ``rates`` (m,) rad/s (``|rate| < delta`` counts as at rest).

    The force shown is F_Cd if it lies in the passive FME of the rates' pattern, else its approximation
    (``passive.approximate_force``, ``strategy``); by virtual work it needs Σ τ_i g_i = F with s_i τ_i ≤ 0
    for the moving joints. With more brakes than two the split is not unique: the least-norm split
    under those signs, min ‖τ‖ s.t. G τ = F, s_i τ_i ≤ 0, whose KKT form is τ_i = g_i · λ on the joints
    it uses; the planner enumerates which moving joints carry torque (at most 2^m sets), solves the
    2 × 2 system (Σ_used g_i g_iᵀ) λ = F of each and keeps the least-norm sign-feasible one — exact and
    deterministic (``kernels.fivebar.least_norm_split``, plain floats: one state per tick). F_Cd itself
    having such a split is the FME's definition, so it is displayable without ``approximate_force``'s cone
    (which runs only when it has none). Assumes a regular description (``require_regular``).
    """
    from .kernels.fivebar import least_norm_split
    from .passive import approximate_force, velocity_pattern

    K = np.asarray(desc.brakes, dtype=float)
    m = K.shape[0]
    pattern = velocity_pattern(rates, delta)
    rows, s = K.tolist(), pattern.tolist()
    F = np.asarray(force, dtype=float)
    # F_Cd has a sign-feasible split exactly when it is in the passive FME: then no approximation is needed
    split = least_norm_split(rows, s, float(F[0]), float(F[1])) if np.any(F != 0.0) else [0.0] * m
    displayable = split is not None
    if not displayable:
        a = approximate_force(desc, pattern, F, strategy)
        F, displayable = np.asarray(a.force, dtype=float), bool(a.displayable)
        split = least_norm_split(rows, s, float(F[0]), float(F[1])) if np.any(F != 0.0) else None
    best = np.zeros(m) if split is None else np.array(split)
    return FiveBarPlan(best, np.abs(best), best @ K, displayable, pattern)
