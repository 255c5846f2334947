"""CAN sensing: joint boards' encoder and torque frames to ``joint_state``.

Reads the frames of the DBC (``passive_haptics.can``) from any python-can bus
(SocketCAN ``can0`` on the lab machine; python-can-remote over the ``virtual``
interface without hardware) and publishes one ``joint_state`` per cycle of
frames, assembled by ``passive_haptics.can.cycle`` (counters, lost, repeated
and late frames, the velocity estimate). A joint whose frames stop
(``frame_timeout_s`` of device time; on the lockstep clock device time stands
still while the boards wait for the brake frames, so a late frame is the
machine's load and no timeout runs: a silence is caught by the frames'
counters) is marked invalid, so nothing
downstream acts on it. Unknown IDs, wrong DLCs and error frames are counted and
survived. This node sees every frame on the bus, so it also records the raw
traffic (``record_file``, .blf or .asc) with python-can's writers.
"""

from __future__ import annotations

import math
import os

from passive_haptics.can import BusReceiver, FrameError, FrameRecorder, close_bus
from passive_haptics.can.cycle import CycleAssembler
from passive_haptics.can.host import require_software_bus, connect_bus, make_codec, stop_on_bus_loss
from passive_haptics.device import DeviceParams
from passive_haptics.graph.node import Node, Pub, param
from passive_haptics.messages import JointState
from passive_haptics.parameters import CanBusParams, DesignParams, brake_count, require_fixed_cvt


class CanSensing(Node):
    description = "Encoder and torque-sensor CAN frames to joint_state; invalid joints on timeouts and bad counters."
    in_process = False  # a CAN bus of its own
    publishes = {"joint_state": Pub(JointState, "one per complete cycle of frames, and invalid samples while frames are missing")}

    class Params(CanBusParams, DesignParams):
        joints: int = param(0, doc="number of encoders (0: the design's, one per brake; else it must agree with it)", minimum=0, maximum=8)
        device: dict = param({}, doc="the device's constants (DeviceParams fields); counts_per_rev and velocity_cutoff_Hz are read from it")
        frame_timeout_s: float = param(0.005, unit="s", doc="a joint without frames for this long is invalid "
                                                                   "(device time)", minimum=0.0)
        record_file: str = param("can.blf", doc="raw CAN traffic, relative to the run directory (.blf or .asc; '' = none)")

    params: Params

    @classmethod
    def check_params(cls, p) -> None:
        brake_count(p)
        require_fixed_cvt(p)

    @classmethod
    def check_clock(cls, p, clock) -> None:
        require_software_bus(clock, p.can_interface)

    def setup(self) -> None:
        p = self.params
        self.n = brake_count(p)
        self.codec = make_codec(p, self.n)
        self.bus = connect_bus(p, self.name, on_lost=stop_on_bus_loss(self, "no joint frames: the brake node releases on stale states"))
        self.recorder = FrameRecorder(os.path.join(self.run_dir, p.record_file)) if p.record_file else None
        # the same constants as the simulated device's sensing, from the same table
        dev = DeviceParams(link_lengths_m=[1.0] * self.n, q0_rad=[0.0] * self.n,
                           **{k: v for k, v in p.device.items() if k in ("counts_per_rev", "velocity_cutoff_Hz")})
        self.cycles = CycleAssembler(self.n, 2 * math.pi / dev.counts_per_rev, self.clock.period_s,
                                     dev.velocity_cutoff_Hz, count=self.count)
        # per joint, its encoder's and its torque sensor's frames: due frame_timeout_s after the last
        self.frames_due = {(kind, i): self.clock.deadline(p.frame_timeout_s) for kind in ("encoder", "torque") for i in range(self.n)}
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
            except FrameError as exc:
                self.count(exc.reason)
                continue
            if d is None:
                self.count("unknown_id")
                continue
            if d.kind == "brake_command":
                continue
            if d.kind not in ("encoder", "torque") or d.index >= self.n:
                continue
            used, samples = self.cycles.frame(d.kind, d.index, d.counter, d.values)
            if used:
                self.frames_due[d.kind, d.index].restart()
            for s in samples:
                self.publish_sample(s)

    def publish_sample(self, s) -> None:
        self.publish("joint_state", JointState.make(q_rad=s.q_rad, qdot_rad_s=s.qdot_rad_s, tau_h_N_m=s.tau_h_N_m, valid=s.valid))

    def check_timeouts(self) -> None:
        late = sorted({i for (_, i), due in self.frames_due.items() if due.expired()})
        if not late:
            return
        first = not self.cycles.timed_out
        sample = self.cycles.frames_missing()
        if sample is None:
            return  # before the first cycle nothing is missing yet
        if first:
            self.warn("joint frames missing: " + ", ".join(f"joint {i}" for i in late) + "; marking invalid", key="timeout")
        self.publish_sample(sample)

    def teardown(self) -> None:
        if self.recorder is not None:
            self.recorder.close()
        self.rx.close()
        close_bus(self.bus)


NODE = CanSensing
