"""Passive force planner: one function per control tick (Sections 2, 4).

Per tick: is the desired endpoint force displayable with the current joint
velocities (Eq. 8, cone membership)? If not, replace it by its best
displayable approximation; turn it into desired brake torques τ_Cd = Jᵀ F
(Eq. 5); apply the passive constraint with the stick/slip band (Eqs. 3-4).
The result never has the sign of a joint velocity outside the stick band.

``plan_brake_torques`` handles one state and takes a plain-float fast path
for two brakes (a 1 kHz loop spends microseconds here, not tens of them);
``plan_brake_torques_batch`` is the vectorised form over leading axes, used
for replaying logs and for checking the fast path.

Neither checks its input (no per-tick validation on the 1 kHz path): pass a
Jacobian from ``kinematics.jacobian`` or ``endpoint_and_jacobian`` of a
mechanism validated once with ``validate_links`` / ``validate_transmission``,
and finite velocities, torques and forces.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .kernels import two_brakes
from .modes import BrakeMode
from .passive import (CONE_TOL, STRATEGIES, approximate_force, passive_constraint, passive_cone, reference_labels,
                      velocity_pattern)


#: Desired forces smaller than this are zero (N): far below any brake's resolution, and a force near the
#: smallest floats (a subnormal) has too few bits for a direction, so the cone test would be noise.
FORCE_FLOOR_N = 1e-9


class BrakePlan(NamedTuple):
    """One planner tick. Tuples of Python floats/ints for ``plan_brake_torques``
    (ready for msgpack), arrays over the leading axes for ``plan_brake_torques_batch``.

    torque: brake torques τ_C, N·m per brake (Eqs. 3-4).
    capacity: friction capacity to command, N·m ≥ 0 (|τ_Cd| where the brake engages).
    modes: per brake FREE / SLIP / STICK / RELEASED (``passive`` constants).
    displayable: F_Cd lies in the passive cone of the current velocity (Eq. 8).
    force: the force rendered, N: F_Cd if displayable, else its approximation.
    angle_error: angle between F_Cd and ``force``'s direction, rad.
    desired_torque: τ_Cd = Jᵀ ``force``, N·m (Eq. 5).
    reference_forces: (2n, 2) the reference forces, N, labels ``reference_labels(n)``.
    cone_mask: (2n,) which reference forces bound the current passive cone.
    edge: index of the reference force the approximation follows (−1: none, F_Cd displayed as is).
    """

    torque: tuple
    capacity: tuple
    modes: tuple
    displayable: bool
    force: tuple
    angle_error: float
    desired_torque: tuple
    reference_forces: tuple
    cone_mask: tuple
    edge: int

    @property
    def labels(self) -> tuple[str, ...]:
        return reference_labels(len(self.cone_mask) // 2 if isinstance(self.cone_mask, tuple)
                                else np.shape(self.cone_mask)[-1] // 2)


def plan_brake_torques_batch(jacobian, qdot, tau_h, f_desired, delta: float = 0.0,
                             strategy: str = "nearest_reference") -> BrakePlan:
    """Vectorised planner tick over (...): J (..., 2, n) m/rad, θ̇ (..., n) rad/s,
    τ_H (..., n) N·m, F_Cd (..., 2) N, stick band δ rad/s. Eqs. 3-5, 8."""
    J = np.asarray(jacobian, dtype=float)
    qdot = np.asarray(qdot, dtype=float)
    f_desired = np.asarray(f_desired, dtype=float)
    tiny = np.hypot(f_desired[..., 0], f_desired[..., 1]) < FORCE_FLOOR_N
    f_desired = np.where(tiny[..., None], 0.0, f_desired)
    pattern = velocity_pattern(qdot, delta)
    cone = passive_cone(J, pattern)
    approx = approximate_force(J, pattern, f_desired, strategy, cone=cone)
    F = approx.force
    tau_cd = F[..., 0, None] * J[..., 0, :] + F[..., 1, None] * J[..., 1, :]
    # A force along a reference force leaves its released brake at exactly 0, not at rounding noise.
    noise = CONE_TOL * np.sqrt((J**2).sum((-2, -1))) * np.hypot(F[..., 0], F[..., 1])
    tau_cd = np.where(np.abs(tau_cd) <= noise[..., None], 0.0, tau_cd)
    pc = passive_constraint(qdot, tau_cd, tau_h, delta)
    return BrakePlan(pc.torque, pc.capacity, pc.mode, approx.displayable, F, approx.angle_error,
                     tau_cd, cone.edges, cone.mask, approx.edge)


def plan_brake_torques(jacobian, qdot, tau_h, f_desired, delta: float = 0.0,
                       strategy: str = "nearest_reference") -> BrakePlan:
    """One planner tick for one state (see ``plan_brake_torques_batch``); Eqs. 3-5, 8.

    jacobian: (2, n) w.r.t. the brake coordinates, m/rad; qdot: (n,) rad/s;
    tau_h: (n,) human torques N·m; f_desired: (2,) N; delta: stick band rad/s;
    strategy: ``"nearest_reference"`` or ``"projection"`` (see ``approximate_force``).
    Returns a ``BrakePlan`` of tuples. At a singular configuration with the
    force not displayable, the brakes are released (a released brake cannot hurt).

    Example: Section 4's worked example, region 2 (θ̇ = (−1, 1) rad/s) at the
    paper's θ = (45°, 90°), l1 = l2 = 1 m. A force between A and B is displayed
    as asked, both brakes slipping against their joints (Eq. 8 holds); the −x
    force is not displayable and is replaced by its projection on B, which
    brake 1 alone renders (B has τ = (+1, 0)):

    >>> import numpy as np
    >>> from passive_haptics.mechanism import MODE_NAMES, jacobian, plan_brake_torques
    >>> J = jacobian([1.0, 1.0], np.radians([45, 90]))
    >>> p = plan_brake_torques(J, [-1.0, 1.0], [0.0, 0.0], [-0.3, 1.0])
    >>> p.displayable, [round(t, 3) for t in p.torque], [MODE_NAMES[m] for m in p.modes]
    (True, [0.424, -0.495], ['slip', 'slip'])
    >>> p = plan_brake_torques(J, [-1.0, 1.0], [0.0, 0.0], [-1.0, 0.0])
    >>> p.displayable, p.labels[p.edge], [round(f, 3) for f in p.force]
    (False, 'B', [-0.5, 0.5])
    >>> [round(t, 3) for t in p.torque], [MODE_NAMES[m] for m in p.modes]
    ([0.707, 0.0], ['slip', 'free'])
    """
    if strategy not in STRATEGIES:
        raise ValueError(f"strategy: expected one of {STRATEGIES}, got {strategy!r}")
    rows = jacobian.tolist() if isinstance(jacobian, np.ndarray) else jacobian
    if len(rows) == 2 and len(rows[0]) == 2:
        plan = _plan_two_brakes(rows, qdot, tau_h, f_desired, float(delta), strategy)
        if plan is not None:
            return plan
    p = plan_brake_torques_batch(np.asarray(rows, dtype=float), qdot, tau_h, f_desired, delta, strategy)
    return BrakePlan(tuple(p.torque.tolist()), tuple(p.capacity.tolist()), tuple(p.modes.tolist()),
                     bool(p.displayable), tuple(p.force.tolist()), float(p.angle_error),
                     tuple(p.desired_torque.tolist()), tuple(map(tuple, p.reference_forces.tolist())),
                     tuple(p.cone_mask.tolist()), int(p.edge))


# The kernel's mode labels as the ints of ``modes.BrakeMode`` that messages carry.
_MODE = {m.label: m.value for m in BrakeMode}


def _plan_two_brakes(rows, qdot, tau_h, f_desired, delta, strategy):
    fx, fy = float(f_desired[0]), float(f_desired[1])
    if math.hypot(fx, fy) < FORCE_FLOOR_N:
        fx = fy = 0.0
    plan = two_brakes.plan(rows, (float(qdot[0]), float(qdot[1])), (float(tau_h[0]), float(tau_h[1])), (fx, fy),
                           delta, strategy)
    if plan is None:
        return None  # singular: the general path copes
    torque, capacity, (m1, m2), *rest = plan
    return BrakePlan(torque, capacity, (_MODE[m1], _MODE[m2]), *rest)
