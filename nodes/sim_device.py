"""Simulated device: the 2-link arm with brakes, its sensors and a scripted hand.

Publishes ``joint_state`` (what the real sensing would report: quantised
encoders, estimated velocities, noisy torque sensors) and ``device_truth`` (the
true state) every tick, and ``brake_measured`` (what the brake drivers measure:
the coil currents after their lag, the COMMAND_TIMEOUT bit after the drivers'
own timeout) at 100 Hz, as the CAN drivers' BRAKE_STATUS frames; consumes
``brake_drive``. The physics is
``passive_haptics.device.SimDevice``, shared with the CAN device emulator.

Each tick applies the newest brake_drive (as a driver holds its last
set-point), steps the physics by 1/rate_hz and publishes the new sample. The
graph's clock paces the ticks (``Node.clock.pacer``): on the realtime clock at
``rate_hz`` on absolute wall-clock deadlines; on the lockstep clock as soon as
the brake_drive computed from the tick's own sample (matched by source stamp)
came (and, with ``cvt_mode = planner``, the planner's ``cvt_ratio`` of that
sample), however late, so a run is deterministic for a seed and as fast as the
graph goes; only when the drive's publisher is gone (its connection dropped)
do the ticks go on without it, counted (``lockstep_timeouts``; the report
names them), and the drivers' own timeout releases the brakes. With
``sim_duration_s`` > 0 the node stops itself at that simulated time (mark it
``required`` so the graph stops with it).

The tendon arm with a CVT (``design = "cvt"``, ``cvt_mode`` other than fixed):
the ratio's set-point comes from ``cvt_ratio`` (``cvt_mode`` planner or topic;
the newest is held) or from the script ``cvt_schedule`` (``cvt_mode``
schedule: the device publishes each set-point on ``cvt_ratio`` when it takes
it). At the start of each tick the actuator moves k toward the set-point (its
range and rate limit, ``passive_haptics.device.cvt``) and the physics steps
with the new k, so the sample at the end of the tick, its ``joint_state``
(``cvt_ratio``: the k its brake coordinates are in) and ``device_truth`` are
all of that k: the planner and the wall take k from the sample.
"""

from __future__ import annotations

from passive_haptics.graph.node import Node, Pub, Sub
from passive_haptics.device.brakes import DRIVER_TIMEOUT_BIT
from passive_haptics.device.cvt import parse_schedule
from passive_haptics.messages import BrakeDrive, BrakeMeasurement, CvtRatio, DeviceTruth, Event, JointState
from passive_haptics.parameters import (SimDeviceParams, ExperimentEvents, build_cvt, build_device, check_sim_device,
                                        resolve_design, truth_message)


class SimDeviceNode(Node):
    description = "Simulated 2-link brake device with sensors and a scripted hand (paced by the graph's clock)."
    publishes = {
        "joint_state": Pub(JointState, "sensor sample per tick"),
        "device_truth": Pub(DeviceTruth, "true state per tick"),
        "events": Pub(Event, "experiment_start, phase changes of the hand's script, experiment_stop"),
        "brake_measured": Pub(BrakeMeasurement, "the drivers' measured coil currents and fault bits, 100 Hz"),
    }
    # realtime: read at the tick (the drive is held until then anyway), not a wake-up of its own; lockstep:
    # the drive ends the tick, so it wakes the device (``wakes``)
    subscribes = {"brake_drive": Sub(BrakeDrive, "brake currents", latest=False, wakes=False)}
    cvt_publishes = {"cvt_ratio": Pub(CvtRatio, "cvt_mode schedule: each set-point of cvt_schedule when the device takes it")}
    cvt_subscribes = {"cvt_ratio": Sub(CvtRatio, "cvt_mode planner or topic: the CVT's set-point (the newest is held)",
                                       latest=False, wakes=False)}

    class Params(SimDeviceParams):
        """The simulated device's parameters (the CAN device emulator declares the same)."""

    params: Params

    @classmethod
    def check_params(cls, p) -> None:
        check_sim_device(p)

    @classmethod
    def ports_for(cls, p) -> tuple[dict, dict]:
        pubs, subs = dict(cls.publishes), dict(cls.subscribes)
        if p.cvt_mode == "schedule":
            pubs.update(cls.cvt_publishes)
        elif p.cvt_mode == "planner":
            subs.update(cls.cvt_subscribes)
        elif p.cvt_mode == "topic":  # no publisher in the graph: phd topic pub, another graph
            subs["cvt_ratio"] = Sub(CvtRatio, cls.cvt_subscribes["cvt_ratio"].doc, latest=False, wakes=False, optional=True)
        return pubs, subs

    def wakes(self, port, decl) -> bool:
        return decl.wakes or self.clock.paced_by_answers

    def setup(self) -> None:
        self.sim = build_device(self.params)
        self.dt = self.clock.period_s
        self.pacer = self.clock.pacer(self.tick)
        self.pending = None  # the newest brake_drive, applied at the next tick
        self.last_drive_t = 0.0  # simulated time of the last drive, for the drivers' own timeout
        self.driver_timed_out = True  # no current before the first command
        self.driver_timeout_fired = False  # reported as the drivers' COMMAND_TIMEOUT bit until the next drive
        self.measured_due = self.clock.throttle(100.0)  # the drivers report at 100 Hz, as on CAN
        self.cvt = build_cvt(self.params)  # None: no CVT
        self.cvt_T = resolve_design(self.params).transmission_rows_at
        self.cvt_pending = None  # the newest cvt_ratio set-point, taken at the next tick
        self.cvt_schedule = list(parse_schedule(self.params.cvt_schedule))
        self.cvt_answers = self.params.cvt_mode == "planner"  # lockstep: the planner's set-point also ends a tick

    def on_start(self) -> None:
        self.events = ExperimentEvents(self, self.sim, f"clock={self.clock.name}")
        self.publish_sample()
        self.pacer.start()

    def on_brake_drive(self, msg: dict) -> None:
        if len(msg["current_A"]) != self.sim.n:
            self.count("wrong_length_drives")
            self.warn(f"brake_drive for {len(msg['current_A'])} brakes, the device has {self.sim.n}: ignored", key="n")
            return
        if not self.pacer.expects(msg["source_stamp_ns"]):
            self.count("unmatched_drives")  # lockstep applies exactly the drive computed from each tick
            return
        self.pending = msg
        self.pacer.answered(msg["source_stamp_ns"])

    def on_publisher_lost(self, endpoint: str) -> None:
        answering = self.publisher_endpoints("brake_drive") + (self.publisher_endpoints("cvt_ratio") if self.cvt_answers else [])
        if endpoint in answering:
            self.pacer.peer_lost()  # lockstep: its answers cannot come, the ticks go on without them

    def on_cvt_ratio(self, msg: dict) -> None:
        if self.cvt_answers and not self.pacer.expects(("cvt", msg["source_stamp_ns"])):
            self.count("unmatched_cvt_ratios")
            return
        self.cvt_pending = msg["cvt_ratio"]
        if self.cvt_answers:
            self.pacer.answered(("cvt", msg["source_stamp_ns"]))

    def turn_cvt(self) -> None:
        """The CVT's set-point of this tick (the schedule's, or the newest command), then k one step toward it."""
        if self.cvt_schedule and self.sim.t_s >= self.cvt_schedule[0][0] - 1e-12:
            _, k = self.cvt_schedule.pop(0)
            self.publish("cvt_ratio", CvtRatio.make(cvt_ratio=self.cvt.command(k)))
        if self.cvt_pending is not None:
            try:
                self.cvt.command(self.cvt_pending)
            except ValueError as exc:
                self.count("bad_cvt_ratios")
                self.warn(str(exc), key="cvt_ratio")
            self.cvt_pending = None
        if self.cvt.advance(self.dt):
            self.sim.set_transmission(self.cvt_T(self.cvt.ratio))

    def tick(self) -> None:
        if self.pending is not None:
            self.sim.command(self.pending["current_A"], self.pending["enable"])
            self.last_drive_t = self.sim.t_s
            self.driver_timed_out = not any([c > 0 for c in self.pending["current_A"]])  # nothing to time out while released
            self.driver_timeout_fired = False
            self.pending = None
        if self.events.stop():
            self.request_stop()
            return
        if not self.driver_timed_out and self.sim.t_s - self.last_drive_t > self.params.driver_timeout_s:
            self.count("driver_timeouts")
            self.warn("brake drivers: no command for driver_timeout_s, current to zero", key="driver")
            self.sim.command([0.0] * self.sim.n, [False] * self.sim.n)
            self.driver_timed_out = self.driver_timeout_fired = True
        if self.cvt is not None:
            self.turn_cvt()
        self.sim.step(self.dt)
        self.publish_sample()

    def publish_sample(self) -> None:
        m = self.sim.measurement
        k = 0.0 if self.cvt is None else self.cvt.ratio
        js = self.publish("joint_state", JointState.make(q_rad=list(m.q_rad), qdot_rad_s=list(m.qdot_rad_s),
                                                         tau_h_N_m=list(m.tau_h_N_m), valid=list(m.valid), cvt_ratio=k))
        s = self.sim.state()
        self.publish("device_truth", truth_message(s, k), source_stamp_ns=js["stamp_ns"])
        self.events.sample(s.t_s)
        if self.measured_due.due():
            fault = DRIVER_TIMEOUT_BIT if self.driver_timeout_fired else 0
            self.publish("brake_measured", BrakeMeasurement.make(current_A=list(s.brake_current_A), fault=[fault] * self.sim.n),
                         source_stamp_ns=js["stamp_ns"])
        # the brake_drive computed from this sample ends the tick (and the planner's CVT set-point of it)
        self.pacer.wait_for([js["stamp_ns"], ("cvt", js["stamp_ns"])] if self.cvt_answers else [js["stamp_ns"]])


NODE = SimDeviceNode
