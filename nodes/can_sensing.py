"""CAN sensing: joint boards' encoder and torque frames to ``joint_state``.

Reads the frames of the DBC (``passive_haptics.can``) from any python-can bus
(SocketCAN ``can0`` on the lab machine; python-can-remote over the ``virtual``
interface without hardware), turns encoder counts into angles, estimates the
velocities as the board's firmware would (finite difference + first-order
low-pass, ``passive_haptics.device.VelocityEstimator``), and publishes one
``joint_state`` per cycle: when every joint's encoder and torque frames of the
cycle are in. A joint whose frames stop (``frame_timeout_s``) or arrive with a
bad rolling counter is marked invalid, so nothing downstream acts on it.
Unknown IDs, wrong DLCs and error frames are counted and survived. This node
sees every frame on the bus, so it also records the raw traffic
(``record_file``, .blf or .asc) with python-can's writers.
"""

from __future__ import annotations

import math
import os
import time

from passive_haptics.can import EncoderStatus, TorqueStatus, close_bus

# status bits that make a reading meaningless: the joint is invalid while they are set
BAD_ENCODER = EncoderStatus.SIGNAL_LOST | EncoderStatus.COUNT_ERROR
BAD_TORQUE = TorqueStatus.SENSOR_FAULT
from passive_haptics.device import DeviceParams, VelocityEstimator
from passive_haptics.graph.node import Node, Param, ParameterError, Pub
from passive_haptics.messages import JointState

# The bus parameters every CAN node declares (the launch file sets them globally).
CAN_PARAMS = {
    "can_interface": Param(str, "remote", doc="python-can interface: socketcan, remote (python-can-remote), virtual, pcan, ..."),
    "can_channel": Param(str, "ws://127.0.0.1:54701/", doc="python-can channel: can0, or ws://127.0.0.1:PORT/ for remote"),
    "can_bitrate": Param(int, 1_000_000, unit="bit/s", doc="bus bitrate", minimum=10_000),
    "dbc_file": Param(str, "", doc="DBC of the boards ('' = the packaged passive_haptics/can/device.dbc)"),
    "can_connect_timeout_s": Param(float, 10.0, unit="s", doc="keep trying to open the bus this long (a server may still be starting)", minimum=0.0),
}


def connect_bus(node: Node):
    """Open the node's CAN bus from its parameters, retrying until can_connect_timeout_s."""
    from passive_haptics.can import open_bus

    p = node.params
    end = time.monotonic() + p.can_connect_timeout_s
    while True:
        try:
            return open_bus(p.can_interface, p.can_channel, p.can_bitrate)
        except Exception as exc:  # python-can raises several types; the last one is reported
            if time.monotonic() >= end:
                raise RuntimeError(f"{node.name}: cannot open CAN bus interface={p.can_interface} channel={p.can_channel}: {exc}") from None
            time.sleep(0.05)


SOFTWARE_BUSES = ("remote", "virtual")  # python-can-remote, python-can's in-process bus


def check_lockstep_bus(p) -> None:
    """Lockstep is a clock of emulated devices: on a hardware bus it would switch off the wall-clock timeouts
    that guard the real one."""
    if getattr(p, "clock", "realtime") == "lockstep" and getattr(p, "output", "can") == "can" \
            and p.can_interface not in SOFTWARE_BUSES:
        raise ParameterError("clock", f"lockstep runs only with an emulated device on a software bus "
                             f"({', '.join(SOFTWARE_BUSES)}), not on {p.can_interface!r}: a real device runs on "
                             f"clock=realtime")


def make_codec(node: Node, joints: int):
    from passive_haptics.can import DeviceCodec

    return DeviceCodec(node.params.dbc_file or None, joints=joints)


class CanSensing(Node):
    description = "Encoder and torque-sensor CAN frames to joint_state; invalid joints on timeouts and bad counters."
    publishes = {"joint_state": Pub(JointState, "one per complete cycle of frames, and invalid samples while frames are missing")}
    parameters = {
        **CAN_PARAMS,
        "joints": Param(int, 2, doc="number of joints", minimum=1, maximum=8),
        "device": Param(dict, {}, doc="the device's constants (DeviceParams fields); counts_per_rev and velocity_cutoff_Hz are read from it"),
        "rate_hz": Param(float, 1000.0, unit="Hz", doc="the boards' frame rate", minimum=1.0),
        "frame_timeout_s": Param(float, 0.005, unit="s", doc="a joint without frames for this long is invalid "
                                                             "(lockstep: this long after a brake command)", minimum=0.0),
        "clock": Param(str, "realtime", doc="the device's clock; in lockstep the boards answer the brake frames, and "
                                            "the frame timeout counts from the newest of them", choices=("realtime", "lockstep")),
        "lockstep_frame_timeout_s": Param(float, 0.5, unit="s", doc="lockstep: the least frame timeout (an emulated "
                                                                    "board's answer to a command may stall this long)", minimum=0.0),
        "record_file": Param(str, "can.blf", doc="raw CAN traffic, relative to the run directory (.blf or .asc; '' = none)"),
    }

    @classmethod
    def check_params(cls, p) -> None:
        check_lockstep_bus(p)

    def setup(self) -> None:
        from passive_haptics.can import BusReceiver, FrameError, FrameRecorder, counter_ok

        self._FrameError, self._counter_ok = FrameError, counter_ok
        p = self.params
        self.n = p.joints
        self.codec = make_codec(self, self.n)
        self.bus = connect_bus(self)
        self.recorder = FrameRecorder(os.path.join(self.run_dir, p.record_file)) if p.record_file else None
        # the same constants as the simulated device's sensing, from the same table
        dev = DeviceParams(link_lengths_m=[1.0] * self.n, q0_rad=[0.0] * self.n,
                           **{k: v for k, v in p.device.items() if k in ("counts_per_rev", "velocity_cutoff_Hz")})
        self.scale = 2 * math.pi / dev.counts_per_rev
        self.period = 1.0 / p.rate_hz
        self.estimator = VelocityEstimator(self.n, dev.velocity_cutoff_Hz)
        self.primed = False
        self.counts = [None] * self.n
        self.enc_counter = [None] * self.n
        self.tau = [0.0] * self.n
        self.tau_counter = [None] * self.n
        self.new_cycle()
        self.bad_status = [False] * self.n  # the encoder board flags its reading as meaningless
        self.bad_torque = [False] * self.n  # the torque sensor flags its reading as meaningless
        self.last_frame = [0.0] * self.n  # newest encoder frame per joint (monotonic s)
        self.last_torque = [0.0] * self.n  # newest torque frame per joint
        self.timed_out = False
        self.gap = False
        self.lockstep = p.clock == "lockstep"
        self.last_command_frame = 0.0  # newest BRAKE_CMD frame seen on the bus (monotonic s)
        self.rx = BusReceiver(self.bus)  # a poll descriptor on every interface
        self.add_reader(self.rx, self.read)
        self.add_timer(p.frame_timeout_s / 2 if p.frame_timeout_s > 0 else 0.001, self.check_timeouts)
        if self.recorder is not None:
            self.add_timer(0.5, self.recorder.flush, gated=False)  # a killed run keeps its CAN record

    def read(self) -> None:
        for msg in self.rx.drain():
            if self.recorder is not None:
                self.recorder.write(msg)
            try:
                d = self.codec.decode(msg)
            except self._FrameError as exc:
                self.count(exc.reason)
                continue
            if d is None:
                self.count("unknown_id")
                continue
            i = d.index
            now = time.monotonic()
            if d.kind == "brake_command":
                self.last_command_frame = now  # lockstep: the boards answer these
                continue
            if d.kind not in ("encoder", "torque") or i >= self.n:
                continue
            prev = self.enc_counter[i] if d.kind == "encoder" else self.tau_counter[i]
            if prev is not None and d.counter == prev:
                # the same sample again (a frozen board repeats its frame): nothing new, nothing used; the
                # joint's cycles stay incomplete, so its states are invalid until it moves on
                self.count("bad_counter")
                self.count("repeated_frames")
                continue
            if not self.join_cycle(d.counter):
                self.count("late_frames")  # a frame of a cycle already given up: its values are not used
                continue
            if not self._counter_ok(prev, d.counter):
                # samples lost in between (how many, a 4-bit counter cannot tell): this cycle is not acted
                # on and the velocity estimate restarts from it, never differencing across the loss
                self.count("bad_counter")
                self.gap = True
            if d.kind == "encoder":
                self.enc_counter[i] = d.counter
                self.counts[i] = d.values["counts"]
                enc_bad = bool(int(d.values.get("status", 0)) & BAD_ENCODER)
                if enc_bad:
                    self.count("encoder_status_faults")
                self.bad_status[i] = enc_bad
                self.fresh_enc[i] = True
                self.last_frame[i] = now
            else:
                self.tau_counter[i] = d.counter
                self.tau[i] = float(d.values["tau_h"])
                self.fresh_tau[i] = True
                self.last_torque[i] = now
                tau_bad = bool(int(d.values.get("status", 0)) & BAD_TORQUE)
                if tau_bad:
                    self.count("torque_status_faults")
                self.bad_torque[i] = tau_bad
            if all(self.fresh_enc) and all(self.fresh_tau):
                self.publish_cycle()

    def join_cycle(self, counter: int) -> bool:
        """Place a new sample's frame in the cycle being assembled; False for a frame older than it.

        The joint board stamps every frame of one sample with the same counter, so a cycle is the frames
        of one counter value. A frame of a newer cycle ends the one being assembled: a frame of it was
        lost, and publishing it once the missing signal came in the next sample would pair one joint's
        sample with the others' previous one, one tick late, for good. The unfinished cycle is published
        invalid instead and assembly restarts from the newer frame."""
        if self.cycle is None or counter == self.cycle:
            self.cycle = counter
            return True
        if (counter - self.cycle) % 16 >= 8:
            return False
        if self.primed:  # (before the first cycle, joining the bus mid-sample is no loss)
            self.count("incomplete_cycles")
            self.gap = True  # a sample is missing: the next cycle is not differenced against an older one
            self.publish_invalid()
        self.new_cycle(counter)
        return True

    def new_cycle(self, counter: int | None = None) -> None:
        """Start assembling the cycle of ``counter`` (None: of the next frame to come); ``self.cycle`` is the
        counter of the cycle being assembled."""
        self.fresh_enc = [False] * self.n
        self.fresh_tau = [False] * self.n
        self.cycle = counter

    def publish_cycle(self) -> None:
        q = [c * self.scale for c in self.counts]
        valid = [not (s or t) for s, t in zip(self.bad_status, self.bad_torque)]
        if self.primed and not self.gap:
            qdot = list(self.estimator.update(q, self.period))  # consecutive samples: one period apart
        else:
            # the first cycle, or the first after lost samples: the estimator restarts from it, and after
            # a loss the cycle is not acted on
            self.estimator.reset(q, [0.0] * self.n)
            qdot = [0.0] * self.n
            if self.gap:
                valid = [False] * self.n
            self.primed, self.gap = True, False
        self.new_cycle()
        self.timed_out = False
        self.publish("joint_state", JointState.make(q_rad=q, qdot_rad_s=qdot, tau_h_N_m=list(self.tau), valid=valid))

    def publish_invalid(self) -> None:
        """An all-invalid sample, so the planner releases at once rather than waiting for staleness."""
        q = [(c or 0) * self.scale for c in self.counts]
        self.publish("joint_state", JointState.make(q_rad=q, qdot_rad_s=[0.0] * self.n, tau_h_N_m=[0.0] * self.n,
                                                    valid=[False] * self.n))

    def check_timeouts(self) -> None:
        now = time.monotonic()
        timeout = self.params.frame_timeout_s
        if self.lockstep:
            # the boards answer the brake frames: a joint is late when a command went out after its last
            # frame and no frame followed within the timeout (the graph's own computing time does not count,
            # and the emulating board is a process of a possibly loaded machine)
            timeout = max(timeout, self.params.lockstep_frame_timeout_s)
            cmd = self.last_command_frame
            late = [cmd > min(e, t) and now - cmd > timeout for e, t in zip(self.last_frame, self.last_torque)]
        else:
            late = [now - max(0.0, min(e, t)) > timeout  # encoder or torque frames stopped
                    for e, t in zip(self.last_frame, self.last_torque)]
        if not any(late) or not self.primed:
            return
        if not self.timed_out:
            self.count("frame_timeouts")
            self.warn("joint frames missing: " + ", ".join(f"joint {i}" for i, x in enumerate(late) if x) + "; marking invalid", key="timeout")
        self.timed_out = True
        self.gap = True  # the velocity estimate must not difference across the outage
        self.publish_invalid()  # after an outage nothing is trusted
        self.new_cycle()  # nor a cycle begun before it

    def teardown(self) -> None:
        if self.recorder is not None:
            self.recorder.close()
        self.rx.close()
        close_bus(self.bus)


NODE = CanSensing
