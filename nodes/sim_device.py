"""Simulated device: the 2-link arm with brakes, its sensors and a scripted hand.

Publishes ``joint_state`` (what the real sensing would report: quantised
encoders, estimated velocities, noisy torque sensors) and ``device_truth`` (the
true state) every tick; consumes ``brake_drive``. The physics is
``passive_haptics.device.SimDevice``, shared with the CAN device emulator.

Clocks:
- ``realtime``: ticks at ``rate_hz`` on absolute wall-clock deadlines; each tick
  applies the newest brake_drive (as a driver holds its last set-point), steps
  the physics by 1/rate_hz and publishes the new sample.
- ``lockstep``: each tick waits for the brake_drive computed from its own sample
  (matched by source stamp), then steps; deterministic for a seed, as fast as the
  graph goes. A drive that does not come within ``lockstep_timeout_s`` is
  counted (``lockstep_timeouts``) and the tick proceeds with the held command;
  such a run is no longer reproducible, so the timeout is long (0.5 s: a stall
  of a loaded machine, not a slow graph) and the report names the count.
With ``sim_duration_s`` > 0 the node stops itself at that simulated time (mark
it ``required`` so the graph stops with it).
"""

from __future__ import annotations

import time

from passive_haptics.device import DeviceConfigError, DeviceParams, ScriptedOperator, SimDevice
from passive_haptics.graph.node import Node, Param, ParameterError, Pub, Sub
from passive_haptics.messages import BrakeDrive, DeviceTruth, Event, JointState

CLOCKS = ("realtime", "lockstep")


def build_device(p) -> SimDevice:
    """The SimDevice of the node parameters (DeviceConfigError naming the key on a mistake)."""
    params = DeviceParams(link_lengths_m=p.link_lengths_m, seed=p.seed, **p.device)
    operator = ScriptedOperator.from_config(p.operator, "operator.") if p.operator else None
    return SimDevice(params, operator)


def truth_message(s) -> dict:
    """A DeviceTruth from a ``DeviceState``."""
    return DeviceTruth.make(
        sim_time_s=s.t_s, q_rad=list(s.q_rad), qdot_rad_s=list(s.qdot_rad_s), brake_torque_N_m=list(s.brake_torque_N_m),
        brake_capacity_N_m=list(s.brake_capacity_N_m), tau_h_N_m=list(s.tau_h_N_m), endpoint_m=list(s.endpoint_m),
        hand_force_N=list(s.hand_force_N), hand_target_m=list(s.hand_target_m))


class ExperimentEvents:
    """The ``events`` a simulated device publishes: start, the hand script's phases, stop."""

    def __init__(self, node: Node, sim: SimDevice, detail: str):
        self.node, self.sim, self.phase = node, sim, None
        node.publish("events", Event.make(name="experiment_start", detail=detail,
                                          values={"rate_hz": node.params.rate_hz, "seed": float(node.params.seed)}))

    def sample(self, t_s: float) -> None:
        if self.sim.operator is None:
            return
        phase = self.sim.operator.phase(t_s)
        if phase != self.phase and phase:
            self.node.publish("events", Event.make(name="phase", detail=phase, values={"sim_time_s": t_s}))
        self.phase = phase

    def stop(self) -> bool:
        """True (and the stop event published) once sim_duration_s is reached."""
        end = self.node.params.sim_duration_s
        if end and self.sim.t_s >= end - 1e-12:
            self.node.publish("events", Event.make(name="experiment_stop", detail="sim_duration_s reached",
                                                   values={"sim_time_s": self.sim.t_s}))
            return True
        return False


class SimDeviceNode(Node):
    description = "Simulated 2-link brake device with sensors and a scripted hand (realtime or lockstep clock)."
    publishes = {
        "joint_state": Pub(JointState, "sensor sample per tick"),
        "device_truth": Pub(DeviceTruth, "true state per tick"),
        "events": Pub(Event, "experiment_start, phase changes of the hand's script, experiment_stop"),
    }
    subscribes = {"brake_drive": Sub(BrakeDrive, "brake currents", latest=False)}
    parameters = {
        "link_lengths_m": Param(list, [0.3, 0.3], unit="m", doc="link lengths"),
        "clock": Param(str, "realtime", doc="realtime: wall-clock ticks; lockstep: each tick waits for its brake command", choices=CLOCKS),
        "rate_hz": Param(float, 1000.0, unit="Hz", doc="tick rate (the physics steps 1/rate_hz per tick)", minimum=1.0, maximum=20000.0),
        "lockstep_timeout_s": Param(float, 0.5, unit="s", doc="lockstep: longest wait for a tick's brake command", minimum=0.0),
        "sim_duration_s": Param(float, 0.0, unit="s", doc="stop at this simulated time (0: run until stopped)", minimum=0.0),
        "seed": Param(int, 0, doc="seed of the sensor noise"),
        "driver_timeout_s": Param(float, 0.02, unit="s", doc="the brake drivers zero their current when no command "
                                  "came for this long (simulated time): a dead brake node cannot leave the brakes on",
                                  minimum=0.001),
        "device": Param(dict, {}, doc="DeviceParams fields (masses, brakes, sensors, q0_rad...); see passive_haptics.device.params"),
        "operator": Param(dict, {}, doc="scripted hand: waypoints [{t_s, x_m, y_m, label}], stiffness_N_m, damping_N_s_m, force_limit_N"),
    }

    @classmethod
    def check_params(cls, p) -> None:
        try:
            build_device(p)
        except DeviceConfigError as exc:
            own = {k: k for k in ("operator", "link_lengths_m", "seed")}  # the rest are fields of 'device'
            raise ParameterError.of(exc, own, default="device") from None
        except TypeError as exc:  # an unknown DeviceParams field
            raise ParameterError("device", str(exc)) from None

    def setup(self) -> None:
        self.sim = build_device(self.params)
        self.dt = 1.0 / self.params.rate_hz
        self.lockstep = self.params.clock == "lockstep"
        self.waiting_for: int | None = None
        self.wait_since_ns = 0
        self.pending = None  # newest brake_drive (realtime)
        self.last_drive_t = 0.0  # simulated time of the last drive, for the drivers' own timeout
        self.driver_timed_out = True  # no current before the first command
        self.ticks = 0

    def on_start(self) -> None:
        self.events = ExperimentEvents(self, self.sim, f"clock={self.params.clock}")
        self.publish_sample()
        if self.lockstep:
            self.add_timer(0.001, self.check_lockstep)
        else:
            self.add_timer(self.dt, self.tick, precise=True)

    def on_brake_drive(self, msg: dict) -> None:
        if len(msg["current_A"]) != self.sim.n:
            self.count("wrong_length_drives")
            self.warn(f"brake_drive for {len(msg['current_A'])} brakes, the device has {self.sim.n}: ignored", key="n")
            return
        if not self.lockstep:
            self.pending = msg
            return
        if msg["source_stamp_ns"] != self.waiting_for:
            self.count("unmatched_drives")  # lockstep applies exactly the drive computed from each tick
            return
        self.apply(msg)
        self.advance()

    def apply(self, msg: dict) -> None:
        self.sim.command(msg["current_A"], msg["enable"])
        self.last_drive_t = self.sim.t_s
        self.driver_timed_out = not any(c > 0 for c in msg["current_A"])  # nothing to time out while released

    def check_lockstep(self) -> None:
        if self.waiting_for is not None and time.monotonic_ns() - self.wait_since_ns > self.params.lockstep_timeout_s * 1e9:
            self.count("lockstep_timeouts")
            self.advance()

    def tick(self) -> None:
        if self.pending is not None:
            self.apply(self.pending)
            self.pending = None
        self.advance()

    def advance(self) -> None:
        self.waiting_for = None
        if self.events.stop():
            self.request_stop()
            return
        if not self.driver_timed_out and self.sim.t_s - self.last_drive_t > self.params.driver_timeout_s:
            self.count("driver_timeouts")
            self.warn("brake drivers: no command for driver_timeout_s, current to zero", key="driver")
            self.sim.command([0.0] * self.sim.n, [False] * self.sim.n)
            self.driver_timed_out = True
        self.sim.step(self.dt)
        self.publish_sample()

    def publish_sample(self) -> None:
        m = self.sim.measurement
        js = self.publish("joint_state", JointState.make(q_rad=list(m.q_rad), qdot_rad_s=list(m.qdot_rad_s),
                                                         tau_h_N_m=list(m.tau_h_N_m), valid=list(m.valid)))
        s = self.sim.state()
        self.publish("device_truth", truth_message(s), source_stamp_ns=js["stamp_ns"])
        self.events.sample(s.t_s)
        if self.lockstep:
            self.waiting_for = js["stamp_ns"]
            self.wait_since_ns = time.monotonic_ns()


NODE = SimDeviceNode
