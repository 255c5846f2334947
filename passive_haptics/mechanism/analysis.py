"""Whole analyses of one mechanism, as the ``phd`` commands report them (pure numpy, no I/O).

Each function assembles the library's pieces into one frozen result, in SI
units (angles rad, lengths m, forces N, torques N·m, time s), units in the
field names. Formatting (degrees, text, JSON, figures) is the caller's.

- ``analyse_fme``: the FME (Eq. 6), reference forces, the passive FME of a
  velocity sign pattern (Eqs. 3-4), the display of a desired force (Eq. 8)
  and its approximations (Figs. 4-5).
- ``cvt_sweep``: reference forces of the tendon-coupled arm of Eq. 10 per ratio k (Fig. 11).
- ``analyse_guidance``: the quasi-static wall following of Section 5 and the
  Fig. 9 verdict on the SDOF lines (Eq. 9, Figs. 7-9).
- ``workspace_map``: a design index over the reachable workspace (Section 6).

Inputs are validated by the library entry points they reach (``MechanismError``
naming the argument); a singular configuration raises
``SingularConfigurationError`` (argument ``theta``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Iterable

import numpy as np

from .description import BrakeKinematics, metric_jacobian
from .errors import MechanismError, SingularConfigurationError
from .fme import FME, fme, isotropy, manipulability
from .guidance import GuidanceRun, GuidanceVerdict, guidance_verdict, simulate_guidance
from .kinematics import (brake_coordinates, cvt_transmission, forward_kinematics, jacobian, require_regular,
                         sdof_acceleration)
from .passive import (STRATEGIES, ReferenceForces, approximate_force, passive_cone, reference_forces,
                      reference_labels, velocity_pattern)
from . import workspace as _workspace


# -- phd fme ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class ReferenceForce:
    """One reference force (Section 4): one brake released, the others applied, ‖τ‖ = 1 N·m."""

    label: str                  # A-D for two brakes, R1+ ... for more
    released_brake: int         # 1-based index of the released brake
    torque_N_m: np.ndarray      # (n,) unit-norm brake torque, the released one 0
    force_N: np.ndarray         # (2,) τ = Jᵀ F (Eq. 5)
    direction_rad: float        # atan2(F_y, F_x)


@dataclass(frozen=True)
class PassiveFME:
    """The passive FME of a velocity sign pattern (Eqs. 3-4): a cone of the FME bounded by reference forces."""

    pattern: np.ndarray                 # (n,) sign of each brake-coordinate velocity (0: inside the stick band)
    edges_N: np.ndarray                 # (k, 2) the reference forces bounding the cone
    labels: tuple[str, ...]             # their labels
    full: bool                          # no brake moving: the whole FME
    endpoint_velocity_m_s: np.ndarray   # (2,) v = J β̇
    opening_rad: float                  # angle between the two bounding forces (2π when full)


@dataclass(frozen=True)
class ForceApproximation:
    """A displayable stand-in for a desired force by one strategy (``passive.approximate_force``)."""

    force_N: np.ndarray          # (2,) the approximation (F_Cd itself when displayable)
    along: str | None            # label of the reference force it lies along (None when displayable)
    angle_error_rad: float       # angle between F_Cd and the approximation
    magnitude_error_N: float     # ‖approximation‖ − ‖F_Cd‖
    error_norm_N: float          # ‖approximation − F_Cd‖
    torque_error_norm_N_m: float  # ‖Jᵀ (approximation − F_Cd)‖


@dataclass(frozen=True)
class DesiredForce:
    """The display of a desired endpoint force F_Cd (Eq. 8) and its approximations."""

    force_N: np.ndarray                      # (2,) F_Cd
    displayable: bool                        # inside the passive FME
    dot_v_W: float                           # F_Cd · v; Eq. 8 needs ≤ 0 (0 when F ⊥ v up to rounding)
    nearest_reference: str | None            # the bounding reference force nearest in angle
    angle_to_nearest_rad: float | None       # the angle to it
    strategy: str                            # the strategy of ``approximation``
    approximation: ForceApproximation        # by ``strategy``
    strategies: dict                         # strategy name -> ForceApproximation, for every strategy
    desired_torque_N_m: np.ndarray           # (n,) τ_Cd = Jᵀ F_Cd (Eq. 5)


@dataclass(frozen=True)
class FmeAnalysis:
    """Everything ``phd fme`` reports at one configuration (Figs. 4-5)."""

    theta_rad: np.ndarray                      # (n,) joint angles
    beta_rad: np.ndarray                       # (n,) brake coordinates
    endpoint_m: np.ndarray                     # (2,)
    jacobian_m_rad: np.ndarray                 # (2, n) w.r.t. the brake coordinates
    fme: FME                                   # semi-axes (N per N·m) and directions (Eq. 6)
    isotropy: float                            # σ_min/σ_max
    manipulability: float                      # √det J Jᵀ
    reference_forces: tuple[ReferenceForce, ...]
    pattern: np.ndarray                        # (n,) velocity sign pattern (zeros without a velocity)
    passive_fme: PassiveFME | None             # when a velocity is given
    desired: DesiredForce | None               # when a desired force is given


def _cone_opening_rad(edges: np.ndarray, full: bool) -> float:
    if full:
        return 2 * math.pi
    if len(edges) < 2:
        return 0.0
    a, b = edges[0], edges[1]
    return math.acos(max(-1.0, min(1.0, float(a @ b) / float(np.linalg.norm(a) * np.linalg.norm(b)))))


def reference_force_table(refs: ReferenceForces) -> tuple[ReferenceForce, ...]:
    """The rows of ``passive.reference_forces`` (Section 4), one per reference force."""
    return tuple(ReferenceForce(label, int(refs.released[k]) + 1, refs.torques[k], refs.forces[k],
                                math.atan2(refs.forces[k][1], refs.forces[k][0]))
                 for k, label in enumerate(refs.labels))


def _approximation(J, pattern, F, strategy, cone) -> ForceApproximation:
    a = approximate_force(J, pattern, F, strategy, cone=cone)
    Jm = metric_jacobian(J)  # J itself for a serial arm: ‖Jᵀ ΔF‖; a description: the least brake torque of ΔF
    return ForceApproximation(a.force, cone.labels[a.edge] if a.edge >= 0 else None, float(a.angle_error),
                              float(a.magnitude_error), float(np.linalg.norm(a.force - F)),
                              float(np.linalg.norm(Jm.T @ (a.force - F))))


def analyse_fme(links_m, theta_rad, transmission=None, qdot_rad_s=None, desired_force_N=None,
                stick_band_rad_s: float = 0.0, strategy: str = "nearest_reference") -> FmeAnalysis:
    """The FME (Eq. 6), the reference forces and, with ``qdot_rad_s``, the passive FME of its sign
    pattern (Eqs. 3-4, ``|β̇| < stick_band_rad_s`` counts as at rest); with ``desired_force_N``, whether
    F_Cd is displayable (Eq. 8, τ = Jᵀ F of Eq. 5) and its approximation by every strategy.

    J is taken w.r.t. the brake coordinates β (θ = T β, Eq. 10 for the CVT). Raises
    ``SingularConfigurationError`` (argument ``theta``) where J Jᵀ is singular.
    """
    J = jacobian(links_m, theta_rad, transmission)
    require_regular(J, "theta")
    links = np.asarray(links_m, dtype=float)
    theta = np.asarray(theta_rad, dtype=float)
    qd = np.zeros(links.size) if qdot_rad_s is None else np.asarray(qdot_rad_s, dtype=float)
    return _analyse(J, qd, qd, qdot_rad_s is not None, desired_force_N, stick_band_rad_s, strategy,
                    theta, brake_coordinates(theta, transmission), forward_kinematics(links, theta))


def analyse_fme_fivebar(fb, q_base_rad, brakes, qdot_base_rad_s=None, desired_force_N=None,
                        stick_band_rad_s: float = 0.0, strategy: str = "nearest_reference") -> FmeAnalysis:
    """``analyse_fme`` of a five-bar (``fivebar``) at base angles ``q_base_rad`` (2,) with brakes on the
    joints ``brakes``: its description (q = P, J = I, K = (g_i)) through the same analysis.

    ``qdot_base_rad_s``: the base joints' rates (2,), the endpoint velocity v solving g_0 · v, g_1 · v = them.
    ``theta_rad`` holds all five joint angles, ``beta_rad`` the braked ones', ``jacobian_m_rad`` K (m, 2) in rad/m.
    Raises ``SingularConfigurationError`` (argument ``q``) at a type-1 singularity, or a type-2 one for these brakes.
    """
    from . import fivebar

    brakes = fivebar.parse_brakes(brakes)
    pose = fivebar.forward_kinematics(fb, q_base_rad)
    if not np.all(pose.reachable):
        raise SingularConfigurationError("q", "the distal links cannot meet: these base angles are out of reach")
    desc = fivebar.require_regular(fb, pose.theta, brakes)
    g = fivebar.rate_gradients(fb, pose.theta).gradients
    v = np.zeros(2) if qdot_base_rad_s is None else np.linalg.solve(g[:2], np.asarray(qdot_base_rad_s, dtype=float))
    return _analyse(desc, v, desc.brakes @ v, qdot_base_rad_s is not None, desired_force_N, stick_band_rad_s,
                    strategy, pose.theta, pose.theta[list(brakes)], pose.endpoint)


def _analyse(J, qd, brake_rates, moving: bool, desired_force_N, stick_band_rad_s, strategy, theta, beta,
             endpoint) -> FmeAnalysis:
    # J: a serial arm's Jacobian or a ``BrakeKinematics``; qd the generalised velocity, brake_rates = K q̇.
    refs = reference_forces(J)
    pattern = velocity_pattern(brake_rates, stick_band_rad_s)
    cone = passive_cone(J, pattern, refs)
    Je, Jm = (J.endpoint, metric_jacobian(J)) if isinstance(J, BrakeKinematics) else (J, J)
    v = Je @ qd
    passive = None
    if moving:
        edges = cone.edges[cone.mask]
        passive = PassiveFME(pattern, edges, tuple(l for l, k in zip(cone.labels, cone.mask) if k),
                             bool(cone.full), v, _cone_opening_rad(edges, bool(cone.full)))
    desired = None
    if desired_force_N is not None:
        F = np.asarray(desired_force_N, dtype=float)
        strategies = {name: _approximation(J, pattern, F, name, cone) for name in STRATEGIES}
        a = approximate_force(J, pattern, F, strategy, cone=cone)
        dot_v = float(F @ v)
        # F ⊥ v computes as ±1e-18, not 0: rounding noise would read as a sign for Eq. 8.
        dot_v = 0.0 if abs(dot_v) <= 1e-12 * float(np.linalg.norm(F) * np.linalg.norm(v)) else dot_v
        desired = DesiredForce(
            F, bool(a.displayable), dot_v, cone.labels[a.nearest] if a.nearest >= 0 else None,
            float(a.angle_to_nearest) if a.nearest >= 0 else None, strategy,
            _approximation(J, pattern, F, strategy, cone), strategies, _least_torque(J, F))
    shown_J = J.brakes if isinstance(J, BrakeKinematics) else J
    return FmeAnalysis(theta, beta, endpoint, shown_J, fme(J), float(isotropy(J)), float(manipulability(J)),
                       reference_force_table(refs), pattern, passive, desired)


def _least_torque(J, F):
    """τ_Cd of F_Cd (Eq. 5): Jᵀ F for a serial arm; the least-norm τ with Kᵀ τ = Jᵀ F for a description."""
    if not isinstance(J, BrakeKinematics):
        return J.T @ F
    K = J.brakes
    return K @ np.linalg.solve(K.T @ K, J.endpoint.T @ F)


@dataclass(frozen=True)
class CvtSweepRow:
    """The reference forces of the Eq. 10 arm for one ratio k."""

    ratio: float
    jacobian_m_rad: np.ndarray                  # (2, 2) w.r.t. the brake coordinates θ1, θ3
    reference_forces: tuple[ReferenceForce, ...]


def cvt_reference_forces(links_m, theta_rad, ratio: float) -> CvtSweepRow:
    """Reference forces of the tendon-coupled 2-link (Eq. 10, θ2 = kθ3 − kθ1) for the ratio k (Fig. 11).

    Raises ``SingularConfigurationError`` (argument ``theta``) where J Jᵀ is singular for this ratio.
    """
    J = jacobian(links_m, theta_rad, cvt_transmission(ratio))
    require_regular(J, "theta")
    return CvtSweepRow(ratio, J, reference_force_table(reference_forces(J)))


def cvt_sweep(links_m, theta_rad, ratios: Iterable[float]) -> tuple[CvtSweepRow, ...]:
    """``cvt_reference_forces`` for each ratio k, in order (Fig. 11: A and C turn with k, B and D do not)."""
    return tuple(cvt_reference_forces(links_m, theta_rad, k) for k in ratios)


# -- phd guide --------------------------------------------------------------------------------
@dataclass(frozen=True)
class GuidanceAnalysis:
    """A quasi-static wall-following run (Section 5, Fig. 7) and the Fig. 9 verdict at its start."""

    links_m: np.ndarray                      # (n,)
    transmission: np.ndarray | None          # θ = T β (None: the identity)
    dt_s: float                              # simulation step
    theta_rad: np.ndarray                    # (n,) initial joint angles
    jacobian_m_rad: np.ndarray               # (2, n) at the start
    wall_point_m: np.ndarray                 # (2,)
    wall_normal: np.ndarray                  # (2,) unit outward normal n_s
    wall_normal_label: str | None            # the reference force it was taken from, if any
    human_force_N: np.ndarray | None         # constant endpoint push, when given as a force
    human_torque_N_m: np.ndarray | None      # constant brake-coordinate push, when given as torques
    initial_human_torque_N_m: np.ndarray     # (n,) τ_H at the start (Jᵀ F_H for a force)
    presses_into_wall: bool                  # n_s · F_H < 0, F_H the least-squares force of τ_H
    run: GuidanceRun                         # per-step endpoint, penetration, modes, velocities, torques
    verdict: GuidanceVerdict                 # SDOF tangents, signs, Fig. 9 (Eq. 9)


def analyse_guidance(links_m, theta_rad, transmission=None, *, wall_normal, wall_point_m=None,
                     human_force_N=None, human_torque_N_m=None, stiffness_N_m: float, damping_N_m_s_rad: float,
                     dt_s: float, steps: int, stick_band_rad_s: float, until_rest: bool) -> GuidanceAnalysis:
    """Simulate a human pushing the endpoint along a virtual wall rendered by brakes (Section 5):
    inertia neglected, brakes under the passive constraint (Eqs. 3-4), ``guidance.simulate_guidance``.
    Then the Fig. 9 verdict on the signed SDOF tangents (Eq. 9) at the start.

    ``wall_normal``: a reference-force label (its direction, Fig. 7: A, C) or a non-zero vector, made
    unit; ``wall_point_m`` defaults to the initial endpoint. Exactly one of ``human_force_N``,
    ``human_torque_N_m``. Raises ``SingularConfigurationError`` (argument ``theta``) where J Jᵀ is singular.
    """
    links = np.asarray(links_m, dtype=float)
    theta = np.asarray(theta_rad, dtype=float)
    J = jacobian(links, theta, transmission)
    require_regular(J, "theta")
    label = None
    if isinstance(wall_normal, str):
        label = wall_normal
        normal = reference_forces(J).forces[reference_labels(links.size).index(label)]
    else:
        normal = np.asarray(wall_normal, dtype=float)
    if not float(np.abs(normal).max()) > 0:
        raise MechanismError("wall_normal", "must be a non-zero vector")
    normal = normal / float(np.abs(normal).max())  # scaled first: hypot of huge components would overflow
    normal = normal / np.hypot(*normal)
    point = forward_kinematics(links, theta) if wall_point_m is None else np.asarray(wall_point_m, dtype=float)
    human = {}
    if human_force_N is not None:
        human["human_force"] = np.asarray(human_force_N, dtype=float)
        tau_h0 = J.T @ human["human_force"]
    else:
        human["human_torque"] = np.asarray(human_torque_N_m, dtype=float)
        tau_h0 = human["human_torque"]
    run = simulate_guidance(links, brake_coordinates(theta, transmission), point, normal, stiffness=stiffness_N_m,
                            damping=damping_N_m_s_rad, dt=dt_s, steps=steps, delta=stick_band_rad_s,
                            transmission=transmission, until_rest=until_rest, **human)
    verdict = guidance_verdict(J, normal, tau_h0, sdof_acceleration(links, theta, transmission))
    f_h0 = np.linalg.lstsq(J.T, tau_h0, rcond=None)[0]
    return GuidanceAnalysis(links, transmission, dt_s, theta, J, point, normal, label, human.get("human_force"), human.get("human_torque"),
                            tau_h0, bool(f_h0 @ normal < 0), run, verdict)


# -- phd workspace ----------------------------------------------------------------------------
@dataclass(frozen=True)
class WorkspaceMap:
    """A design index over an N × N grid of endpoint positions (Section 6)."""

    index: str                # one of ``workspace.INDEXES``
    x_m: np.ndarray           # (N,) grid columns
    y_m: np.ndarray           # (N,) grid rows
    values: np.ndarray        # (N, N) values[iy, ix]; NaN where unreachable or singular. worst_angle in rad,
    #                           manipulability in m²/rad², the fractions and isotropy dimensionless


def workspace_map(links_m, index: str, grid: int, transmission=None, elbow: int = +1, postures: int = 12,
                  n_velocity: int = 24, n_force: int = 180,
                  progress: Callable[[list], Iterable] | None = None) -> WorkspaceMap:
    """``index`` at every reachable point of the grid (``workspace.workspace_grid``), the best of
    ``postures`` postures for 3+ links (highest or lowest per ``workspace.HIGHER_IS_BETTER``).

    ``progress`` wraps the list of chunks of configurations evaluated (a progress bar).
    """
    g = _workspace.workspace_grid(links_m, grid, postures, elbow)
    n = np.asarray(links_m).size
    theta = g.theta.reshape(-1, n)
    ok = np.all(np.isfinite(theta), axis=-1)
    values = np.full(theta.shape[0], np.nan)
    func = _workspace.INDEX_FUNCTIONS[index]
    todo = np.flatnonzero(ok)
    chunks = np.array_split(todo, max(1, len(todo) // 512))
    for chunk in (progress(chunks) if progress else chunks):
        if chunk.size:
            values[chunk] = func(jacobian(links_m, theta[chunk], transmission), n_velocity, n_force)
    values = values.reshape(g.theta.shape[:-1])
    if np.all(np.isnan(values), axis=-1).all():
        return WorkspaceMap(index, g.x, g.y, np.full((grid, grid), np.nan))
    pick = np.nanmax if _workspace.HIGHER_IS_BETTER[index] else np.nanmin
    with np.errstate(all="ignore"):
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            best = pick(values, axis=-1)
    return WorkspaceMap(index, g.x, g.y, best)


def workspace_map_fivebar(fb, brakes, index: str, grid: int, n_velocity: int = 24, n_force: int = 180,
                          chunk: int = 64) -> WorkspaceMap:
    """``index`` of a five-bar with brakes on ``brakes`` at every point of an N × N grid over its reach
    (``fivebar.inverse_kinematics`` in ``fb.working`` modes); NaN where unreachable, at a type-1
    singularity, or where the brakes' g's are parallel (type 2 for this brake set)."""
    from . import fivebar

    brakes = fivebar.parse_brakes(brakes)
    xs, ys, theta = fivebar.reach_grid(fb, grid)
    theta = theta.reshape(-1, 5)
    ok = np.isfinite(theta).all(-1)
    ok[ok] = ~fivebar.singularities(theta[ok]).type1.any(-1)
    desc = fivebar.brake_kinematics(fb, np.where(ok[:, None], theta, 0.0), brakes)
    ok &= fivebar.brake_rank(desc) == 2
    values = np.full(theta.shape[0], np.nan)
    func = _workspace.INDEX_FUNCTIONS[index]
    todo = np.flatnonzero(ok)
    for part in np.array_split(todo, max(1, len(todo) // chunk)):
        if part.size:
            values[part] = func(BrakeKinematics(desc.endpoint[part], desc.brakes[part]), n_velocity, n_force)
    return WorkspaceMap(index, xs, ys, values.reshape(grid, grid))
