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
came, so a run is deterministic for a seed and as fast as the graph goes, a
drive that does not come within the clock's ``lockstep_timeout_s`` being
counted (``lockstep_timeouts``; the report names them). With
``sim_duration_s`` > 0 the node stops itself at that simulated time (mark it
``required`` so the graph stops with it).
"""

from __future__ import annotations

from passive_haptics.graph.node import Node, Pub, Sub
from passive_haptics.device.brakes import DRIVER_TIMEOUT_BIT
from passive_haptics.messages import BrakeDrive, BrakeMeasurement, DeviceTruth, Event, JointState
from passive_haptics.parameters import SimDeviceParams, ExperimentEvents, build_device, check_sim_device, truth_message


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

    class Params(SimDeviceParams):
        """The simulated device's parameters (the CAN device emulator declares the same)."""

    params: Params

    @classmethod
    def check_params(cls, p) -> None:
        check_sim_device(p)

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

    def tick(self) -> None:
        if self.pending is not None:
            self.sim.command(self.pending["current_A"], self.pending["enable"])
            self.last_drive_t = self.sim.t_s
            self.driver_timed_out = not any(c > 0 for c in self.pending["current_A"])  # nothing to time out while released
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
        self.sim.step(self.dt)
        self.publish_sample()

    def publish_sample(self) -> None:
        m = self.sim.measurement
        js = self.publish("joint_state", JointState.make(q_rad=list(m.q_rad), qdot_rad_s=list(m.qdot_rad_s),
                                                         tau_h_N_m=list(m.tau_h_N_m), valid=list(m.valid)))
        s = self.sim.state()
        self.publish("device_truth", truth_message(s), source_stamp_ns=js["stamp_ns"])
        self.events.sample(s.t_s)
        if self.measured_due.due():
            fault = DRIVER_TIMEOUT_BIT if self.driver_timeout_fired else 0
            self.publish("brake_measured", BrakeMeasurement.make(current_A=list(s.brake_current_A), fault=[fault] * self.sim.n),
                         source_stamp_ns=js["stamp_ns"])
        self.pacer.wait_for([js["stamp_ns"]])  # the brake_drive computed from this sample ends the tick


NODE = SimDeviceNode
