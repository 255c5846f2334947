"""Brake actuation: calibration from torque to driver current, its limits, and the watchdog.

:class:`BrakeCalibration`: |τ| through each brake's calibration (gain, offset,
saturation, or a lookup table) to a current, after a magnitude limit and a
sign limit (a command with the sign of the joint velocity outside the stick
band is zeroed: brakes never add energy).

:class:`Watchdog`: releases every brake when no command came within
``command_timeout_s`` or no valid state within ``state_timeout_s`` (a locked
brake traps the user's hand, a released one cannot hurt), and while a driver
board stops reporting. Its time is the node's clock
(``passive_haptics.graph.clock``, passed in): on the realtime clock wall-clock
time; on the lockstep clock the device's samples, since the device waits while
the graph computes and a wall-clock age says nothing about it (a loaded machine
would release the brakes at random). There, more than ``command_timeout_s ·
rate_hz`` states (valid or not) without a command release the brakes, and no
state is ever stale.

Pure: no I/O; the node drives the currents and publishes the reasons.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import NamedTuple, Sequence

import numpy as np

from passive_haptics.errors import KeyedError

RELEASE_REASONS = ("command_timeout", "stale_state", "future_stamp", "driver_lost", "brake_fault", "active_power")
# a driver board that has not reported this many status timeouts after the first command is lost
# (a board still starting up gets that long)
DRIVER_GRACE_TIMEOUTS = 10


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


def lookup_tables(joints: int, lut_torque_N_m: list, lut_current_A: list) -> list[tuple[list, list]]:
    """The calibration table of each brake, (torques, currents), from one shared table or a list per brake
    (``[]`` for a brake on its linear calibration). KeyedError ``lut_torque_N_m`` on a mistake."""
    n = joints
    per_brake = any(isinstance(x, list) for x in lut_torque_N_m + lut_current_A)
    if per_brake:
        if len(lut_torque_N_m) != n or len(lut_current_A) != n or not all(
                isinstance(x, list) for x in lut_torque_N_m + lut_current_A):
            raise KeyedError("lut_torque_N_m", f"per-brake tables need a list of {n} lists in both "
                             f"lut_torque_N_m and lut_current_A")
        tables = list(zip(lut_torque_N_m, lut_current_A))
    else:
        tables = [(lut_torque_N_m, lut_current_A)] * n
    for i, (t, c) in enumerate(tables):
        where = f"brake {i}: " if per_brake else ""
        if not all(type(x) in (int, float) and math.isfinite(x) and x >= 0 for x in list(t) + list(c)):
            raise KeyedError("lut_torque_N_m", f"{where}torques and currents must be finite numbers ≥ 0")
        if len(t) != len(c) or any(b <= a for a, b in zip(t, t[1:])):
            raise KeyedError("lut_torque_N_m", f"{where}must increase and have as many entries as lut_current_A")
    return [([float(x) for x in t], [float(x) for x in c]) for t, c in tables]


class Currents(NamedTuple):
    """Driver currents for one command, and how many brakes each limit changed."""

    current_A: list[float]
    sign_limited: int
    torque_limited: int
    torque_N_m: list[float]  # the signed torques the currents stand for, after both limits


@dataclass(frozen=True)
class BrakeCalibration:
    """Per brake: gain (N·m/A), offset (A), saturation (A), torque limit (N·m), lookup table; the stick band."""

    gain_N_m_A: tuple[float, ...]
    offset_A: tuple[float, ...]
    max_current_A: tuple[float, ...]
    max_torque_N_m: tuple[float, ...]
    tables: tuple[tuple[list, list], ...]
    stick_velocity_rad_s: float

    @classmethod
    def of(cls, joints: int, gain_N_m_A, offset_A, max_current_A, max_torque_N_m, lut_torque_N_m=(), lut_current_A=(),
           stick_velocity_rad_s: float = 0.0) -> "BrakeCalibration":
        """Checked: one value per brake, gains > 0, tables as :func:`lookup_tables`. KeyedError naming the argument."""
        lists = {"gain_N_m_A": gain_N_m_A, "offset_A": offset_A, "max_current_A": max_current_A, "max_torque_N_m": max_torque_N_m}
        for name, values in lists.items():
            if len(values) != joints:
                raise KeyedError(name, f"expected {joints} values (joints = {joints}), got {len(values)}")
        if any(g <= 0 for g in gain_N_m_A):
            raise KeyedError("gain_N_m_A", "every gain must be > 0 N·m/A")
        tables = lookup_tables(joints, list(lut_torque_N_m), list(lut_current_A))
        return cls(*(tuple(float(x) for x in v) for v in lists.values()), tuple(tables), float(stick_velocity_rad_s))

    @property
    def joints(self) -> int:
        return len(self.gain_N_m_A)

    def currents(self, torque_N_m: Sequence[float], qdot_rad_s: Sequence[float]) -> Currents:
        """The currents for a command: sign limit (never along the motion outside the stick band), magnitude
        limit, then each brake's calibration."""
        out, applied, sign_limited, torque_limited = [], [], 0, 0
        for i, tau in enumerate(torque_N_m):
            if tau * qdot_rad_s[i] > 0.0 and abs(qdot_rad_s[i]) >= self.stick_velocity_rad_s:
                sign_limited += 1  # would push along the motion: never
                tau = 0.0
            limit = self.max_torque_N_m[i]
            if abs(tau) > limit:
                torque_limited += 1
                tau = max(-limit, min(limit, tau))
            lut_t, lut_c = self.tables[i]
            out.append(torque_to_current(tau, self.gain_N_m_A[i], self.offset_A[i], self.max_current_A[i], lut_t, lut_c))
            applied.append(tau)
        return Currents(out, sign_limited, torque_limited, applied)


class StateRing:
    """The recent joint states by stamp: the velocity a command's sign limit must use.

    A command is computed from one state (its ``source_stamp_ns`` is that state's stamp), and the sign
    limit must judge it by that state's velocity, not by whichever state the brake read last: the state
    and the command come from two publishers in no guaranteed order (a state may overtake a command, or
    come after it). :meth:`velocity_for` says which velocity applies: the source state's; if it is not
    here (dropped, or invalid) the newest valid state no older than it (the motion as it is now, the
    truer judge of a torque held from now on); else None, when the source has not arrived yet
    (:meth:`arrived` is False: the node may wait for it) or nothing valid is as new (the node releases
    that command). Bounded to ``size`` states, oldest out first. Pure: no clock, no I/O.
    """

    def __init__(self, size: int = 64):
        if size < 1:
            raise KeyedError("size", f"a ring of at least one state, got {size}")
        self.states: deque[tuple[int, Sequence[float] | None]] = deque(maxlen=size)

    def add(self, stamp_ns: int, qdot_rad_s: Sequence[float] | None) -> None:
        """A state as it came (``qdot_rad_s`` None: an invalid state, whose velocity no limit may trust)."""
        self.states.append((stamp_ns, qdot_rad_s))

    def arrived(self, source_stamp_ns: int) -> bool:
        """A state as new as the source (or the source itself) is here."""
        return bool(self.states) and self.states[-1][0] >= source_stamp_ns

    def velocity_for(self, source_stamp_ns: int) -> Sequence[float] | None:
        """The source state's velocity, else the newest valid one no older than it, else None."""
        newest = None
        for stamp_ns, qdot in reversed(self.states):  # newest first: the source is nearly always the last
            if stamp_ns < source_stamp_ns:
                break
            if stamp_ns == source_stamp_ns and qdot is not None:
                return qdot
            if newest is None and qdot is not None:
                newest = qdot
        return newest


class Watchdog:
    """When the brakes must be released, and why, on the node's clock.

    ``reason``: "ok" while commands apply, else the release reason (one of :data:`RELEASE_REASONS`);
    ``released``. Nothing commanded yet: released for ``command_timeout``. ``drivers``: the number of
    driver boards to supervise (``driver_status_timeout_s`` 0: none), watched from the first command on.
    Each of state(), command() and check() returns the reason to release for now, or None.
    """

    def __init__(self, clock, command_timeout_s: float, state_timeout_s: float, drivers: int = 0,
                 driver_status_timeout_s: float = 0.0):
        self.clock = clock
        self.state_timeout_s = float(state_timeout_s)
        self.command_due = clock.deadline(command_timeout_s)
        self.state_ns = 0  # wall clock of the newest valid state (0: none yet)
        self.command_ns = 0  # wall clock of the newest command (0: none yet)
        self.reason = "command_timeout"
        self.released = True
        self.driver_status_timeout_s = float(driver_status_timeout_s)
        self.drivers_due = [clock.deadline(driver_status_timeout_s) for _ in range(drivers if driver_status_timeout_s else 0)]
        self.drivers_grace = clock.deadline(DRIVER_GRACE_TIMEOUTS * driver_status_timeout_s)
        self.reported = [False] * len(self.drivers_due)
        self.driver_lost = False
        self.lost: list[int] = []  # the drivers found silent by the last check
        self.latched = ""  # a reason no command clears (latch())

    @property
    def commanded(self) -> bool:
        return self.command_ns != 0

    def command_age_s(self) -> float:
        return (self.clock.now_ns() - self.command_ns) / 1e9 if self.command_ns else 1e9

    def state(self, valid: bool) -> str | None:
        """A state of this device came (valid or not: device time either way); only a valid one is fresh."""
        self.clock.on_sample()
        timed_out = not self.released and self.command_due.expired()
        if valid:
            self.state_ns = self.clock.now_ns()
        return "command_timeout" if timed_out else None

    def command(self, source_stamp_ns: int) -> str | None:
        """A command came, computed from the state stamped ``source_stamp_ns``: None when it may apply
        (then :meth:`engage`), else why not: a driver not reporting, no fresh state or a command from an old one."""
        self.command_ns = self.clock.now_ns()
        self.command_due.restart()
        if self.latched:
            return self.latched  # a brake fault holds the brakes released to the end of the run
        if self.driver_lost:
            return "driver_lost"  # a driver that does not report is not trusted
        if self.clock.is_future(source_stamp_ns):
            return "future_stamp"  # computed from no sample of this device (a forged or foreign stamp)
        if self.clock.is_stale(self.state_ns, self.state_timeout_s) or self.clock.is_stale(source_stamp_ns, self.state_timeout_s):
            return "stale_state"
        return None

    def engage(self) -> None:
        self.reason, self.released = "ok", False

    def latch(self, reason: str) -> bool:
        """Released for ``reason`` until the end of the run: every later command is refused with it."""
        self.latched = self.latched or reason
        return self.release(self.latched)

    def release(self, reason: str) -> bool:
        """Released for ``reason``; True when that is a new reason (to count and report)."""
        new = self.reason != reason
        self.reason, self.released = reason, True
        return new

    def driver_status(self, index: int) -> None:
        """Driver board ``index`` reported (a status frame)."""
        if index < len(self.drivers_due):
            self.drivers_due[index].restart()
            self.reported[index] = True

    def check_drivers(self) -> str | None:
        """Every driver that reported must go on reporting, and every one must report within a grace period after
        the first command; one that stops may not be obeying either. "driver_lost" on the first loss; a driver
        reporting again clears it (the next command applies)."""
        if not self.drivers_due or not self.commanded:
            return None  # watched from the first command on: before it the brakes are released anyway
        if not self.drivers_grace.restarted:
            self.drivers_grace.restart()
        self.lost = [i for i, d in enumerate(self.drivers_due)
                     if (d.expired() if self.reported[i] else self.drivers_grace.expired())]
        if self.lost and not self.driver_lost:
            self.driver_lost = True
            return "driver_lost"
        if not self.lost:
            self.driver_lost = False
        return None

    def check(self) -> str | None:
        """The periodic look while engaged: the command timeout, then a stale state."""
        if self.released:
            return None
        if self.command_due.expired():
            return "command_timeout"
        if self.clock.is_stale(self.state_ns, self.state_timeout_s):
            return "stale_state"
        return None


# Fault bits a driver reports that the host's own supervision already covers: a driver's command timeout is
# its answer to the host's silence (the host's watchdog and the realtime budget are about that), counted only.
DRIVER_TIMEOUT_BIT = 0x04  # BrakeFault.COMMAND_TIMEOUT (passive_haptics.can.codec); device/ does not import can/
SUPERVISION_FAULTS = ("driver_fault", "current_excess", "current_deficit")
# the faults that stop the run: a brake that holds when it should not traps the user's hand
STOPPING_FAULTS = ("driver_fault", "current_excess")


class BrakeFinding(NamedTuple):
    """What :meth:`BrakeSupervisor.report` found wrong with one driver report."""

    brake: int
    fault: str  # one of SUPERVISION_FAULTS
    measured_A: float
    commanded_low_A: float  # the envelope of the currents commanded over the settle window
    commanded_high_A: float
    fault_bits: int

    @property
    def stops(self) -> bool:
        return self.fault in STOPPING_FAULTS


class BrakeSupervisor:
    """Checks what each brake driver reports (measured current, fault bits) against what the host commanded.

    A fault bit other than the driver's own command timeout is a ``driver_fault``. A measured current above
    every current commanded over the last ``settle_s`` of device time, by more than ``tolerance_A``, is a
    ``current_excess`` (a brake engaged by something else than this host: foreign frames, a stuck driver);
    below every one of them by more than ``tolerance_A`` (no fault bit set) a ``current_deficit`` (counted,
    it cannot trap a hand). Why an envelope over a window: the coil current follows a command through a
    first-order lag τ, so it is a weighted mean of past commands; what lies outside the window weighs at
    most e^(−settle_s/τ) (50 ms over τ = 10 ms: 0.7 %, 13 mA at 2 A), far inside the tolerance.

    Time is device time in seconds (``Clock.device_time_s``), passed in: pure, no clock, no I/O.
    """

    def __init__(self, joints: int, tolerance_A: float, settle_s: float):
        self.tolerance_A = float(tolerance_A)
        self.settle_s = float(settle_s)
        # per brake: (device time, current) at each change of the commanded current, oldest first
        self.history = [deque([(-math.inf, 0.0)]) for _ in range(joints)]
        self.deficit = [False] * joints  # a deficit is reported once, when it starts
        self.driver_timeouts = 0

    def commanded(self, t_s: float, current_A: Sequence[float]) -> None:
        """The host commanded these currents at device time ``t_s``."""
        start = t_s - self.settle_s
        for h, c in zip(self.history, current_A):
            if h[-1][1] != c:
                h.append((t_s, c))
                while h[1][0] <= start:  # bounded by the window whether or not a driver reports
                    h.popleft()

    def envelope(self, index: int, t_s: float) -> tuple[float, float]:
        """The lowest and highest current brake ``index`` was commanded over [t_s − settle_s, t_s]."""
        h = self.history[index]
        start = t_s - self.settle_s
        while len(h) > 1 and h[1][0] <= start:
            h.popleft()  # the value in force at the window's start stays first
        values = [c for _, c in h]
        return min(values), max(values)

    def report(self, t_s: float, index: int, measured_A: float, fault_bits: int) -> BrakeFinding | None:
        """Driver ``index`` reported at device time ``t_s``: what is wrong, or None."""
        low, high = self.envelope(index, t_s)
        bits = int(fault_bits)
        if bits & DRIVER_TIMEOUT_BIT:
            self.driver_timeouts += 1
        if bits & ~DRIVER_TIMEOUT_BIT:
            return BrakeFinding(index, "driver_fault", measured_A, low, high, bits)
        if measured_A > high + self.tolerance_A:
            return BrakeFinding(index, "current_excess", measured_A, low, high, bits)
        deficit = not bits and measured_A < low - self.tolerance_A
        new_deficit = deficit and not self.deficit[index]
        self.deficit[index] = deficit
        return BrakeFinding(index, "current_deficit", measured_A, low, high, bits) if new_deficit else None


# -- the online passivity monitor ----------------------------------------------------------------------------
def velocity_noise_bound_rad_s(counts_per_rev: int, cutoff_Hz: float, rate_hz: float) -> float:
    """Worst-case error of the sensing's velocity estimate from encoder quantisation alone: α·Δ/T.

    The estimate is the finite difference of quantised angles (each off by at most Δ/2, Δ = 2π/counts_per_rev)
    over T = 1/rate_hz, through a first-order low-pass of gain α = 1 − e^(−2π f_c T) per sample
    (``passive_haptics.device.sensors.VelocityEstimator``). Summed by parts, the filtered difference of the
    angle errors is α/T times the newest error minus a weighted mean of older ones, so at most α·Δ/T
    (10 000 counts, 50 Hz, 1 kHz: 0.169 rad/s; no filter, f_c = inf: Δ/T = 0.628 rad/s).
    """
    delta_rad = 2.0 * math.pi / counts_per_rev
    alpha = 1.0 if math.isinf(cutoff_Hz) else -math.expm1(-2.0 * math.pi * cutoff_Hz / rate_hz)
    return alpha * delta_rad * rate_hz


class PassivityMonitor:
    """Online check that the applied brake torques never push along the measured motion.

    Every state, the power of the torques held since the last command (:meth:`applied`) at the state's
    velocity, Σ τ_i θ̇_i, against what the sensors' noise allows: Σ |τ_i| · max(δ, velocity noise) (inside
    the stick band δ a torque may hold along a velocity that is noise, and the estimate is off by up to
    :func:`velocity_noise_bound_rad_s`). One state above it is a velocity that reversed since the command
    (the next command answers it through the sign limit); ``ticks`` states in a row are an active command,
    the alarm. Pure: no clock, no I/O.
    """

    def __init__(self, velocity_noise_rad_s: float, stick_velocity_rad_s: float, ticks: int = 3):
        self.band_rad_s = max(float(velocity_noise_rad_s), float(stick_velocity_rad_s))
        self.ticks = int(ticks)
        self.torque_N_m: Sequence[float] = ()
        self.above = 0  # consecutive states above the noise
        self.power_max_W = 0.0

    def applied(self, torque_N_m: Sequence[float]) -> None:
        """The brakes now hold these signed torques (zeros when released)."""
        self.torque_N_m = torque_N_m

    def state(self, qdot_rad_s: Sequence[float]) -> tuple[float, float] | None:
        """A valid state's velocities: (power W, allowed W) on the alarm, else None."""
        power = 0.0
        allowed = 0.0
        for t, v in zip(self.torque_N_m, qdot_rad_s):
            power += t * v
            allowed += abs(t)
        if power > self.power_max_W:
            self.power_max_W = power
        allowed *= self.band_rad_s
        if power <= allowed:
            self.above = 0
            return None
        self.above += 1
        return (power, allowed) if self.above == self.ticks else None
