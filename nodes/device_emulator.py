"""Device emulator: plays the device's CAN boards on a bus, with the physics of the simulated device.

The joint board sends ``ENCODER_i`` and ``TORQUE_i`` frames every tick, the
brake driver board reacts to ``BRAKE_CMD_i`` frames (held until the next, as a
driver does; one with a bad rolling counter releases that brake and is reported
at once with ``BAD_COUNTER``, as the driver releases on any fault it flags) and
reports ``BRAKE_STATUS_i`` at 100 Hz; both send heartbeats
at 10 Hz. The physics, sensors and scripted hand are ``SimDevice``, the same
code as ``sim_device`` (its parameters are the same). Like ``sim_device`` it
publishes ``device_truth`` and ``events`` for analysis.

The graph's clock paces the ticks (``Node.clock.pacer``): on the realtime
clock at ``rate_hz``; on the lockstep clock a tick's frames go out and the next
tick comes once one brake command per brake came back (or after the clock's
``lockstep_timeout_s``); a silent tick (no frames sent, so nothing answers it)
lasts one period of wall-clock time, so the host's frame timeouts see the
silence as they would on the device.

Fault injection (``faults`` table), for testing that the host detects them:
``drop_rate`` (fraction of sensor frames not sent, seeded), ``stuck_joint`` and
``stuck_at_s`` (from then on that joint's encoder frame repeats verbatim: a
frozen board), ``bad_counter_joint`` and ``bad_counter_at_s`` (one encoder frame
whose counter skips a value; the next frames count on as before), ``silence_at_s`` and ``silence_for_s`` (no sensor frames at all).
"""

from __future__ import annotations

import numpy as np

from passive_haptics.can import BrakeFault, BusReceiver, close_bus, counter_ok, next_counter
from passive_haptics.can.bus import open_bus
from passive_haptics.can.host import SOFTWARE_BUSES, connect_bus, make_codec, stop_on_bus_loss
from passive_haptics.can.remote_server import serve_bus
from passive_haptics.graph.node import Node, ParameterError, Pub, param
from passive_haptics.messages import DeviceTruth, Event
from passive_haptics.parameters import (CanBusParams, SimDeviceParams, ExperimentEvents, build_device, check_sim_device,
                                        require_fixed_cvt, resolve_design, truth_message)

FAULT_KEYS = {"drop_rate", "stuck_joint", "stuck_at_s", "bad_counter_joint", "bad_counter_at_s", "silence_at_s", "silence_for_s"}


class DeviceEmulator(Node):
    description = "Plays the encoder, torque and brake-driver boards on a CAN bus, with the sim_device physics."
    in_process = False  # a CAN bus of its own
    composable = False
    separate_because = "it plays the device's boards, apart from the host (as the real boards are)"
    publishes = {
        "device_truth": Pub(DeviceTruth, "true state per tick"),
        "events": Pub(Event, "experiment_start, phase changes of the hand's script, experiment_stop"),
    }

    class Params(CanBusParams, SimDeviceParams):
        serve_bus: bool = param(False, doc="serve the emulated bus at can_channel (ws://127.0.0.1:PORT/) from this "
                                           "process: python-can-remote over an in-process virtual bus with the boards on "
                                           "it (false: join a bus server at can_channel as one client)")
        faults: dict = param({}, doc="fault injection: drop_rate, stuck_joint/stuck_at_s, bad_counter_joint/bad_counter_at_s, "
                                           "silence_at_s/silence_for_s (s of simulated time)")

    params: Params

    @classmethod
    def check_params(cls, p) -> None:
        if p.serve_bus and p.can_interface != "remote":
            raise ParameterError("serve_bus", f"the emulator serves a python-can-remote bus (can_interface = 'remote'), "
                                 f"not {p.can_interface!r}")
        if p.can_interface not in SOFTWARE_BUSES:
            # on a hardware bus its fake encoder and torque frames would reach the real device's host and boards
            raise ParameterError("can_interface", f"the device emulator runs only on a software bus "
                                 f"({', '.join(SOFTWARE_BUSES)}), not on {p.can_interface!r}; on the real device "
                                 f"launch with emulator=false")
        check_sim_device(p)
        require_fixed_cvt(p)
        unknown = set(p.faults) - FAULT_KEYS
        if unknown:
            raise ParameterError("faults", f"unknown key {sorted(unknown)[0]!r} (known: {', '.join(sorted(FAULT_KEYS))})")
        for k, v in p.faults.items():
            if type(v) not in (int, float) or v < 0:
                raise ParameterError("faults", f"{k} must be a number ≥ 0, got {v!r}")

    def setup(self) -> None:
        self.sim = build_device(self.params)
        self.cvt_ratio = resolve_design(self.params).cvt_ratio or 0.0  # fixed on CAN (require_fixed_cvt)
        self.n = self.sim.n
        self.codec = make_codec(self.params, self.n)
        if self.params.serve_bus:
            self.server = serve_bus(self.params.can_channel)
            self.bus = open_bus("virtual", self.server.virtual_channel, can_filters=self.codec.filters("brake_command"))
        else:
            self.server = None
            self.bus = connect_bus(self.params, self.name, self.codec.filters("brake_command"),  # a driver board hears its commands
                                   on_lost=stop_on_bus_loss(self, "the emulated boards are gone with it"))
        self.dt = self.clock.period_s
        self.pacer = self.clock.pacer(self.advance)
        self.rng = np.random.default_rng(self.params.seed + 7919)
        self.enc_counter = [0] * self.n
        self.tau_counter = [0] * self.n
        self.status_counter = [0] * self.n
        self.hb_counter = [0, 0]
        self.current = [0.0] * self.n
        self.enable = [False] * self.n
        self.last_command_t = [0.0] * self.n  # simulated time of each brake's last BRAKE_CMD
        self.timed_out = [False] * self.n
        self.cmd_counter: list[int | None] = [None] * self.n  # the driver board checks the host's rolling counters
        self.cmd_counter_fault = [False] * self.n
        self.stuck_frame = None
        self.bad_counter_done = False
        self.rx = BusReceiver(self.bus)  # a poll descriptor on every interface
        self.add_reader(self.rx, self.read)

    def on_start(self) -> None:
        self.events = ExperimentEvents(self, self.sim, f"clock={self.clock.name} (CAN emulator)")
        self.send_sample()
        self.pacer.start()
        self.add_timer(0.01, self.send_status)
        self.add_timer(0.1, self.send_heartbeats)

    # -- the brake driver board ------------------------------------------
    def read(self) -> None:
        for msg in self.rx.drain():
            try:
                d = self.codec.decode(msg)
            except Exception:
                self.count("bad_frames")
                continue
            if d is None or d.kind != "brake_command" or d.index >= self.n:
                continue
            i = d.index
            bad = not counter_ok(self.cmd_counter[i], d.counter)
            self.cmd_counter[i] = d.counter
            if bad:  # a driver releases on any fault it flags, and reports it at once
                self.count("bad_command_counters")
                self.cmd_counter_fault[i] = True
                self.current[i], self.enable[i] = 0.0, False
                self.send_status_of(i)
            else:
                self.current[i] = float(d.values["current"])
                self.enable[i] = bool(d.values["enable"])
            self.sim.command(self.current, self.enable)
            self.last_command_t[d.index] = self.sim.t_s
            self.pacer.answered(d.index)  # one command per brake ends the tick

    def send_status(self) -> None:
        for i in range(self.n):
            self.send_status_of(i)

    def send_status_of(self, i: int) -> None:
        fault = int(BrakeFault.COMMAND_TIMEOUT) if self.timed_out[i] else 0
        if self.cmd_counter_fault[i]:
            fault |= int(BrakeFault.BAD_COUNTER)
            self.cmd_counter_fault[i] = False
        current_A = self.sim.state().brake_current_A[i]
        self.bus.send(self.codec.brake_status_frame(i, current_A, fault, self.status_counter[i]))
        self.status_counter[i] = next_counter(self.status_counter[i])

    def send_heartbeats(self) -> None:
        for board in (0, 1):
            self.bus.send(self.codec.heartbeat_frame(board, 1, self.hb_counter[board]))
            self.hb_counter[board] = next_counter(self.hb_counter[board])

    # -- the tick --------------------------------------------------------
    def advance(self) -> None:
        if self.events.stop():
            self.request_stop()
            return
        for i in range(self.n):  # the driver board's own command timeout: a dead host cannot leave a brake on
            late = self.sim.t_s - self.last_command_t[i] > self.params.driver_timeout_s
            if late and not self.timed_out[i] and self.current[i] > 0:
                self.count("driver_timeouts")
                self.current[i], self.enable[i] = 0.0, False
                self.sim.command(self.current, self.enable)
            self.timed_out[i] = late
        self.sim.step(self.dt)
        self.send_sample()

    # -- the joint board -------------------------------------------------
    def send_sample(self) -> None:
        f = self.params.faults
        s = self.sim.state()
        m = self.sim.measurement
        t = s.t_s
        silent = "silence_at_s" in f and f["silence_at_s"] <= t < f["silence_at_s"] + f.get("silence_for_s", 1e9)
        for i in range(self.n):
            if silent:  # the board samples on, only its frames do not reach the bus
                self.enc_counter[i] = next_counter(self.enc_counter[i])
                self.tau_counter[i] = next_counter(self.tau_counter[i])
                continue
            enc = self.codec.encoder_frame(i, self.sim.encoders[i].counts(s.q_rad[i]), self.enc_counter[i])
            if "stuck_joint" in f and int(f["stuck_joint"]) == i and t >= f.get("stuck_at_s", 0.0):
                self.stuck_frame = self.stuck_frame or enc
                enc = self.stuck_frame  # a frozen board repeats its last frame
            if ("bad_counter_joint" in f and int(f["bad_counter_joint"]) == i and not self.bad_counter_done
                    and t >= f.get("bad_counter_at_s", 0.0)):
                glitch = next_counter(self.enc_counter[i])  # one frame carries the value after its own
                enc = self.codec.encoder_frame(i, self.sim.encoders[i].counts(s.q_rad[i]), glitch)
                self.bad_counter_done = True
                self.count("injected_bad_counters")
            tau = self.codec.torque_frame(i, m.tau_h_N_m[i], self.tau_counter[i])
            self.enc_counter[i] = next_counter(self.enc_counter[i])
            self.tau_counter[i] = next_counter(self.tau_counter[i])
            for frame in (enc, tau):
                if f.get("drop_rate", 0.0) and self.rng.random() < f["drop_rate"]:
                    self.count("injected_drops")
                    continue
                self.bus.send(frame)
        if silent:
            self.count("injected_silent_ticks")
        self.publish("device_truth", truth_message(s, self.cvt_ratio))
        self.events.sample(t)
        # nothing sent, nothing comes back: a silent tick awaits no answer and lasts one period
        self.pacer.wait_for(() if silent else range(self.n))

    def teardown(self) -> None:
        self.rx.close()
        close_bus(self.bus)
        if self.server is not None:
            self.server.stop()


NODE = DeviceEmulator
