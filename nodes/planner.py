"""Passive-force planner: brake torques that display the wall's force as well as brakes can.

Per joint_state: the endpoint's contact with the wall node's scene and the
desired force F_Cd (``environment.contact``, Eq. 1 generalised; the scene is
read, without waking the node, when the state comes), J from the state,
τ_Cd = Jᵀ F_Cd (Eq. 5), the passive constraint with stick and slip and
the pullback release (Eqs. 3-4), displayability in the passive cone (Eq. 8), the
best displayable approximation, and the locking guard of Section 5
(``passive_haptics.mechanism.guard``). One brake_command per state, carrying
that state's stamp as its source stamp; then, off the critical path, the
state's ``wall_contact`` (for the log, the report and the tools). With
``contact_node = "wall"`` (the three-hop loop) the contact comes from the wall
node's ``wall_contact`` instead, paired with its state by source stamp.

The tendon arm's CVT (``design = "cvt"``): each state carries the ratio k its
brake coordinates are in (``joint_state.cvt_ratio``), and the contact, the
Jacobian, the reference forces and the guard's verdict of that state use that
k (T of Eq. 10), so the device, the wall and the planner agree on k at every
sample. With ``cvt_mode = "planner"`` the planner also sets k: in contact, the
ratio in the actuator's range whose pulley-brake reference forces lie closest
to the desired force (``mechanism.cvt_ratio_toward``, Fig. 11), out of contact
the last one held; one ``cvt_ratio`` per state after its brake command (the
device moves k toward it at its rate limit).

Safety: a command is never computed from an invalid or stale state (the
clock's staleness: on the lockstep clock the device waits, so no state goes
stale), nor before the first scene came, nor from a stale scene: one whose
publisher is gone (its connection dropped: the wall node exited or was killed,
until a scene stamped after that comes), or older than ``max_scene_age_s``
(0: three of the periods the scene declares, ``environment.scene_max_age_s``;
the clock's staleness again, so never on the lockstep clock). The brakes are
released instead, with the reason in ``release_reason`` (``no_scene``,
``stale_scene``). With ``contact_node = "wall"`` a lost wall_contact publisher
releases every state the same way (``stale_scene``).
"""

from __future__ import annotations

import math

from passive_haptics.device import DeviceParams
from passive_haptics.environment import contact, scene_max_age_s, scene_of_fields, state_contact
from passive_haptics.graph.node import Node, ParameterError, Pub, Sub, param
from passive_haptics.mechanism import (STRATEGIES, approximate_force, cvt_ratio_toward, endpoint_and_jacobian, fivebar,
                                       joint_angles, passive_cone, passive_constraint, reference_forces,
                                       reference_labels)
from passive_haptics.mechanism.fivebar import SensedFiveBar
from passive_haptics.mechanism.kernels.two_link import TwoLinkDynamics
from passive_haptics.mechanism.guard import LockingGuard, lock_verdict
from passive_haptics.mechanism.stick import (STICK_FILTERS, BrakeLagCompensation, StickSlipDecision, SubCountAngles,
                                            frame_change)
from passive_haptics.messages import (MODE_FREE, MODE_RELEASED, BrakeCommand, CvtRatio, JointState, PlannerDiagnostics,
                                      Scene, WallContact)
from passive_haptics.parameters import ContactParams, MechanismParams, check_mechanism, resolve_design

KEEP_STATES = 64  # joint states remembered to pair with their wall_contact
UNIT_NORMAL_TOL = 1e-6  # |‖n_s‖ − 1| a contact's normal may have (WallContact: a unit normal; walls send 1 to ~1e-16)
SUBCOUNT_DEVICE_FIELDS = ("counts_per_rev", "link_masses_kg", "com_m", "inertia_com_kg_m2", "joint_damping_N_m_s_rad")


class Planner(Node):
    description = "Contact with the scene and brake torques for its force: Eqs. 1, 3-5, 8, force approximation, locking guard."
    publishes = {
        "brake_command": Pub(BrakeCommand, "one per joint_state, source stamp = that state's stamp"),
        "wall_contact": Pub(WallContact, "contact and desired force of each planned state, after its command (log, tools)"),
        "planner_diagnostics": Pub(PlannerDiagnostics, "reference forces, cone, desired vs displayed force"),
    }
    subscribes = {
        "joint_state": Sub(JointState, "device state: the newest is planned"),
        # read when a state comes: the scene a state is rendered against, never a wake-up of its own
        "scene": Sub(Scene, "the wall node's walls", wakes=False),
    }
    # contact_node = wall: the three-hop loop (the wall node renders contact and sends wall_contact)
    three_hop_subscribes = {
        "joint_state": Sub(JointState, "device state (every sample kept, to pair with wall_contact)", latest=False),
        "wall_contact": Sub(WallContact, "contact and desired force F_Cd"),
    }

    class Params(MechanismParams, ContactParams):
        stick_velocity_rad_s: float = param(0.02, unit="rad/s", doc="stick band δ of Eqs. 3-4", minimum=0.0)
        stick_filter: str = param("none", doc="the velocity estimate the stick/slip split of Eqs. 3-4 is decided on "
                                  "(mechanism.stick): window (angle difference over velocity_window_samples: error ≤ "
                                  "encoder resolution / window), lowpass (first-order on the measured velocity, "
                                  "velocity_filter_cutoff_Hz), none (Eqs. 3-4 on each measured sample as it is, no "
                                  "hysteresis nor dwell: the paper's literal split, the default; window is opt-in)", choices=STICK_FILTERS)
        velocity_window_samples: int = param(50, doc="stick_filter window: N, the estimate (θ_k - θ_k-N)/(N T); error ≤ "
                                             "2π/(counts N T) (10 000 counts, 1 kHz: 0.0126 rad/s), delay N T / 2", minimum=1)
        velocity_filter_cutoff_Hz: float = param(10.0, unit="Hz", doc="stick_filter lowpass: cut-off f_c; delay for slow "
                                                 "signals (1-α)/α samples ≈ 1/(2π f_c)", minimum=0.1)
        stick_hysteresis_rad_s: float = param(0.01, unit="rad/s", doc="a brake at rest starts slipping at |v̂| ≥ δ + h, "
                                              "a slipping one sticks below max(δ - h, 0)", minimum=0.0)
        stick_min_dwell_samples: int = param(10, doc="a brake's stick/slip pattern changes at most once per this many "
                                             "states (samples, so lockstep stays deterministic; 1: at once)", minimum=1)
        hand_torque_deadband_N_m: float = param(0.02, unit="N·m", doc="stick_filter window/lowpass: the hand torque's "
                                                "sign in Eq. 4's pullback test changes only past this (4× the torque "
                                                "sensors' 5 mN·m noise)", minimum=0.0)
        stick_creep_velocity_rad_s: float = param(0.005, unit="rad/s", doc="stick_filter window/lowpass: a brake "
                                                  "at rest that Eq. 4 engages is labelled slip (broken away) while "
                                                  "|v̂| exceeds this (window: any encoder count within the window)", minimum=0.0)
        stick_rest_capacity_N_m: float = param(0.0, unit="N·m", doc="stick_filter window/lowpass: a brake Eq. 4 holds "
                                               "while the hand's torque on its joint is inside hand_torque_deadband_N_m "
                                               "is commanded at most this (mechanism.stick.rest_capped: less to bleed "
                                               "off through the brake's lag when the hand pulls back); 0: off, the "
                                               "capacity |τ_Cd|", minimum=0.0)
        brake_lag_s: float = param(0.0, unit="s", doc="the brakes' current lag τ to compensate in the command "
                                   "(mechanism.stick.BrakeLagCompensation; the simulated device's brake_time_constant_s, "
                                   "0.01); 0: none, the command is the plan's", minimum=0.0)
        brake_lag_target_s: float = param(0.002, unit="s", doc="brake_lag_s > 0: the lag τ_f < τ the brakes' capacity "
                                          "follows the plan with instead", minimum=0.0)
        brake_lag_limit_N_m: float = param(2.0, unit="N·m", doc="brake_lag_s > 0: the largest advanced command (the brake "
                                           "node's max_torque_N_m)", minimum=0.0)
        subcount_angles: bool = param(False, doc="the contact law reads the angles between encoder counts "
                                      "(mechanism.stick.subcount_step: from the count boundary last crossed, at the last "
                                      "interval's velocity while the brake slips, within the count's cell); false: the "
                                      "counts as measured (the default)")
        subcount_margin_N_m: float = param(0.01, unit="N·m", doc="subcount_angles: a brake slips while |τ_H| exceeds "
                                           "its modelled capacity by this (2σ of the simulated torque sensor's noise)", minimum=0.0)
        subcount_observer: str = param("interval", doc="subcount_angles: the velocity q̂ moves on with between counts: "
                                       "interval (the last count interval's, while the brake slips; the default), arm "
                                       "(the 2-link arm's dynamics on the measured τ_H and the brakes' modelled "
                                       "capacities, mechanism.stick.arm_velocity_step; the masses from device), auto "
                                       "(arm on the 2-link serial arm, interval on every other design)",
                                       choices=("interval", "arm", "auto"))
        subcount_velocity_gain: float = param(0.05, doc="subcount_observer arm: a free joint's model velocity is pulled "
                                              "toward the measured one by this share per state", minimum=0.0, maximum=1.0)
        subcount_braked_velocity_gain: float = param(0.02, doc="subcount_observer arm: a braked joint's model velocity "
                                                     "is pulled toward the measured one by this share per state (the "
                                                     "model's drift)", minimum=0.0, maximum=1.0)
        device: dict = param({}, doc="the device's constants (DeviceParams fields); subcount_angles reads counts_per_rev")
        strategy: str = param("nearest_reference", doc="force approximation when F_Cd is not displayable", choices=STRATEGIES)
        max_state_age_s: float = param(0.005, unit="s", doc="a state older than this (by its stamp, in device time) is stale: release", minimum=0.0)
        max_scene_age_s: float = param(0.0, unit="s", doc="a scene older than this (by its stamp, in device time) is stale: "
                                       "release (stale_scene); 0: three of the republishing periods the scene declares "
                                       "(1.5 s at the wall's 2 Hz heartbeat, 30 ms while a wall moves at 100 Hz)", minimum=0.0)
        locking_guard: bool = param(True, doc="when the device locks against the wall, release the brake whose SDOF line runs closest to it (Section 5)")
        guard_hold_samples: int = param(50, doc="locked for this many consecutive states (every brake stuck, penetrating, "
                                        "Fig. 9 verdict 'impossible', pushing along the wall) triggers the guard; samples, not "
                                        "seconds, so a lockstep run is deterministic (50 = 50 ms at 1 kHz)", minimum=1)
        guard_min_tangential_N: float = param(1.0, unit="N", doc="the guard acts only while the hand pushes along the wall "
                                              "with at least this force (pressing straight in is a wall, not a lock)", minimum=0.0)
        diagnostics_rate_hz: float = param(50.0, unit="Hz", doc="planner_diagnostics rate in device time (0: none); in "
                                           "lockstep every rate_hz/diagnostics_rate_hz-th state, so the log is reproducible", minimum=0.0)

    params: Params

    cvt_publishes = {"cvt_ratio": Pub(CvtRatio, "cvt_mode planner: the CVT's set-point, one per joint_state after its "
                                                "brake_command, source stamp = that state's stamp")}

    @classmethod
    def ports_for(cls, p) -> tuple[dict, dict]:
        cvt = cls.cvt_publishes if p.cvt_mode == "planner" else {}
        if p.contact_node == "wall":
            return {k: v for k, v in {**cls.publishes, **cvt}.items() if k != "wall_contact"}, dict(cls.three_hop_subscribes)
        return {**cls.publishes, **cvt}, dict(cls.subscribes)

    @classmethod
    def check_params(cls, p) -> None:
        check_mechanism(p)
        if resolve_design(p).mechanism == "fivebar" and p.contact_node != "planner":
            raise ParameterError("contact_node", "the five-bar's contact is rendered in the planner: contact_node planner")
        if p.subcount_observer == "arm" and not cls.two_link_serial(p):
            raise ParameterError("subcount_observer", "arm: the 2-link serial arm (design 2link)")

    @staticmethod
    def two_link_serial(p) -> bool:
        """The design is the 2-link serial arm: the one the arm observer models."""
        arm = resolve_design(p)
        return len(arm.link_lengths_m) == 2 and arm.brakes == 2 and not arm.cvt_ratio_range

    @classmethod
    def observer_of(cls, p) -> str:
        """The subcount observer the parameters ask for, ``auto`` resolved by the design."""
        if p.subcount_observer != "auto":
            return p.subcount_observer
        return "arm" if cls.two_link_serial(p) else "interval"

    def setup(self) -> None:
        p = self.params
        arm = resolve_design(p)
        self.links, self.T_at = list(arm.link_lengths_m), arm.transmission_rows_at
        self.n = arm.brakes
        # the five-bar (a closed chain): its pose from the braked joints' sensors, planned through its description
        self.closed_chain = None if arm.mechanism != "fivebar" else SensedFiveBar(arm.geometry(), arm.braked_joints)
        self.render_state = self.render_serial if self.closed_chain is None else self.render_closed_chain
        self.sets_cvt = p.cvt_mode == "planner"
        self.cvt_range = arm.cvt_ratio_range
        self.cvt_setpoint = arm.cvt_ratio  # held out of contact
        self.k_default = arm.cvt_ratio or 0.0  # a state without its k (a sensing path that does not know it)
        self.labels = list(reference_labels(self.n))
        self.states: dict[int, dict] = {}
        self.order: list[int] = []
        self.waiting: dict | None = None  # a wall_contact that came before its joint_state
        self.guard = LockingGuard(p.guard_hold_samples, p.guard_min_tangential_N)
        self.decision = StickSlipDecision(p.stick_filter, p.stick_velocity_rad_s, p.velocity_filter_cutoff_Hz,
                                          self.clock.period_s, p.stick_hysteresis_rad_s, p.stick_min_dwell_samples,
                                          p.velocity_window_samples, p.hand_torque_deadband_N_m,
                                          p.stick_creep_velocity_rad_s, reframe=self.reframe if self.cvt_range else None,
                                          rest_capacity_N_m=p.stick_rest_capacity_N_m)
        # the brakes' current lag, advanced in every command (None: the plan's torques as they are)
        self.lag = BrakeLagCompensation(self.n, p.brake_lag_s, p.brake_lag_target_s, self.clock.period_s,
                                        p.brake_lag_limit_N_m) if p.brake_lag_s > 0.0 else None
        self.sent = [0.0] * self.n  # the last command's magnitudes: the capacities without a lag model
        self.subcount = None  # the angles between counts for the contact law (None: the counts as measured)
        if p.subcount_angles:
            observer = self.observer_of(p)
            arm_links = self.links if observer == "arm" else [1.0] * self.n  # else only the counts are read
            dev = DeviceParams(link_lengths_m=arm_links, q0_rad=[0.0] * self.n,
                               **{k: v for k, v in p.device.items() if k in SUBCOUNT_DEVICE_FIELDS})
            arm = None
            if observer == "arm":  # check_params: the 2-link serial arm
                arm = TwoLinkDynamics(dev.link_lengths_m, dev.link_masses_kg, dev.com_m, dev.inertia_com_kg_m2)
            self.subcount = SubCountAngles(2 * math.pi / dev.counts_per_rev, self.clock.period_s, p.subcount_margin_N_m,
                                           arm, dev.joint_damping_N_m_s_rad, p.subcount_velocity_gain,
                                           p.subcount_braked_velocity_gain)
        self.diagnostics_due = self.clock.throttle(p.diagnostics_rate_hz)  # called once per planned state
        self.scene = None  # none before the wall node's first
        self.scene_version = None
        self.scene_stamp_ns = 0
        self.scene_max_age_s = math.inf
        self.renders = p.contact_node == "planner"
        # the publisher of what this node's contact comes from: the scene's (or, three-hop, wall_contact's)
        self.contact_publishers = set(self.publisher_endpoints("scene" if self.renders else "wall_contact"))
        self.contact_lost_ns: int | None = None  # when its connection dropped; None while it is there

    def reframe(self, k_old: float, k_new: float):
        """A with β' = A β across a change of the CVT's ratio (θ = T(k) β = T(k') β', Eq. 10): A = T(k')⁻¹ T(k)."""
        return frame_change(self.T_at(k_old or self.k_default), self.T_at(k_new or self.k_default))

    def on_publisher_lost(self, endpoint: str) -> None:
        if endpoint in self.contact_publishers:
            self.contact_lost_ns = self.clock.now_ns()
            self.count("scene_publisher_lost")
            self.warn(f"the scene's publisher is gone ({endpoint}): releasing every state until a new scene comes",
                      key="scene_lost")

    def on_scene(self, msg: dict) -> None:
        if self.contact_lost_ns is not None and msg["stamp_ns"] <= self.contact_lost_ns:
            return  # sent before its publisher was lost: no sign that it is back
        self.contact_lost_ns = None
        self.scene_stamp_ns = msg["stamp_ns"]
        self.scene_max_age_s = self.params.max_scene_age_s or scene_max_age_s(
            msg["moving"], msg["update_period_s"], msg["heartbeat_period_s"])
        if msg["scene_version"] != self.scene_version:
            self.scene = scene_of_fields(msg)
            self.scene_version = msg["scene_version"]
            self.count("scene_updates")

    def on_joint_state(self, msg: dict) -> None:
        if self.renders:
            self.render(msg)
            return
        stamp = msg["stamp_ns"]
        if self.contact_lost_ns is not None:  # no wall_contact will come for it
            self.release(stamp, "stale_scene", len(msg["q_rad"]))
            return
        self.states[stamp] = msg
        self.order.append(stamp)
        if len(self.order) > KEEP_STATES:
            self.states.pop(self.order.pop(0), None)
        if self.waiting is not None and self.waiting["source_stamp_ns"] == stamp:
            wc, self.waiting = self.waiting, None
            self.on_wall_contact(wc)

    def command(self, cmd: dict, state_stamp: int, contact: tuple | None = None) -> None:
        """The brake command of a state; then, with cvt_mode planner, the CVT's set-point for it: in contact
        (``contact`` = (β, T of the state, F_Cd)) the ratio that turns the pulley brake's reference forces
        toward F_Cd (Fig. 11; the device rate-limits), else the last one. With ``brake_lag_s`` the torques are
        advanced against the brakes' current lag (signs and zeros kept)."""
        if self.lag is not None:
            cmd["torque_N_m"] = self.lag.apply(cmd["torque_N_m"])
        if len(cmd["torque_N_m"]) == self.n:
            self.sent = [abs(float(t)) for t in cmd["torque_N_m"]]
        self.publish("brake_command", cmd, source_stamp_ns=state_stamp)
        if not self.sets_cvt:
            return
        if contact is not None:
            try:  # after the command: off the critical path, and a failure here cannot reach it
                beta, T, force_desired = contact
                _, Jt = endpoint_and_jacobian(self.links, joint_angles(beta, T), None)
                self.cvt_setpoint, _ = cvt_ratio_toward(Jt, force_desired, self.cvt_range)
            except Exception as exc:  # J_θ singular: hold the ratio
                self.count("cvt_setpoint_errors")
                self.warn(f"cvt_ratio held: {type(exc).__name__}: {exc}", key="cvt")
        self.publish("cvt_ratio", CvtRatio.make(cvt_ratio=self.cvt_setpoint), source_stamp_ns=state_stamp)

    def release(self, state_stamp: int, reason: str, n: int) -> None:
        self.decision.reset()  # no velocity estimate across a sample not planned (StickSlipDecision)
        if self.subcount is not None:
            self.subcount.reset()  # nor an angle between counts
        self.count("releases_" + reason)
        self.command(BrakeCommand.make(torque_N_m=[0.0] * n, mode=[MODE_RELEASED] * n, displayable=False,
                                       release_reason=reason), state_stamp)

    def render(self, js: dict) -> None:
        """One state: its contact with the scene, the command, then the contact for the log."""
        stamp = js["stamp_ns"]
        n = len(js["q_rad"])
        try:
            if self.scene is None:
                self.release(stamp, "no_scene", n)
                return
            if n != self.n or self.contact_lost_ns is not None or self.clock.is_stale(self.scene_stamp_ns, self.scene_max_age_s):
                self.plan(js, None)  # released: a wrong joint count, a bad state, else the stale scene
                return
            wc = self.render_state(js)
        except Exception:
            self.release(stamp, "planner_error", n)  # never leave the last command standing
            raise  # counted and logged by the node base
        if wc is not None:
            self.publish("wall_contact", wc, source_stamp_ns=stamp)  # off the critical path: the command is out

    def render_serial(self, js: dict) -> dict:
        """A serial arm's state (``render_state``): contact through its Jacobian, the command (``plan``)."""
        x, J, c = state_contact(self.scene, self.links, self.contact_angles(js), js["qdot_rad_s"],
                                self.T_at(js.get("cvt_ratio", 0.0)))
        wc = WallContact.make(**c.message_fields(x))
        self.plan(js, wc, J)
        return wc

    def render_closed_chain(self, js: dict) -> dict | None:
        """A five-bar's state (``render_state``): the pose from its sensors (``SensedFiveBar``), contact, the
        least-norm brake torques of F_Cd or of its approximation (``fivebar.plan_brake_torques``, Eqs. 3-5, 8
        through the description), Eq. 4's pullback release on the sensed τ_H. An invalid or stale state is
        released by ``plan``'s rules, a pose that is not regular with ``singular`` (no contact for the log)."""
        stamp, n, p = js["stamp_ns"], len(js["q_rad"]), self.params
        if not all(js["valid"]) or self.clock.is_stale(stamp, p.max_state_age_s):
            self.plan(js, None)
            return None
        sensed = self.closed_chain.sense(js["q_rad"], js["qdot_rad_s"])
        if sensed is None:
            self.release(stamp, "singular", n)
            return None
        x = (float(sensed.endpoint[0]), float(sensed.endpoint[1]))
        wc = WallContact.make(**contact(self.scene, x, (float(sensed.velocity[0]), float(sensed.velocity[1]))).message_fields(x))
        if not wc["in_contact"]:
            self.guard.reset()
            self.command(BrakeCommand.make(torque_N_m=[0.0] * n, mode=[MODE_FREE] * n, displayable=True), stamp)
            return wc
        plan = fivebar.plan_brake_torques(sensed.desc, js["qdot_rad_s"], wc["force_desired_N"], p.stick_velocity_rad_s,
                                          p.strategy)
        pc = passive_constraint(js["qdot_rad_s"], plan.torque, js["tau_h_N_m"], p.stick_velocity_rad_s)
        torque, modes, reason = pc.torque.tolist(), pc.mode.tolist(), ""
        diag_due = self.diagnostics_due.due()
        verdict = None
        if (p.locking_guard and self.guard.needs_verdict(modes)) or diag_due:
            verdict = self.closed_chain_verdict(sensed, wc, js["tau_h_N_m"])
        if p.locking_guard:  # the guard of the serial arms, on the description: it releases the chosen line's free brakes
            if self.guard.update(modes, wc["penetration_m"], wc["normal"], sensed.desc, js["tau_h_N_m"], verdict) is not None:
                for i in self.guard.released:
                    torque[i], modes[i] = 0.0, MODE_RELEASED
                reason = "locking_guard"
            if self.guard.activated:
                self.count("guard_activations")
        self.command(BrakeCommand.make(torque_N_m=torque, mode=modes, displayable=plan.displayable,
                                       release_reason=reason), stamp)
        if diag_due:
            try:  # the command is out: a diagnostics failure must not reach it
                self.closed_chain_diagnostics(sensed, plan, wc, verdict, stamp)
            except Exception as exc:
                self.count("diagnostics_errors")
                self.warn(f"planner_diagnostics not published: {type(exc).__name__}: {exc}", key="diag")
        return wc

    def closed_chain_verdict(self, sensed, wc: dict, tau_h):
        """The Fig. 9 verdict of a five-bar's state: its description, the wall's normal and the sensed hand force
        F_H = Kᵀ τ_H (the split's inverse), the SDOF lines' bend deciding a tangent along the wall."""
        return fivebar.lock_verdict(self.closed_chain.fb, self.closed_chain.brakes, sensed, wc["normal"], tau_h)

    def closed_chain_diagnostics(self, sensed, plan, wc: dict, verdict, stamp: int) -> None:
        """The five-bar's planner_diagnostics: its 2m reference forces ±g_i, the cone of the rates' pattern, and
        the state's Fig. 9 verdict (``closed_chain_verdict``)."""
        desc, F_Cd = sensed.desc, wc["force_desired_N"]
        refs = reference_forces(desc)
        cone = passive_cone(desc, plan.pattern, refs)
        error = approximate_force(desc, plan.pattern, F_Cd, self.params.strategy, cone=cone).angle_error
        forces = refs.forces.tolist()
        self.publish("planner_diagnostics", PlannerDiagnostics.make(
            reference_labels=list(refs.labels), reference_forces_N=forces,
            cone_edges_N=[f for f, m in zip(forces, cone.mask.tolist()) if m], force_desired_N=list(F_Cd),
            force_displayed_N=plan.force.tolist(), angle_error_rad=float(error), displayable=bool(plan.displayable),
            guidance_possible=bool(verdict.possible), cvt_ratio=0.0), source_stamp_ns=stamp)

    def contact_angles(self, js: dict):
        """The angles the contact law is evaluated at: the measured counts, or with ``subcount_angles`` the angles
        between them (``SubCountAngles``, fed with every valid state; an invalid one restarts it)."""
        if self.subcount is None:
            return js["q_rad"]
        if not all(js["valid"]):
            self.subcount.reset()
            return js["q_rad"]
        capacity = self.lag.model if self.lag is not None else self.sent
        return self.subcount.angles(js["q_rad"], js["tau_h_N_m"], capacity, js.get("cvt_ratio", 0.0), js["qdot_rad_s"])

    def on_wall_contact(self, wc: dict) -> None:
        if self.contact_lost_ns is not None:
            if wc["stamp_ns"] <= self.contact_lost_ns:
                return  # sent before its publisher was lost: the states after it are released, never re-engaged
            self.contact_lost_ns = None  # its publisher is back
        stamp = wc["source_stamp_ns"]
        js = self.states.get(stamp)
        if js is None:
            # Two paths from the device (direct, and through the wall node) may deliver out of
            # order: wait for the state, but never act on a contact whose state we have not seen.
            if self.waiting is not None:
                self.count("unpaired_contacts")
                self.release(self.waiting["source_stamp_ns"], "unpaired_contact", self.n)
            self.waiting = wc
            return
        if wc["in_contact"] and not abs(math.hypot(*wc["normal"]) - 1.0) <= UNIT_NORMAL_TOL:  # NaN too
            self.warn(f"wall_contact normal {wc['normal']} is not a unit vector: releasing", key="normal")
            self.release(stamp, "invalid_contact", self.n)  # no wall to plan the brakes against
            return
        try:
            self.plan(js, wc)
        except Exception:
            self.release(stamp, "planner_error", self.n)  # never leave the last command standing
            raise  # counted and logged by the node base

    def plan(self, js: dict, wc: dict | None, J=None) -> None:
        """The command for state ``js`` and its contact ``wc`` (None: released, for the state's first fault, a wrong
        joint count, an invalid or a stale state, else for the stale scene it would have been rendered against)."""
        stamp = js["stamp_ns"]
        n = len(js["q_rad"])
        if n != self.n:
            self.warn(f"joint_state has {n} joints, link_lengths_m has {self.n}: releasing", key="joints")
            self.release(stamp, "wrong_joint_count", n)
            return
        if not all(js["valid"]):
            self.release(stamp, "invalid_state", n)
            return
        if self.clock.is_stale(stamp, self.params.max_state_age_s):
            self.release(stamp, "stale_state", n)
            return
        if wc is None:  # the state is good, the scene is not: no contact to plan from
            self.release(stamp, "stale_scene", n)
            return
        if not wc["in_contact"]:
            self.decision.observe(js["q_rad"], js["qdot_rad_s"], js.get("cvt_ratio", 0.0))  # the estimate stays warm
            self.guard.reset()
            self.command(BrakeCommand.make(torque_N_m=[0.0] * n, mode=[MODE_FREE] * n, displayable=True), stamp)
            return
        T = self.T_at(js.get("cvt_ratio", 0.0))  # the k of this state's brake coordinates
        if J is None:
            _, J = endpoint_and_jacobian(self.links, js["q_rad"], T)
        p = self.params
        # Eqs. 3-5, 8 on the stick/slip decision (mechanism.stick), with the sign rule on the measured velocity
        decided = self.decision.command(J, js["q_rad"], js["qdot_rad_s"], js["tau_h_N_m"], wc["force_desired_N"], p.strategy,
                                        js.get("cvt_ratio", 0.0))
        plan = decided.plan
        diag_due = self.diagnostics_due.due()
        verdict = None
        if (p.locking_guard and self.guard.needs_verdict(decided.modes)) or diag_due:
            verdict = lock_verdict(self.links, js["q_rad"], T, J, wc["normal"], js["tau_h_N_m"])
        # the command's magnitude is the capacity to hold or slip with; its sign the desired torque's
        torque, modes = decided.torque, decided.modes
        reason = ""
        if decided.sign_released:
            reason = "sign_rule"
            self.count("sign_rule_releases", len(decided.sign_released))
        if p.locking_guard:
            brake = self.guard.update(decided.modes, wc["penetration_m"], wc["normal"], J, js["tau_h_N_m"], verdict)
            if self.guard.activated:
                self.count("guard_activations")
            if brake is not None:
                torque[brake], modes[brake], reason = 0.0, MODE_RELEASED, "locking_guard"
        self.command(BrakeCommand.make(torque_N_m=torque, mode=modes, displayable=plan.displayable, release_reason=reason),
                     stamp, (js["q_rad"], T, wc["force_desired_N"]))
        if diag_due:
            try:  # the command is out: a diagnostics failure must not reach it
                self.diagnostics(plan, wc, True if verdict is None else bool(verdict.possible), stamp,
                                 js.get("cvt_ratio", 0.0) or self.k_default)
            except Exception as exc:
                self.count("diagnostics_errors")
                self.warn(f"planner_diagnostics not published: {type(exc).__name__}: {exc}", key="diag")

    def diagnostics(self, plan, wc: dict, guidance_possible: bool, stamp: int, cvt_ratio: float) -> None:
        refs = [list(r) for r in plan.reference_forces]
        if not all(math.isfinite(x) for r in refs for x in r) or not all(math.isfinite(x) for x in (*plan.force, plan.angle_error)):
            self.count("diagnostics_singular")  # reference forces are undefined at a singular configuration
            return
        self.publish("planner_diagnostics", PlannerDiagnostics.make(
            reference_labels=self.labels, reference_forces_N=refs,
            cone_edges_N=[r for r, m in zip(refs, plan.cone_mask) if m],
            force_desired_N=list(wc["force_desired_N"]), force_displayed_N=list(plan.force),
            angle_error_rad=float(plan.angle_error), displayable=bool(plan.displayable),
            guidance_possible=guidance_possible, cvt_ratio=cvt_ratio), source_stamp_ns=stamp)


NODE = Planner
