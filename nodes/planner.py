"""Passive-force planner: brake torques that display the wall's force as well as brakes can.

Per wall_contact (computed by the wall node from one joint_state): J from the
state, τ_Cd = Jᵀ F_Cd (Eq. 5), the passive constraint with stick and slip and
the pullback release (Eqs. 3-4), displayability in the passive cone (Eq. 8), the
best displayable approximation, and the locking guard of Section 5. One
brake_command per state, carrying that state's stamp as its source stamp.

Safety: a command is never computed from an invalid or stale state; the brakes
are released instead, with the reason in ``release_reason``.
"""

from __future__ import annotations

import math
import time

from passive_haptics.graph.node import Node, Param, ParameterError, Pub, Sub
from passive_haptics.mechanism import (STRATEGIES, MechanismError, joint_angles, endpoint_and_jacobian, guidance_verdict, plan_brake_torques,
                                       reference_labels, sdof_acceleration, validate_links, validate_transmission)
from passive_haptics.messages import (MODE_FREE, MODE_RELEASED, MODE_STICK, BrakeCommand, JointState,
                                      PlannerDiagnostics, WallContact)

KEEP_STATES = 64  # joint states remembered to pair with their wall_contact


class Planner(Node):
    description = "Brake torques from the wall's desired force: Eqs. 3-5, 8, force approximation, locking guard."
    publishes = {
        "brake_command": Pub(BrakeCommand, "one per joint_state, source stamp = that state's stamp"),
        "planner_diagnostics": Pub(PlannerDiagnostics, "reference forces, cone, desired vs displayed force"),
    }
    subscribes = {
        "joint_state": Sub(JointState, "device state (every sample kept, to pair with wall_contact)", latest=False),
        "wall_contact": Sub(WallContact, "contact and desired force F_Cd"),
    }
    parameters = {
        "link_lengths_m": Param(list, [0.3, 0.3], unit="m", doc="link lengths l1, l2, ..."),
        "transmission": Param(list, [], doc="θ = T β, rows of T; [] for brakes on the joints", item_kind=list),
        "stick_velocity_rad_s": Param(float, 0.02, unit="rad/s", doc="stick band δ of Eqs. 3-4", minimum=0.0),
        "strategy": Param(str, "nearest_reference", doc="force approximation when F_Cd is not displayable", choices=STRATEGIES),
        "max_state_age_s": Param(float, 0.005, unit="s", doc="a state older than this (by its stamp) is stale: release", minimum=0.0),
        "locking_guard": Param(bool, True, doc="when the device locks against the wall, release the brake whose SDOF line runs closest to it (Section 5)"),
        "guard_hold_samples": Param(int, 50, doc="locked for this many consecutive states (every brake stuck, penetrating, "
                                    "Fig. 9 verdict 'impossible', pushing along the wall) triggers the guard; samples, not "
                                    "seconds, so a lockstep run is deterministic (50 = 50 ms at 1 kHz)", minimum=1),
        "guard_min_tangential_N": Param(float, 1.0, unit="N", doc="the guard acts only while the hand pushes along the wall "
                                        "with at least this force (pressing straight in is a wall, not a lock)", minimum=0.0),
        "diagnostics_rate_hz": Param(float, 50.0, unit="Hz", doc="planner_diagnostics rate (0: none); in lockstep "
                                     "every rate_hz/diagnostics_rate_hz-th state, so the log is reproducible", minimum=0.0),
        "rate_hz": Param(float, 1000.0, unit="Hz", doc="the device's sample rate (lockstep: the diagnostics' time base)", minimum=1.0),
        "clock": Param(str, "realtime", doc="the device's clock; in lockstep the device waits for each command, "
                                             "so a state cannot go stale and its wall-clock age is not checked",
                       choices=("realtime", "lockstep")),
    }

    @classmethod
    def check_params(cls, p) -> None:
        try:
            links = validate_links(p.link_lengths_m)
            if p.transmission:
                validate_transmission(p.transmission, len(links))
        except MechanismError as exc:
            raise ParameterError.of(exc, {"links": "link_lengths_m"}) from None

    def setup(self) -> None:
        p = self.params
        self.links = [float(x) for x in p.link_lengths_m]
        self.T = [[float(x) for x in row] for row in p.transmission] if p.transmission else None
        self.n = n = len(self.links)
        self.labels = list(reference_labels(n))
        self.states: dict[int, dict] = {}
        self.order: list[int] = []
        self.waiting: dict | None = None  # a wall_contact that came before its joint_state
        self.locked_samples = 0
        self.guard_brake: int | None = None  # the brake the locking guard holds released
        self.diag_period_ns = int(1e9 / p.diagnostics_rate_hz) if p.diagnostics_rate_hz > 0 else 0
        self.next_diag_ns = 0
        self.diag_every = max(1, round(p.rate_hz / p.diagnostics_rate_hz)) if p.diagnostics_rate_hz > 0 else 0
        self.plans = 0  # states planned in contact: lockstep's diagnostics clock
        self.max_age_ns = int(p.max_state_age_s * 1e9)

    def on_joint_state(self, msg: dict) -> None:
        stamp = msg["stamp_ns"]
        self.states[stamp] = msg
        self.order.append(stamp)
        if len(self.order) > KEEP_STATES:
            self.states.pop(self.order.pop(0), None)
        if self.waiting is not None and self.waiting["source_stamp_ns"] == stamp:
            wc, self.waiting = self.waiting, None
            self.on_wall_contact(wc)

    def release(self, state_stamp: int, reason: str, n: int) -> None:
        self.count("releases_" + reason)
        self.publish("brake_command", BrakeCommand.make(torque_N_m=[0.0] * n, mode=[MODE_RELEASED] * n,
                                                        displayable=False, release_reason=reason),
                     source_stamp_ns=state_stamp)

    def on_wall_contact(self, wc: dict) -> None:
        try:
            self.plan(wc)
        except Exception:
            self.release(wc["source_stamp_ns"], "planner_error", self.n)  # never leave the last command standing
            raise  # counted and logged by the node base

    def plan(self, wc: dict) -> None:
        stamp = wc["source_stamp_ns"]
        js = self.states.get(stamp)
        now = time.monotonic_ns()
        if js is None:
            # Two paths from the device (direct, and through the wall node) may deliver out of
            # order: wait for the state, but never act on a contact whose state we have not seen.
            if self.waiting is not None:
                self.count("unpaired_contacts")
                self.release(self.waiting["source_stamp_ns"], "unpaired_contact", self.n)
            self.waiting = wc
            return
        n = len(js["q_rad"])
        if n != self.n:
            self.warn(f"joint_state has {n} joints, link_lengths_m has {self.n}: releasing", key="joints")
            self.release(stamp, "wrong_joint_count", n)
            return
        if not all(js["valid"]):
            self.release(stamp, "invalid_state", n)
            return
        if self.params.clock == "realtime" and now - stamp > self.max_age_ns:
            self.release(stamp, "stale_state", n)
            return
        if not wc["in_contact"]:
            self.locked_samples, self.guard_brake = 0, None
            self.publish("brake_command", BrakeCommand.make(torque_N_m=[0.0] * n, mode=[MODE_FREE] * n, displayable=True),
                         source_stamp_ns=stamp)
            return
        _, J = endpoint_and_jacobian(self.links, js["q_rad"], self.T)
        p = self.params
        plan = plan_brake_torques(J, js["qdot_rad_s"], js["tau_h_N_m"], wc["force_desired_N"], p.stick_velocity_rad_s, p.strategy)
        verdict = None
        self.plans += 1
        if p.clock == "lockstep":
            diag_due = bool(self.diag_every) and (self.plans - 1) % self.diag_every == 0
        else:
            diag_due = bool(self.diag_period_ns) and now >= self.next_diag_ns
        # the verdict costs tens of µs: only when the guard could act (every brake stuck, or engaged) or for diagnostics
        guard_needs = p.locking_guard and (self.guard_brake is not None or all(m == MODE_STICK for m in plan.modes))
        if guard_needs or diag_due:
            verdict = self.verdict(J, js, wc)
        guidance_possible = True if verdict is None else bool(verdict.possible)
        # the command's magnitude is the capacity to hold or slip with; its sign the desired torque's
        torque = [math.copysign(c, d) if c > 0.0 else 0.0 for c, d in zip(plan.capacity, plan.desired_torque)]
        modes = list(plan.modes)
        reason = ""
        if p.locking_guard and verdict is None:
            self.locked_samples = 0  # not every brake stuck: not locked
        elif p.locking_guard:
            brake = self.locking_guard(plan, wc, J, js, verdict)
            if brake is not None:
                torque[brake], modes[brake], reason = 0.0, MODE_RELEASED, "locking_guard"
        self.publish("brake_command", BrakeCommand.make(torque_N_m=torque, mode=modes, displayable=plan.displayable,
                                                        release_reason=reason), source_stamp_ns=stamp)
        if diag_due:
            try:  # the command is out: a diagnostics failure must not reach it
                self.diagnostics(now, plan, wc, guidance_possible, stamp)
            except Exception as exc:
                self.count("diagnostics_errors")
                self.warn(f"planner_diagnostics not published: {type(exc).__name__}: {exc}", key="diag")

    def locking_guard(self, plan, wc: dict, J, js: dict, verdict) -> int | None:
        """The brake to release against locking (Section 5), or None.

        Locked: every brake stuck, the endpoint in the wall, the Fig. 9 verdict
        'impossible' (every signed SDOF tangent points into the wall) and the hand
        pushing along the wall, for guard_hold_samples states. Then the brake whose SDOF line
        runs closest to the wall (the least inward signed tangent) is released, so
        the hand can slide along that line instead of being held; the others keep
        rendering the wall. The guard holds until the verdict turns possible, the
        hand stops pushing along the wall, or contact ends.
        """
        p = self.params
        push = self.tangential_push(J, js["tau_h_N_m"], wc["normal"])
        if self.guard_brake is not None:
            if verdict.possible or push < p.guard_min_tangential_N:
                self.guard_brake = None
            return self.guard_brake
        locked = (wc["penetration_m"] > 0.0 and all(m == MODE_STICK for m in plan.modes)
                  and not verdict.possible and push >= p.guard_min_tangential_N)
        self.locked_samples = self.locked_samples + 1 if locked else 0
        if self.locked_samples >= p.guard_hold_samples:
            along = (verdict.signed_tangents @ [wc["normal"][0], wc["normal"][1]]).tolist()
            self.guard_brake = max(range(self.n), key=lambda i: along[i])
            self.locked_samples = 0
            self.count("guard_activations")
        return self.guard_brake

    @staticmethod
    def tangential_push(J, tau_h, normal) -> float:
        """|F_H along the wall| in N, from the torque sensors: F_H = J⁻ᵀ τ_H (Eq. 5 inverted; 2 brakes)."""
        if len(tau_h) != 2:
            return math.inf  # no unique hand force: let the verdict alone decide
        (a, b), (c, d) = J
        det = a * d - b * c
        if det == 0.0:
            return 0.0
        # Jᵀ F = τ  ->  F = (Jᵀ)⁻¹ τ
        fx = (d * tau_h[0] - c * tau_h[1]) / det
        fy = (-b * tau_h[0] + a * tau_h[1]) / det
        return abs(-normal[1] * fx + normal[0] * fy)

    def verdict(self, J, js, wc):
        """Fig. 9 verdict for the wall in contact and the human torques (Eq. 9 signs from τ_H)."""
        curvature = sdof_acceleration(self.links, joint_angles(js["q_rad"], self.T), self.T)
        return guidance_verdict(J, wc["normal"], js["tau_h_N_m"], curvature)

    def diagnostics(self, now: int, plan, wc: dict, guidance_possible: bool, stamp: int) -> None:
        self.next_diag_ns = now + self.diag_period_ns
        refs = [list(r) for r in plan.reference_forces]
        if not all(math.isfinite(x) for r in refs for x in r) or not all(math.isfinite(x) for x in (*plan.force, plan.angle_error)):
            self.count("diagnostics_singular")  # reference forces are undefined at a singular configuration
            return
        self.publish("planner_diagnostics", PlannerDiagnostics.make(
            reference_labels=self.labels, reference_forces_N=refs,
            cone_edges_N=[r for r, m in zip(refs, plan.cone_mask) if m],
            force_desired_N=list(wc["force_desired_N"]), force_displayed_N=list(plan.force),
            angle_error_rad=float(plan.angle_error), displayable=bool(plan.displayable),
            guidance_possible=guidance_possible), source_stamp_ns=stamp)


NODE = Planner
