"""Brake actuation: torque commands to driver currents, limits, and the watchdog.

Output ``sim``: the currents go out on the ``brake_drive`` topic (to
``sim_device``). Output ``can``: also as ``BRAKE_CMD_i`` frames (current,
enable, rolling counter) on the CAN bus, one set per command, with a host
heartbeat at 10 Hz; the drivers' ``BRAKE_STATUS_i`` frames give the measured
current and fault bits in ``brake_status``; with output ``sim`` the simulated drivers' ``brake_measured``
topic says the same. ``brake_drive`` is published in both
cases: it is the record of what was commanded, and of the sensing-to-brake latency.

The back-end is a ``BrakeDriver`` (``passive_haptics.device.drivers``: ``SimBrakeDriver``;
``passive_haptics.can.brake_driver``: ``CanBrakeDriver``), picked once at setup from ``output``.

The calibration and its limits, the watchdog (no fresh command, no fresh
state, a command from a future stamp, a driver board gone quiet: every brake
released, the reason in ``brake_status``) and the supervision of what the
drivers report (``BrakeSupervisor``: a fault bit, or a measured current above
what this node commanded, is a brake fault: every brake released for the rest
of the run, counted in ``node_status``, a ``brake_fault`` event on
``brake_events``, and the node exits with code 1, which stops the graph as a
required node, unless ``stop_on_fault = false``) are ``passive_haptics.device.brakes``, on the graph's clock:
its time is the device's, so on the lockstep clock the watchdog counts device
samples, and a release answers the state that tripped it. Zero current on shutdown.
"""

from __future__ import annotations

from passive_haptics.can import BoardState
from passive_haptics.can.brake_driver import CanBrakeDriver
from passive_haptics.can.host import stop_on_bus_loss
from passive_haptics.device.brakes import (BrakeCalibration, BrakeFinding, BrakeSupervisor, PassivityMonitor, StateRing,
                                           Watchdog, velocity_noise_bound_rad_s)
from passive_haptics.device.drivers import BrakeDriver, DriverReport, SimBrakeDriver
from passive_haptics.errors import KeyedError
from passive_haptics.graph.node import Node, ParameterError, Pub, Sub, param
from passive_haptics.messages import BrakeCommand, BrakeDrive, BrakeMeasurement, BrakeStatus, Event, JointState
from passive_haptics.parameters import CanBusParams, DesignParams, brake_count

#: the back-ends of parameter ``output``: picked once, at setup
DRIVERS: dict[str, type[BrakeDriver]] = {"sim": SimBrakeDriver, "can": CanBrakeDriver}
REPORT_PORTS = {port for driver in DRIVERS.values() for port in driver.report_ports}

# what the brake node says when its bus goes away: it releases, but no frame can carry the release
NO_BUS_RELEASE = ("brakes released (no bus: the zero-current frames reach no driver; each driver drops its "
                  "current after its own command timeout)")


def calibration(p) -> BrakeCalibration:
    n = brake_count(p)
    per_brake = [v * n if len(v) == 1 else v for v in (p.gain_N_m_A, p.offset_A, p.max_current_A, p.max_torque_N_m)]
    try:
        return BrakeCalibration.of(n, *per_brake, p.lut_torque_N_m, p.lut_current_A, p.stick_velocity_rad_s)
    except KeyedError as exc:
        raise ParameterError.of(exc) from None


class Brake(Node):
    description = "Brake commands to driver currents with calibration, limits and a watchdog."
    publishes = {
        "brake_drive": Pub(BrakeDrive, "current set-points (simulated device)"),
        "brake_status": Pub(BrakeStatus, "currents, faults, watchdog"),
        "brake_events": Pub(Event, "brake faults found by the supervision (brake_fault, brake_current_deficit)"),
    }
    subscribes = {
        "brake_command": Sub(BrakeCommand, "from the planner"),
        # read when a command arrives or the watchdog looks, never a wake-up of its own: the sign limit needs
        # the velocity of the command's own state (every state kept, in a ring by stamp), the watchdog the
        # state's time when it looks
        "joint_state": Sub(JointState, "for the sign limit and the stale-state watchdog", latest=False, wakes=False),
        # 100 Hz, read at the next command (or a timer's look while commands stop): no wake-up of its own
        "brake_measured": Sub(BrakeMeasurement, "output sim: the simulated drivers' measured currents and faults",
                              latest=False, optional=True, wakes=False),
    }

    class Params(CanBusParams, DesignParams):
        output: str = param("sim", doc="where currents go: 'sim' (the brake_drive topic only) or 'can' (BRAKE_CMD frames too)",
                            choices=("sim", "can"))
        joints: int = param(0, doc="number of brakes (0: the design's; else it must agree with it)", minimum=0)
        gain_N_m_A: list[float] = param([1.0], unit="N·m/A", doc="torque per ampere, per brake (one value: every brake)")
        offset_A: list[float] = param([0.0], unit="A", doc="current added to any non-zero command, per brake (one value: every brake)")
        max_current_A: list[float] = param([2.0], unit="A", doc="driver saturation, per brake (one value: every brake)")
        max_torque_N_m: list[float] = param([2.0], unit="N·m", doc="magnitude limit of a command, per brake (one value: every brake)")
        lut_torque_N_m: list = param([], unit="N·m", doc="optional calibration table: torques (increasing); one list for "
                                     "every brake, or a list per brake ([] for a brake on its linear calibration)")
        lut_current_A: list = param([], unit="A", doc="optional calibration table: currents for lut_torque_N_m, same shape")
        stick_velocity_rad_s: float = param(0.02, unit="rad/s", doc="stick band δ; outside it the sign limit applies", minimum=0.0)
        command_timeout_s: float = param(0.01, unit="s", doc="no command for this long (device time) releases the brakes", minimum=0.0)
        state_timeout_s: float = param(0.01, unit="s", doc="no joint_state for this long (device time) releases the brakes", minimum=0.0)
        watchdog_period_s: float = param(0.002, unit="s", doc="how often the watchdog looks on the realtime clock (a release "
                                         "comes at most this long after the timeout)", minimum=1e-4)
        status_rate_hz: float = param(50.0, unit="Hz", doc="brake_status rate (sent with a command when due; "
                                      "a timer of the same period only while commands stop)", minimum=0.1)
        state_wait_s: float = param(0.002, unit="s", doc="how long a command waits for the state it was computed "
                                    "from, when that state has not come yet (then the command is released; lockstep: "
                                    "until it comes)", minimum=0.0)
        driver_status_timeout_s: float = param(0.05, unit="s", doc="output can, realtime: a driver whose BRAKE_STATUS "
                                               "frames stop this long, or that has not reported 10 timeouts after the first "
                                               "command, is lost: brakes released until it reports (0: not watched)", minimum=0.0)
        current_tolerance_A: float = param(0.1, unit="A", doc="supervision: a measured current further than this outside "
                                           "the currents commanded over current_settle_s is a fault", minimum=0.0)
        current_settle_s: float = param(0.2, unit="s", doc="supervision: the window of commands a measured current may "
                                        "still follow (≥ 5 coil time constants, and longer than a stall of the host or "
                                        "the emulated bus: 67 ms seen under RT throttling)", minimum=0.0)
        velocity_noise_rad_s: float = param(round(velocity_noise_bound_rad_s(10000, 50.0, 1000.0), 4), unit="rad/s",
                                            doc="passivity monitor: the velocity estimate's worst-case quantisation error "
                                            "α·2π/(counts·T) (the default: 10 000 counts, 50 Hz filter, 1 kHz)", minimum=0.0)
        active_power_ticks: int = param(3, doc="passivity monitor: states in a row whose brake power Σ τ·θ̇ exceeds the "
                                        "noise allowance are an alarm (an event, a counter, a release)", minimum=1)
        stop_on_fault: bool = param(True, doc="a brake fault (driver fault bit, a current nothing commanded) ends the run "
                                    "with exit code 1 (a required node); false: brakes held released to the end")

        def device_facts(self) -> dict:
            """The drivers' saturation, per brake: one limit with the simulated device's device.max_current_A
            (the launch refuses a graph where they differ)."""
            return {"drive_max_current_A": (calibration(self).max_current_A, "max_current_A")}

    params: Params

    @classmethod
    def check_params(cls, p) -> None:
        calibration(p)

    @classmethod
    def ports_for(cls, p) -> tuple[dict, dict]:
        # a report topic only for the back-end whose reports come on it (CAN: BRAKE_STATUS frames on the bus)
        subs = {port: sub for port, sub in cls.subscribes.items()
                if port not in REPORT_PORTS or port in DRIVERS[p.output].report_ports}
        return dict(cls.publishes), subs

    @classmethod
    def runs_in_process(cls, p) -> bool:
        return DRIVERS[p.output].runs_in_process

    @classmethod
    def check_clock(cls, p, clock) -> None:
        DRIVERS[p.output].check_clock(p, clock)

    def setup(self) -> None:
        p = self.params
        n = self.n = brake_count(p)
        self.calibration = calibration(p)
        self.current = [0.0] * n
        self.enable = [False] * n
        # from the first moment, start or not; put off by every command while no driver board is supervised
        # (what the look checks is met while commands come: no wake-up of its own between them)
        self.watchdog_look = self.clock.supervise(p.watchdog_period_s, self.check_watchdog)
        # brake_status rides on the command path (one wake-up per command); the timer, put off by every
        # command, is the fallback while commands stop
        self.status_due = self.clock.throttle(p.status_rate_hz)
        self.status_timer = self.add_timer(1.0 / p.status_rate_hz, self.publish_brake_status)
        self.states = StateRing()
        self.measured = [0.0] * n
        self.fault = [0] * n
        self.supervisor = BrakeSupervisor(n, p.current_tolerance_A, p.current_settle_s)
        self.passivity = PassivityMonitor(p.velocity_noise_rad_s, p.stick_velocity_rad_s, p.active_power_ticks)
        self.zero_torque = [0.0] * n
        self.passivity.applied(self.zero_torque)
        # last, as it may fail (a bus that does not open): teardown has nothing to zero then
        self.driver = DRIVERS[p.output].from_params(p, n, self.name, self.count,
                                                    on_lost=stop_on_bus_loss(self, NO_BUS_RELEASE))
        self.watchdog = Watchdog(self.clock, p.command_timeout_s, p.state_timeout_s,
                                 drivers=self.driver.boards, driver_status_timeout_s=p.driver_status_timeout_s)
        self.driver.attach(self, self.read_reports, self.heartbeat_state)

    def on_joint_state(self, msg: dict) -> None:
        if len(msg["qdot_rad_s"]) != self.n:
            return  # not this device's
        # every state is device time, valid or not (a planner gone silent during a sensor fault must still
        # time out); only a valid one is fresh and gives a velocity the sign limit can trust
        valid = all(msg["valid"])
        self.states.add(msg["stamp_ns"], msg["qdot_rad_s"] if valid else None)
        if self.watchdog.state(valid):
            self.set_released("command_timeout", msg["stamp_ns"])  # the device moved on without commands
            self.publish_brake_status()
        if valid:
            alarm = self.passivity.state(msg["qdot_rad_s"])
            if alarm:
                self.on_active_power(alarm, msg["stamp_ns"])

    def on_brake_command(self, msg: dict) -> None:
        if len(msg["torque_N_m"]) != self.n:
            self.warn(f"brake_command for {len(msg['torque_N_m'])} brakes, this node drives {self.n}: ignored", key="n")
            self.count("wrong_length_commands")
            return
        refused = self.watchdog.command(msg["source_stamp_ns"])
        if refused:
            if refused == "future_stamp":
                self.count("future_stamps")  # every one: no drive from a forged or foreign stamp
            self.set_released(refused, msg["source_stamp_ns"])
            return
        torque = msg["torque_N_m"]
        qdot = self.velocity_for(msg["source_stamp_ns"]) if any(torque) else self.zero_torque
        if qdot is None:  # no velocity to judge it by: this command is released
            self.count("sign_state_missing")
            torque = qdot = self.zero_torque
        out = self.calibration.currents(torque, qdot)
        if out.sign_limited:
            self.count("sign_limited", out.sign_limited)
        if out.torque_limited:
            self.count("torque_limited", out.torque_limited)
        self.watchdog.engage()
        if self.watchdog_look is not None and not self.driver.boards:
            self.watchdog_look.postpone()
        self.drive(out.current_A, msg["source_stamp_ns"], out.torque_N_m)
        self.status_timer.postpone()
        if self.status_due.due():
            self.publish_brake_status()

    def velocity_for(self, source_ns: int) -> list | None:
        """The velocity the sign limit judges a command by: that of the state it was computed from (a ring by
        stamp, ``StateRing``), a source not come yet waited for within this wake-up up to state_wait_s (the
        clock's ``answer_wait_s``: on the lockstep clock until it comes, however loaded the machine); None
        when no valid state as new as the source is here."""
        qdot = self.states.velocity_for(source_ns)
        if qdot is None and not self.states.arrived(source_ns):
            end_ns = self.clock.now_ns() + self.clock.answer_wait_s(self.params.state_wait_s) * 1e9
            while not self.states.arrived(source_ns):
                left_s = (end_ns - self.clock.now_ns()) / 1e9
                if left_s <= 0 or not self.read_quiet(left_s):
                    break
            qdot = self.states.velocity_for(source_ns)
            self.count("state_waits")
        return qdot

    def drive(self, current: list, source_stamp_ns: int | None, torque_N_m: list | None = None) -> None:
        self.current = current
        self.supervisor.commanded(self.clock.device_time_s(), current)
        self.passivity.applied(torque_N_m if torque_N_m is not None else self.zero_torque)
        self.enable = [c > 0.0 for c in current]
        try:
            self.driver.send(current, self.enable)
        except Exception as exc:  # a full or broken bus must not kill the node that releases the brakes
            self.count("can_send_errors")
            self.warn(f"CAN send failed: {exc}", key="can_send")
        self.publish("brake_drive", BrakeDrive.make(current_A=current, enable=self.enable), source_stamp_ns=source_stamp_ns)

    def read_reports(self) -> None:
        for report in self.driver.poll():
            self.on_report(report)

    def on_report(self, r: DriverReport) -> None:
        if not r.counter_ok:
            self.count("status_bad_counter")
        for i, current_A, fault in zip(r.brakes, r.current_A, r.fault):
            self.watchdog.driver_status(i)
            self.measured[i] = float(current_A)
            self.fault[i] = int(fault)
        for i in r.brakes:
            self.supervise(i)

    def on_brake_measured(self, msg: dict) -> None:
        self.driver.receive("brake_measured", msg)
        self.read_reports()

    def supervise(self, i: int) -> None:
        """Driver ``i`` reported: its fault bits and its current against what this node commanded."""
        finding = self.supervisor.report(self.clock.device_time_s(), i, self.measured[i], self.fault[i])
        if finding is not None:
            self.on_brake_fault(finding)

    def on_active_power(self, alarm: tuple[float, float], stamp_ns: int) -> None:
        """The held torques pushed along the measured motion for active_power_ticks states: released."""
        power_W, allowed_W = alarm
        self.count("active_power_alarms")
        self.publish("brake_events", Event.make(name="active_power", detail="brake power above the sensors' noise",
                                                values={"power_W": power_W, "allowed_W": allowed_W}))
        self.set_released("active_power", stamp_ns)
        self.publish_brake_status()

    def on_brake_fault(self, f: BrakeFinding) -> None:
        self.count("brake_" + f.fault)
        if f.stops and self.watchdog.latched:
            return  # released already: counted, one event per run (a driver reports at 100 Hz)
        name = "brake_fault" if f.stops else "brake_current_deficit"
        self.publish("brake_events", Event.make(name=name, detail=f"brake {f.brake}: {f.fault.replace('_', ' ')}", values={
            "brake": float(f.brake), "measured_current_A": f.measured_A, "commanded_low_A": f.commanded_low_A,
            "commanded_high_A": f.commanded_high_A, "fault_bits": float(f.fault_bits)}))
        if not f.stops:
            self.warn(f"brake {f.brake}: {f.measured_A:.3f} A measured, commanded ≥ {f.commanded_low_A:.3f} A", key="deficit")
            return
        if self.watchdog.latch("brake_fault"):
            self.count("watchdog_brake_fault")
        self.warn(f"brake {f.brake}: {f.fault.replace('_', ' ')} ({f.measured_A:.3f} A measured, ≤ {f.commanded_high_A:.3f} A "
                  f"commanded, fault bits 0x{f.fault_bits:02x}): brakes released" +
                  (", stopping the run" if self.params.stop_on_fault else " to the end of the run"), key="fault")
        self.drive([0.0] * self.n, None)
        self.publish_brake_status()
        if self.params.stop_on_fault:
            self.exit_code = 1
            self.request_stop()

    def heartbeat_state(self) -> int:
        wd = self.watchdog
        return BoardState.FAULT if wd.released and wd.reason != "ok" else BoardState.OPERATIONAL

    def set_released(self, reason: str, source_stamp_ns: int | None = None) -> None:
        if self.watchdog.release(reason):
            self.count("watchdog_" + reason)
            self.warn(f"watchdog: {reason.replace('_', ' ')}, brakes released", key="wd")
        self.drive([0.0] * self.n, source_stamp_ns)

    def check_watchdog(self) -> None:
        """The periodic look (realtime; in lockstep the states are the watchdog's clock)."""
        wd = self.watchdog
        if wd.check_drivers():
            self.count("driver_status_timeouts")
            self.warn("brake driver status frames stopped: " + ", ".join(f"brake {i}" for i in wd.lost), key="driver")
            self.set_released("driver_lost")
            self.publish_brake_status()
        if wd.released:
            if self.driver.boards and wd.commanded:
                self.drive([0.0] * self.n, None)  # the drivers keep hearing 'zero', at the watchdog's rate
            return
        reason = wd.check()
        if reason:
            self.set_released(reason)
            self.publish_brake_status()

    def publish_brake_status(self) -> None:
        wd = self.watchdog
        measured = self.measured if self.driver.measures_current else self.current
        self.publish("brake_status", BrakeStatus.make(current_A=list(measured), fault=list(self.fault), watchdog=wd.reason,
                                                      released=wd.released, command_age_s=min(wd.command_age_s(), 1e9)))

    def teardown(self) -> None:
        if not hasattr(self, "driver"):
            return  # setup stopped before a driver opened: nothing was driven
        self.drive([0.0] * self.n, None)  # zero current on the way out
        self.driver.close()


NODE = Brake
