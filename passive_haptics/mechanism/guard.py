"""The locking guard of Section 5: release one brake when the device locks against a wall.

Path guidance along a wall can lock the device (Fig. 7(a)): every brake
stuck, the endpoint in the wall, the Fig. 9 verdict 'impossible' (every signed
SDOF tangent points into the wall), and the hand pushing along the wall, held
there although the wall would let it slide. :class:`LockingGuard` watches for
that state over ``hold_samples`` consecutive samples and then releases the
brake whose SDOF line runs closest to the wall (the least inward signed
tangent), so the hand slides along that line while the other brakes keep
rendering the wall. It holds the release until the verdict turns possible, the
hand stops pushing along the wall, or contact ends.

Samples, not seconds: a lockstep run is deterministic. Pure: no I/O.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from passive_haptics.mechanism.description import BrakeKinematics, free_brakes
from passive_haptics.mechanism.guidance import GuidanceVerdict, guidance_verdict
from passive_haptics.mechanism.kernels import sdof, two_link
from passive_haptics.mechanism.kinematics import joint_angles, sdof_acceleration
from passive_haptics.mechanism.passive import STICK  # = messages.MODE_STICK, a brake holding its joint


def hand_force_N(J, tau_h_N_m: Sequence[float]) -> tuple[float, float] | None:
    """F_H from the torque sensors: the solution of Jᵀ F = τ_H (Eq. 5 inverted), for 2 brakes; for a
    ``BrakeKinematics`` (J, K) of two generalised coordinates, of Jᵀ F = Kᵀ τ_H (the five-bar: F = Kᵀ τ_H).

    None with more or fewer than 2 brakes (a bare J), or generalised coordinates (a description): no unique
    hand force; (0, 0) at a singular J.
    """
    if isinstance(J, BrakeKinematics):
        if np.shape(J.endpoint) != (2, 2):
            return None
        w = np.asarray(J.brakes, dtype=float).T @ np.asarray(tau_h_N_m, dtype=float)
        return hand_force_N(J.endpoint, w.tolist())
    if len(tau_h_N_m) != 2:
        return None
    (a, b), (c, d) = J
    det = a * d - b * c
    if det == 0.0:
        return 0.0, 0.0
    # Jᵀ = [[a, c], [b, d]]: Cramer's rule, no matrix library in the 1 kHz path
    return (d * tau_h_N_m[0] - c * tau_h_N_m[1]) / det, (-b * tau_h_N_m[0] + a * tau_h_N_m[1]) / det


def tangential_push_N(J, tau_h_N_m: Sequence[float], normal: Sequence[float]) -> float:
    """|F_H along the wall| (N): the hand force's component along the wall's tangent (−n_y, n_x).

    Infinite when the hand force is not unique (not 2 brakes): the verdict alone decides then.
    """
    f = hand_force_N(J, tau_h_N_m)
    if f is None:
        return math.inf
    return abs(-normal[1] * f[0] + normal[0] * f[1])


def lock_verdict(links: Sequence[float], q_rad: Sequence[float], T, J, normal: Sequence[float],
                 tau_h_N_m: Sequence[float]) -> GuidanceVerdict:
    """The Fig. 9 verdict for the wall in contact and the human torques (Eq. 9 signs from τ_H).

    Two brakes on their joints (the planner's per-sample case) take the plain-float kernels
    (``kernels.two_link.sdof_curvature``, ``kernels.sdof.verdict``: 10-15 µs a call instead of 60-200);
    any other mechanism the general numpy path."""
    if T is None and len(q_rad) == 2 and len(links) == 2:
        q1, q2 = float(q_rad[0]), float(q_rad[1])
        curvature = two_link.sdof_curvature(float(links[0]), float(links[1]), q1, q2)
        tangents, normals, signs, signed, outward, possible, bend = sdof.verdict(J, normal, tau_h_N_m, curvature)
        return GuidanceVerdict(np.array(tangents), np.array(normals), np.array(signs), np.array(signed),
                               np.array(outward), np.bool_(possible), np.array(bend))
    curvature = sdof_acceleration(links, joint_angles(q_rad, T), T)
    return guidance_verdict(J, normal, tau_h_N_m, curvature)


class LockingGuard:
    """The guard's state machine; one :meth:`update` per planned sample in contact.

    ``brake``: the SDOF line whose brakes are held released (None: not acting; for a serial arm the brake
    itself); ``released``: those brakes (() when not acting). ``activated``: the last update engaged it.
    """

    def __init__(self, hold_samples: int, min_tangential_N: float):
        self.hold_samples = int(hold_samples)
        self.min_tangential_N = float(min_tangential_N)
        self.locked_samples = 0
        self.brake: int | None = None
        self.released: tuple[int, ...] = ()
        self.activated = False

    def needs_verdict(self, modes: Sequence[int]) -> bool:
        """Whether the next update needs the verdict (it costs tens of µs): engaged, or every brake stuck."""
        return self.brake is not None or all(m == STICK for m in modes)

    def reset(self) -> None:
        """Out of contact: not locked, nothing held."""
        self.locked_samples, self.brake, self.released, self.activated = 0, None, (), False

    def update(self, modes: Sequence[int], penetration_m: float, normal: Sequence[float], J,
               tau_h_N_m: Sequence[float], verdict=None) -> int | None:
        """The brake to release for this sample, or None. ``verdict`` None: not computed, since not every
        brake is stuck and the guard is not engaged (see :meth:`needs_verdict`): not locked. ``J``: a serial arm's
        Jacobian, or any mechanism's ``BrakeKinematics`` (then :attr:`released` names the brakes to release)."""
        self.activated = False
        if verdict is None:
            self.locked_samples = 0
            return None
        push = tangential_push_N(J, tau_h_N_m, normal)
        if self.brake is not None:
            if verdict.possible or push < self.min_tangential_N:
                self.brake, self.released = None, ()
            return self.brake
        locked = (penetration_m > 0.0 and all(m == STICK for m in modes)
                  and not verdict.possible and push >= self.min_tangential_N)
        self.locked_samples = self.locked_samples + 1 if locked else 0
        if self.locked_samples >= self.hold_samples:
            along = (verdict.signed_tangents @ [normal[0], normal[1]]).tolist()
            self.brake = max(range(len(along)), key=lambda i: along[i])
            self.released = (free_brakes(J)[self.brake] if isinstance(J, BrakeKinematics) else (self.brake,))
            self.locked_samples = 0
            self.activated = True
        return self.brake
