"""Brake actuation: torque commands to driver currents, limits, and the watchdog.

Output ``sim``: the currents go out on the ``brake_drive`` topic (to
``sim_device``). Output ``can``: also as ``BRAKE_CMD_i`` frames (current,
enable, rolling counter) on the CAN bus, one set per command, with a host
heartbeat at 10 Hz; the drivers' ``BRAKE_STATUS_i`` frames give the measured
current and fault bits in ``brake_status``. ``brake_drive`` is published in both
cases: it is the record of what was commanded, and of the sensing-to-brake latency.

Per brake_command: |τ| through the brake's calibration (gain, offset,
saturation, optional lookup table) to a current, with a magnitude limit and a
sign limit (a command with the sign of the joint velocity outside the stick
band is zeroed: brakes never add energy). The watchdog releases every brake
when no fresh command came within ``command_timeout_s`` or no fresh
joint_state within ``state_timeout_s``: a locked brake traps the user's hand,
a released one cannot hurt. Zero current on shutdown.

On the lockstep clock the device's time stands still while the graph computes,
so a wall-clock age says nothing about it (a loaded machine would release the
brakes at random and the run would not be reproducible). There the watchdog
counts the device's samples instead: more than ``command_timeout_s · rate_hz``
states (valid or not) without a command release the brakes, answering the state that
tripped it; a state cannot go stale, since no device time passes without one.
"""

from __future__ import annotations

import math
import time

import numpy as np

from passive_haptics.graph.node import Node, Param, ParameterError, Pub, Sub
from passive_haptics.messages import BrakeCommand, BrakeDrive, BrakeStatus, JointState
from passive_haptics.can import BusReceiver, FrameError, close_bus, counter_ok, next_counter
from passive_haptics.nodes.can_sensing import CAN_PARAMS, check_lockstep_bus, connect_bus, make_codec


def torque_to_current(torque_N_m, gain_N_m_A, offset_A, max_current_A, lut_torque_N_m=None, lut_current_A=None):
    """Brake calibration: current (A) for a torque magnitude (N·m).

    Linear: i = |τ| / gain + offset (the offset overcomes the brake's
    remanence), or a monotone lookup table when given; clipped to [0, max]; 0 A
    for a zero torque.
    """
    t = abs(torque_N_m)
    if t == 0.0:
        return 0.0
    if lut_torque_N_m:
        i = float(np.interp(t, lut_torque_N_m, lut_current_A))
    else:
        i = t / gain_N_m_A + offset_A
    return min(max(i, 0.0), max_current_A)


class Brake(Node):
    description = "Brake commands to driver currents with calibration, limits and a watchdog."
    publishes = {
        "brake_drive": Pub(BrakeDrive, "current set-points (simulated device)"),
        "brake_status": Pub(BrakeStatus, "currents, faults, watchdog"),
    }
    subscribes = {
        "brake_command": Sub(BrakeCommand, "from the planner"),
        "joint_state": Sub(JointState, "for the sign limit and the stale-state watchdog"),
    }
    parameters = {
        "output": Param(str, "sim", doc="where currents go: 'sim' (the brake_drive topic only) or 'can' (BRAKE_CMD frames too)",
                        choices=("sim", "can")),
        "joints": Param(int, 2, doc="number of brakes", minimum=1),
        "gain_N_m_A": Param(list, [1.0, 1.0], unit="N·m/A", doc="torque per ampere, per brake"),
        "offset_A": Param(list, [0.0, 0.0], unit="A", doc="current added to any non-zero command, per brake"),
        "max_current_A": Param(list, [2.0, 2.0], unit="A", doc="driver saturation, per brake"),
        "max_torque_N_m": Param(list, [2.0, 2.0], unit="N·m", doc="magnitude limit of a command, per brake"),
        "lut_torque_N_m": Param(list, [], unit="N·m", doc="optional calibration table: torques (increasing); one list for "
                                "every brake, or a list per brake ([] for a brake on its linear calibration)", item_kind=object),
        "lut_current_A": Param(list, [], unit="A", doc="optional calibration table: currents for lut_torque_N_m, same shape", item_kind=object),
        "stick_velocity_rad_s": Param(float, 0.02, unit="rad/s", doc="stick band δ; outside it the sign limit applies", minimum=0.0),
        "command_timeout_s": Param(float, 0.01, unit="s", doc="no command for this long releases the brakes", minimum=0.0),
        "state_timeout_s": Param(float, 0.01, unit="s", doc="no joint_state for this long releases the brakes", minimum=0.0),
        "watchdog_period_s": Param(float, 0.002, unit="s", doc="how often the watchdog looks (a release comes at most this long after the timeout)", minimum=1e-4),
        "status_rate_hz": Param(float, 50.0, unit="Hz", doc="brake_status rate", minimum=0.1),
        "driver_status_timeout_s": Param(float, 0.05, unit="s", doc="output can, realtime: a driver whose BRAKE_STATUS "
                                         "frames stop this long, or that has not reported 10 timeouts after the first "
                                         "command, is lost: brakes released until it reports (0: not watched)", minimum=0.0),
        "clock": Param(str, "realtime", doc="the device's clock; in lockstep the watchdog counts device samples "
                                             "(rate_hz) instead of wall-clock time", choices=("realtime", "lockstep")),
        "rate_hz": Param(float, 1000.0, unit="Hz", doc="the device's sample rate (lockstep: the watchdog's time base)", minimum=1.0),
        **CAN_PARAMS,
    }

    @classmethod
    def check_params(cls, p) -> None:
        n = p.joints
        for name in ("gain_N_m_A", "offset_A", "max_current_A", "max_torque_N_m"):
            if len(getattr(p, name)) != n:
                raise ParameterError(name, f"expected {n} values (joints = {n}), got {len(getattr(p, name))}")
        if any(g <= 0 for g in p.gain_N_m_A):
            raise ParameterError("gain_N_m_A", "every gain must be > 0 N·m/A")
        cls.lookup_tables(p)
        check_lockstep_bus(p)

    @staticmethod
    def lookup_tables(p) -> list[tuple[list, list]]:
        """The calibration table of each brake, (torques, currents), from the one shared or per-brake lists."""
        n = p.joints
        per_brake = any(isinstance(x, list) for x in p.lut_torque_N_m + p.lut_current_A)
        if per_brake:
            if len(p.lut_torque_N_m) != n or len(p.lut_current_A) != n or not all(
                    isinstance(x, list) for x in p.lut_torque_N_m + p.lut_current_A):
                raise ParameterError("lut_torque_N_m", f"per-brake tables need a list of {n} lists in both "
                                     f"lut_torque_N_m and lut_current_A")
            tables = list(zip(p.lut_torque_N_m, p.lut_current_A))
        else:
            tables = [(p.lut_torque_N_m, p.lut_current_A)] * n
        for i, (t, c) in enumerate(tables):
            where = f"brake {i}: " if per_brake else ""
            if not all(type(x) in (int, float) and math.isfinite(x) and x >= 0 for x in list(t) + list(c)):
                raise ParameterError("lut_torque_N_m", f"{where}torques and currents must be finite numbers ≥ 0")
            if len(t) != len(c) or any(b <= a for a, b in zip(t, t[1:])):
                raise ParameterError("lut_torque_N_m", f"{where}must increase and have as many entries as lut_current_A")
        return [([float(x) for x in t], [float(x) for x in c]) for t, c in tables]

    def setup(self) -> None:
        p = self.params
        n = self.n = p.joints
        self.tables = self.lookup_tables(p)
        self.current = [0.0] * n
        self.enable = [False] * n
        self.last_command_ns = 0
        self.last_state_ns = 0
        self.qdot = [0.0] * n
        self.watchdog = "command_timeout"  # nothing commanded yet: released
        self.released = True
        self.last_source_ns = 0
        self.lockstep = p.clock == "lockstep"
        self.states_since_command = 0  # lockstep: the watchdog's clock, in device samples
        self.add_timer(p.watchdog_period_s, self.check_watchdog, gated=False)  # from the first moment, start or not
        self.add_timer(1.0 / p.status_rate_hz, self.publish_brake_status)
        self.bus = None
        self.measured = [0.0] * n
        self.fault = [0] * n
        self.status_counter: list[int | None] = [None] * n
        self.last_status = [None] * n  # monotonic s of each driver's newest BRAKE_STATUS
        self.driver_lost = False
        self.first_command_s = 0.0
        if p.output == "can":
            self.codec = make_codec(self, n)
            self.bus = connect_bus(self)
            self.cmd_counter = [0] * n
            self.hb_counter = 0
            self.rx = BusReceiver(self.bus)  # a poll descriptor on every interface
            self.add_reader(self.rx, self.read_status)
            self.add_timer(0.1, self.send_heartbeat, gated=False)

    def on_joint_state(self, msg: dict) -> None:
        # only a valid state of this device counts as fresh: invalid samples during a sensor outage must not
        # keep the stale-state watchdog quiet, and the sign limit needs a velocity it can trust
        if self.lockstep and len(msg["qdot_rad_s"]) == self.n:
            # every sample is device time, valid or not: a planner gone silent during a sensor fault
            # must still time out
            self.states_since_command += 1
            if not self.released and self.states_since_command > self.params.command_timeout_s * self.params.rate_hz:
                self.set_released("command_timeout", msg["stamp_ns"])  # the device moved on without commands
                self.publish_brake_status()
        if len(msg["qdot_rad_s"]) == self.n and all(msg["valid"]):
            self.last_state_ns = time.monotonic_ns()
            self.qdot = msg["qdot_rad_s"]

    def on_brake_command(self, msg: dict) -> None:
        p = self.params
        if len(msg["torque_N_m"]) != self.n:
            self.warn(f"brake_command for {len(msg['torque_N_m'])} brakes, this node drives {self.n}: ignored", key="n")
            self.count("wrong_length_commands")
            return
        now = time.monotonic_ns()
        self.last_command_ns = now
        self.last_source_ns = msg["source_stamp_ns"]
        self.states_since_command = 0
        if self.driver_lost:
            self.set_released("driver_lost", msg["source_stamp_ns"])  # a driver that does not report is not trusted
            return
        if not self.lockstep and (now - self.last_state_ns > p.state_timeout_s * 1e9
                                  or now - msg["source_stamp_ns"] > p.state_timeout_s * 1e9):
            self.set_released("stale_state", msg["source_stamp_ns"])  # no fresh state, or a command from an old one
            return
        current = []
        for i, tau in enumerate(msg["torque_N_m"]):
            if tau * self.qdot[i] > 0.0 and abs(self.qdot[i]) >= p.stick_velocity_rad_s:
                self.count("sign_limited")  # would push along the motion: never
                tau = 0.0
            if abs(tau) > p.max_torque_N_m[i]:
                self.count("torque_limited")
                tau = max(-p.max_torque_N_m[i], min(p.max_torque_N_m[i], tau))
            lut_t, lut_c = self.tables[i]
            current.append(torque_to_current(tau, p.gain_N_m_A[i], p.offset_A[i], p.max_current_A[i], lut_t, lut_c))
        self.watchdog, self.released = "ok", False
        self.drive(current, msg["source_stamp_ns"])

    def drive(self, current: list, source_stamp_ns: int | None) -> None:
        self.current = current
        self.enable = [c > 0.0 for c in current]
        if self.bus is not None:
            try:
                for i, c in enumerate(current):
                    self.bus.send(self.codec.brake_command_frame(i, c, self.enable[i], self.cmd_counter[i]))
                    self.cmd_counter[i] = next_counter(self.cmd_counter[i])
            except Exception as exc:  # a full or broken bus must not kill the node that releases the brakes
                self.count("can_send_errors")
                self.warn(f"CAN send failed: {exc}", key="can_send")
        self.publish("brake_drive", BrakeDrive.make(current_A=current, enable=self.enable), source_stamp_ns=source_stamp_ns)

    def read_status(self) -> None:
        for msg in self.rx.drain():
            try:
                d = self.codec.decode(msg)
            except FrameError as exc:
                self.count("bus_" + exc.reason)  # the whole bus is seen here: counted, survived
                continue
            if d is None or d.kind != "brake_status" or d.index >= self.n:
                continue
            i = d.index
            if not counter_ok(self.status_counter[i], d.counter):
                self.count("status_bad_counter")
            self.status_counter[i] = d.counter
            self.last_status[i] = time.monotonic()
            self.measured[i] = float(d.values["current"])
            self.fault[i] = int(d.values["fault"])

    def send_heartbeat(self) -> None:
        self.bus.send(self.codec.heartbeat_frame(2, 2 if self.released and self.watchdog != "ok" else 1, self.hb_counter))
        self.hb_counter = next_counter(self.hb_counter)

    def set_released(self, reason: str, source_stamp_ns: int | None = None) -> None:
        if self.watchdog != reason:
            self.count("watchdog_" + reason)
            self.warn(f"watchdog: {reason.replace('_', ' ')}, brakes released", key="wd")
        self.watchdog, self.released = reason, True
        self.drive([0.0] * self.n, source_stamp_ns)

    def check_watchdog(self) -> None:
        if self.lockstep:
            return  # device time: counted in on_joint_state; a repeated zero would read as the next tick's answer
        self.check_drivers()
        if self.released:
            if self.bus is not None and self.last_command_ns:
                self.drive([0.0] * self.n, None)  # the drivers keep hearing 'zero', at the watchdog's rate
            return
        now = time.monotonic_ns()
        p = self.params
        if now - self.last_command_ns > p.command_timeout_s * 1e9:
            self.set_released("command_timeout")
            self.publish_brake_status()
        elif now - self.last_state_ns > p.state_timeout_s * 1e9:
            self.set_released("stale_state")
            self.publish_brake_status()

    def check_drivers(self) -> None:
        """CAN: every driver that has reported must go on reporting; one that stops may not be obeying either."""
        timeout = self.params.driver_status_timeout_s
        if self.bus is None or not timeout or not self.last_command_ns:
            return  # watched from the first command on: before it the brakes are released anyway
        now = time.monotonic()
        since = self.first_command_s = self.first_command_s or now
        # a driver is lost when its frames stop, or when it never reported within a grace period after
        # the first command (ten timeouts: a board still starting up)
        lost = [i for i, t in enumerate(self.last_status)
                if (now - t > timeout if t is not None else now - since > 10 * timeout)]
        if lost and not self.driver_lost:
            self.count("driver_status_timeouts")
            self.warn("brake driver status frames stopped: " + ", ".join(f"brake {i}" for i in lost), key="driver")
            self.driver_lost = True
            self.set_released("driver_lost")
            self.publish_brake_status()
        elif not lost and self.driver_lost:
            self.driver_lost = False  # reporting again: the next command applies

    def publish_brake_status(self) -> None:
        age = (time.monotonic_ns() - self.last_command_ns) / 1e9 if self.last_command_ns else 1e9
        measured = self.measured if self.bus is not None else self.current
        self.publish("brake_status", BrakeStatus.make(current_A=list(measured), fault=list(self.fault), watchdog=self.watchdog,
                                                      released=self.released, command_age_s=min(age, 1e9)))

    def teardown(self) -> None:
        self.drive([0.0] * self.n, None)  # zero current on the way out
        if self.bus is not None:
            self.rx.close()
            close_bus(self.bus)


NODE = Brake
