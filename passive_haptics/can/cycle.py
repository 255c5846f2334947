"""CAN cycle assembly: the joint boards' frames of one sample counter to one joint state.

The joint board stamps every frame of one sample (``ENCODER_i``, ``TORQUE_i``)
with the same 4-bit rolling counter, so a cycle is the frames of one counter
value; a state is published when every joint's encoder and torque frame of the
cycle are in. The rules, so that a state never pairs one joint's sample with
another's and a velocity is never differenced across lost samples:

- a frame of a newer cycle ends the one being assembled (a frame of it was
  lost): that cycle is published invalid and assembly restarts from the newer
  frame, so the next cycle is on time rather than one tick late for good;
- a frame of an older cycle (one given up) is late: counted, not used;
- a frame repeating its signal's last counter (a frozen board) is dropped
  unused: its joint's cycles stay incomplete, so its states are invalid;
- a counter that skipped values (samples lost in between; how many, a 4-bit
  counter cannot tell) makes its cycle invalid and restarts the velocity
  estimate from it, as does any cycle after an incomplete one or a timeout;
- a board status bit that makes a reading meaningless makes the joint invalid.

Velocities are estimated as the board's firmware would (finite difference +
first-order low-pass, ``passive_haptics.device.VelocityEstimator``).
Pure: frames in, :class:`Sample` values out; the node publishes them.
"""

from __future__ import annotations

from collections import Counter
from typing import Callable, NamedTuple

from passive_haptics.can.codec import COUNTER_MODULO, EncoderStatus, TorqueStatus, counter_ok
from passive_haptics.device import VelocityEstimator

# status bits that make a reading meaningless: the joint is invalid while they are set
BAD_ENCODER = EncoderStatus.SIGNAL_LOST | EncoderStatus.COUNT_ERROR
BAD_TORQUE = TorqueStatus.SENSOR_FAULT


class Sample(NamedTuple):
    """One joint state's values."""

    q_rad: list[float]
    qdot_rad_s: list[float]
    tau_h_N_m: list[float]
    valid: list[bool]


class CycleAssembler:
    """Frames of ``joints`` joints to samples. ``count(name)`` counts what happens (default: ``self.counts``).

    Counters: ``bad_counter``, ``repeated_frames``, ``late_frames``, ``incomplete_cycles``,
    ``encoder_status_faults``, ``torque_status_faults``, ``frame_timeouts``.
    """

    def __init__(self, joints: int, rad_per_count: float, period_s: float, velocity_cutoff_Hz: float,
                 count: Callable[[str], None] | None = None):
        self.n = n = joints
        self.rad_per_count = rad_per_count
        self.period_s = period_s
        self.counts: Counter = Counter()
        self.count = count or (lambda name: self.counts.update([name]))
        self.estimator = VelocityEstimator(n, velocity_cutoff_Hz)
        self.primed = False  # a first complete cycle came
        self.gap = False  # samples were lost since the last published cycle: the next is not differenced
        self.timed_out = False  # frames missing (frames_missing) and no complete cycle since
        self.ticks = [None] * n  # encoder counts per joint
        self.tau = [0.0] * n
        self.enc_counter: list[int | None] = [None] * n
        self.tau_counter: list[int | None] = [None] * n
        self.bad_encoder = [False] * n  # the encoder board flags its reading as meaningless
        self.bad_torque = [False] * n  # the torque sensor flags its reading as meaningless
        self.new_cycle()

    def new_cycle(self, counter: int | None = None) -> None:
        """Start assembling the cycle of ``counter`` (None: of the next frame to come)."""
        self.fresh_enc = [False] * self.n
        self.fresh_tau = [False] * self.n
        self.cycle = counter

    def frame(self, kind: str, joint: int, counter: int, values: dict) -> tuple[bool, list[Sample]]:
        """An ``encoder`` (values: counts, status) or ``torque`` (tau_h, status) frame of ``joint``.

        (used, samples): whether its values were taken (not a repeat, not late), and the samples to
        publish now, in order: an unfinished cycle it ended (invalid), the cycle it completed.
        """
        i = joint
        prev = self.enc_counter[i] if kind == "encoder" else self.tau_counter[i]
        if prev is not None and counter == prev:
            self.count("bad_counter")
            self.count("repeated_frames")  # the same sample again: nothing new, nothing used
            return False, []
        out: list[Sample] = []
        if not self.join_cycle(counter, out):
            self.count("late_frames")  # a frame of a cycle already given up: its values are not used
            return False, out
        if not counter_ok(prev, counter):
            self.count("bad_counter")  # samples lost in between: not acted on, the estimate restarts
            self.gap = True
        status = int(values.get("status", 0))
        if kind == "encoder":
            self.enc_counter[i] = counter
            self.ticks[i] = values["counts"]
            self.bad_encoder[i] = bool(status & BAD_ENCODER)
            if self.bad_encoder[i]:
                self.count("encoder_status_faults")
            self.fresh_enc[i] = True
        else:
            self.tau_counter[i] = counter
            self.tau[i] = float(values["tau_h"])
            self.fresh_tau[i] = True
            self.bad_torque[i] = bool(status & BAD_TORQUE)
            if self.bad_torque[i]:
                self.count("torque_status_faults")
        if all(self.fresh_enc) and all(self.fresh_tau):
            out.append(self.complete())
        return True, out

    def join_cycle(self, counter: int, out: list) -> bool:
        """Place a new sample's frame in the cycle being assembled; False for a frame older than it. A frame
        of a newer cycle ends the one being assembled: its invalid sample goes to ``out``."""
        if self.cycle is None or counter == self.cycle:
            self.cycle = counter
            return True
        if (counter - self.cycle) % COUNTER_MODULO >= COUNTER_MODULO // 2:
            return False
        if self.primed:  # (before the first cycle, joining the bus mid-sample is no loss)
            self.count("incomplete_cycles")
            self.gap = True
            out.append(self.invalid())
        self.new_cycle(counter)
        return True

    def complete(self) -> Sample:
        """The sample of the complete cycle being assembled."""
        q = [c * self.rad_per_count for c in self.ticks]
        valid = [not (e or t) for e, t in zip(self.bad_encoder, self.bad_torque)]
        if self.primed and not self.gap:
            qdot = list(self.estimator.update(q, self.period_s))  # consecutive samples: one period apart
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
        return Sample(q, qdot, list(self.tau), valid)

    def invalid(self) -> Sample:
        """An all-invalid sample at the newest angles, so the planner releases at once rather than waiting for staleness."""
        q = [(c or 0) * self.rad_per_count for c in self.ticks]
        return Sample(q, [0.0] * self.n, [0.0] * self.n, [False] * self.n)

    def frames_missing(self) -> Sample | None:
        """Some joint's frames stopped (the node's frame deadline): after an outage nothing is trusted, neither
        the velocity estimate nor a cycle begun before it. The invalid sample to publish (None before the first cycle)."""
        if not self.primed:
            return None
        if not self.timed_out:
            self.count("frame_timeouts")
        self.timed_out = True
        self.gap = True
        self.new_cycle()
        return self.invalid()
