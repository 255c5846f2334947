"""The stick/slip decision of Eqs. 3-4 on a noisy velocity estimate: filter, hysteresis, minimum dwell.

Eqs. 3-4 split each brake into slip (|θ̇| ≥ δ, Eq. 3) and stick (|θ̇| < δ, Eq. 4).
Applied literally to each sample of an encoder's velocity estimate whose noise
is of the order of δ, the split flips every few samples while a joint creeps
(virtual_wall, brake 2 in the slide: 109 switches a second, docs/experiments.md,
"Rendering quality"). Eqs. 3-4 stay the reference model; only the velocity
*pattern* s ∈ {−1, 0, +1}ⁿ they are evaluated with is decided here, per brake:

1. velocity estimate v̂:
   ``"window"``: the difference of the measured (quantised) angles over N
   samples, v̂ₖ = (θₖ − θₖ₋ₙ)/(N T) (T the sample period). Each angle is off by
   at most Δ/2 (Δ = 2π/counts the encoder's resolution), so v̂ is within
   Δ/(N T) of the true mean velocity over the window (``window_error_bound_rad_s``):
   N is chosen so that this is below the stick band, which no filter of the
   device's estimate guarantees (a creeping joint's counts come tens of ms
   apart, and each makes a spike of α Δ/T in the device's filtered
   difference, 0.074 rad/s at 20 Hz: above δ). Its delay is (N/2) T.
   ``"lowpass"``: a first-order low-pass of the measured θ̇,
   v̂ₖ = v̂ₖ₋₁ + α (θ̇ₖ − v̂ₖ₋₁), α = 1 − e^(−2π f_c T); delay for slow
   signals (1 − α)/α samples ≈ 1/(2π f_c) (``filter_delay_s``).
   ``"none"``: v̂ = θ̇ (Eqs. 3-4 literally).
2. hysteresis h: a brake at rest starts moving with sign σ when σ v̂ ≥ δ + h;
   a moving brake keeps its sign while σ v̂ ≥ max(δ − h, 0).
3. minimum dwell N: a new pattern entry is taken only after the previous one
   has held N samples (N = 1: at once).

With ``"none"`` the planner evaluates Eqs. 3-4 on each measured θ̇ as it is
(hysteresis and dwell do not apply): its commands are those before the
decision existed, bit for bit. (``stick_slip_step`` with α = 1, h = 0, N = 1
gives ``velocity_pattern(θ̇, δ)`` sample for sample.)

4. the hand torque's sign (Eq. 4's pullback test sgn τ_H = sgn τ_Cd): held
   until τ_H passes the other way by a deadband b (``hand_torque_signs``), so
   a brake asked for almost nothing does not hold and let go with the torque
   sensor's noise (virtual_wall's press, brake 1: τ_Cd1 ≈ −1 mN·m, τ_H1 ±5 mN·m).
5. Eq. 4's breakaway (slip of a brake at rest) read from the estimate, the joint
   creeping (|v̂| > c), not from the sign of |τ_H| − |τ_Cd| on one noisy sample
   (``breakaway_by_velocity``).

Safety does not rest on the decision: the planner evaluates Eqs. 3-4 with the
decided pattern, and then applies the sign rule on the measured θ̇ of the same
sample (``sign_rule``): a torque along a measured velocity outside the stick
band is zeroed, so a lagging estimate never makes a brake push along the
motion. Pure: no clock, no I/O.
"""

from __future__ import annotations

import math
from typing import NamedTuple, Sequence

import numpy as np

from passive_haptics.mechanism.passive import RELEASED, SLIP, STICK
from passive_haptics.mechanism.planner import plan_brake_torques

STICK_FILTERS = ("window", "lowpass", "none")


def lowpass_gain(cutoff_Hz: float, period_s: float) -> float:
    """α = 1 − e^(−2π f_c T) of the first-order low-pass (1.0: no filter, f_c = inf)."""
    if math.isinf(cutoff_Hz):
        return 1.0
    return -math.expm1(-2.0 * math.pi * cutoff_Hz * period_s)


def filter_delay_s(cutoff_Hz: float, period_s: float) -> float:
    """Group delay at low frequency of v̂ₖ = v̂ₖ₋₁ + α (θ̇ₖ − v̂ₖ₋₁): (1 − α)/α samples, in s.

    A ramp θ̇ = a t is followed at a t − a·delay once settled (10 Hz at 1 kHz: 15.4 ms).
    """
    a = lowpass_gain(cutoff_Hz, period_s)
    return (1.0 - a) / a * period_s


def window_error_bound_rad_s(counts_per_rev: int, window_samples: int, period_s: float) -> float:
    """Worst-case error of the window estimate from quantisation: Δ/(N T), Δ = 2π/counts_per_rev
    (10 000 counts, N = 50, 1 kHz: 0.0126 rad/s)."""
    return 2.0 * math.pi / counts_per_rev / (window_samples * period_s)


def window_delay_s(window_samples: int, period_s: float) -> float:
    """Delay of the window estimate: a ramp is followed (N/2) T late (N = 50 at 1 kHz: 25 ms)."""
    return window_samples * period_s / 2.0


def reframed(angles: tuple, A) -> tuple:
    """The window's angle vectors in new coordinates β' = A β (the CVT's change of k: A = T(k')⁻¹ T(k), Eq. 10):
    a re-referenced coordinate is no motion. Each angle's quantisation error becomes A's row times the old ones,
    so the window's bound grows to (‖A‖∞ + 1) Δ/(2 N T) for a window that spans a change."""
    return tuple(tuple(sum(float(a) * float(x) for a, x in zip(row, q)) for row in A) for q in angles)


def frame_change(T_old, T_new) -> list:
    """A = T_new⁻¹ T_old (rows): brake coordinates β' = A β across a change of transmission, θ = T β = T' β'
    (Eq. 10; the device's ``SimDevice.set_transmission`` maps its state the same way).

    >>> frame_change([[1.0, 0.0], [-1.0, 1.0]], [[1.0, 0.0], [-2.0, 2.0]]) == [[1.0, 0.0], [0.5, 0.5]]
    True
    """
    return np.linalg.solve(np.array(T_new, dtype=float), np.array(T_old, dtype=float)).tolist()


class StickSlipState(NamedTuple):
    """The decision's state per brake: the estimate v̂ (rad/s), the pattern s, samples since s last changed,
    and (window estimate) the last N + 1 angle vectors, oldest first."""

    velocity_rad_s: tuple
    pattern: tuple
    held_samples: int
    angles: tuple = ()


def window_velocity(angles: tuple, q_rad: Sequence[float], window_samples: int, period_s: float):
    """(v̂, angles'): the window estimate (θₖ − θₖ₋ₙ)/(N T) with the newest angles appended; over the
    samples there are while fewer than N + 1 have come (None on the first: no estimate yet)."""
    angles = (angles + (tuple(float(x) for x in q_rad),))[-(window_samples + 1):]
    if len(angles) < 2:
        return None, angles
    span = (len(angles) - 1) * period_s
    return tuple((b - a) / span for a, b in zip(angles[0], angles[-1])), angles


def stick_slip_step(state: StickSlipState | None, qdot_rad_s: Sequence[float], delta_rad_s: float, alpha: float,
                    hysteresis_rad_s: float = 0.0, min_dwell_samples: int = 1,
                    window_velocity_rad_s: Sequence[float] | None = None, angles: tuple = ()) -> StickSlipState:
    """One sample of the decision (module docstring, steps 1-3); ``state`` None: the first sample, v̂ = θ̇.
    ``window_velocity_rad_s``: the window estimate, used as v̂ instead of the low-pass (None: the low-pass).

    Example: a joint creeping at −0.03 rad/s with δ = 0.05 and h = 0.01 stays at rest; a push to −0.07
    starts it moving (−1) and it keeps moving down to −0.04:

    >>> s = None
    >>> for v in (-0.03, -0.07, -0.045, -0.03):
    ...     s = stick_slip_step(s, [v], 0.05, 1.0, 0.01)
    ...     print(s.pattern)
    (0,)
    (-1,)
    (-1,)
    (0,)
    """
    if window_velocity_rad_s is not None:
        v = tuple(window_velocity_rad_s)
    elif state is None or alpha == 1.0:  # exactly θ̇: p + (θ̇ − p) may round
        v = tuple(float(x) for x in qdot_rad_s)
    else:
        v = tuple(p + alpha * (float(x) - p) for p, x in zip(state.velocity_rad_s, qdot_rad_s))
    old, held = (None, 0) if state is None else (state.pattern, state.held_samples)
    upper = delta_rad_s + hysteresis_rad_s
    lower = max(delta_rad_s - hysteresis_rad_s, 0.0)
    pattern = []
    for i, x in enumerate(v):
        s = old[i] if old is not None else 0
        if s != 0 and s * x >= lower and x != 0.0:
            pattern.append(s)
        elif x >= upper and x != 0.0:
            pattern.append(1)
        elif x <= -upper and x != 0.0:
            pattern.append(-1)
        else:
            pattern.append(0)
    new = tuple(pattern)
    if old is None:
        return StickSlipState(v, new, 1, angles)
    if new == old or held < min_dwell_samples:
        return StickSlipState(v, old, held + 1, angles)
    return StickSlipState(v, new, 1, angles)


def hand_torque_signs(previous: Sequence[int] | None, tau_h_N_m: Sequence[float], deadband_N_m: float) -> tuple[int, ...]:
    """The sign σ_i of each hand torque with hysteresis: σ_i becomes ±1 when ±τ_H,i ≥ b (b = ``deadband_N_m``),
    else stays (``previous`` None: the plain signs). b = 0: the plain signs of τ_H.

    >>> hand_torque_signs((1,), [-0.01], 0.02), hand_torque_signs((1,), [-0.03], 0.02)
    ((1,), (-1,))
    """
    out = []
    for i, t in enumerate(tau_h_N_m):
        plain = (t > 0) - (t < 0)
        if previous is None or previous[i] == 0 or abs(t) >= deadband_N_m:
            out.append(plain if plain != 0 or previous is None else previous[i])
        else:
            out.append(previous[i])
    return tuple(out)


def breakaway_by_velocity(modes: Sequence[int], pattern: Sequence[float], velocity_rad_s: Sequence[float],
                          creep_rad_s: float, slip: int, stick: int) -> list[int]:
    """Eq. 4's breakaway read from the estimate: a brake the decision keeps at rest (s_i = 0) that Eq. 4
    engages (stick, or slip by breakaway |τ_H| > |τ_Cd|) is labelled slip when it creeps, |v̂_i| > c
    (``creep_rad_s``; with the window estimate any count within the window, since v̂ is 0 or ≥ Δ/(N T)),
    else stick. The command is the same either way (the capacity |τ_Cd| with the sign of τ_Cd): only the
    label changes, which with Eq. 4's torque test flips with the torque sensor's noise while the hand
    pushes at the capacity (virtual_wall's slide, brake 2); the estimate says whether the joint moves.

    >>> breakaway_by_velocity([1, 2, 2, 3], [0.0, 0.0, 0.0, 0.0], [0.0, 0.0126, -0.001, 0.5], 0.005, 1, 2)
    [2, 1, 2, 3]
    """
    return [(slip if abs(v) > creep_rad_s else stick) if s == 0 and m in (slip, stick) else m
            for m, s, v in zip(modes, pattern, velocity_rad_s)]


def rest_capped(torque_N_m: Sequence[float], modes: Sequence[int], tau_h_N_m: Sequence[float], deadband_N_m: float,
                rest_N_m: float, stick: int) -> list[float]:
    """The torques with each held brake (mode ``stick``, Eq. 4) whose hand torque is inside the deadband,
    |τ_H,i| < b, commanded at most the rest capacity c_r (its sign kept). Such a brake carries −τ_H,i, less than
    b: the capacity |τ_Cd,i| above it only has to bleed off through the brake's current lag before the joint
    can move when the hand pulls back (Eq. 4's pullback release; wall_corner's corner: 1.11 N·m, 32 ms).
    Only a magnitude is lowered, never a sign changed nor a brake engaged. c_r = 0: the torques as they are.

    >>> rest_capped([-1.1, 0.8, -1.1], [2, 2, 1], [0.004, 0.5, 0.0], 0.02, 0.05, 2)
    [-0.05, 0.8, -1.1]
    """
    if rest_N_m <= 0.0:
        return list(torque_N_m)
    return [math.copysign(rest_N_m, t) if m == stick and abs(float(h)) < deadband_N_m and abs(t) > rest_N_m else t
            for t, m, h in zip(torque_N_m, modes, tau_h_N_m)]


def sign_rule(torque_N_m: Sequence[float], qdot_rad_s: Sequence[float], delta_rad_s: float) -> tuple[int, ...]:
    """Brakes whose torque has the sign of the measured velocity outside the stick band (τ_i θ̇_i > 0 and
    |θ̇_i| ≥ δ, the sign limit of Eq. 3): those must be released."""
    return tuple(i for i, (t, v) in enumerate(zip(torque_N_m, qdot_rad_s)) if t * v > 0.0 and abs(v) >= delta_rad_s)


class DecidedCommand(NamedTuple):
    """One contact sample's command under the decision.

    plan: the ``BrakePlan`` of Eqs. 3-5, 8 evaluated with the decided velocities and hand torques.
    torque: commanded torques, N·m per brake: the capacity with the sign of τ_Cd, 0 where released.
    modes: per brake FREE / SLIP / STICK / RELEASED (after ``breakaway_by_velocity`` and the sign rule).
    sign_released: brakes the sign rule released on this sample's measured velocity.
    """

    plan: tuple
    torque: list
    modes: list
    sign_released: tuple


class StickSlipDecision:
    """Holds :func:`stick_slip_step`'s state between samples; :meth:`reset` after an invalid state or a release.

    ``velocity(q, qdot)`` returns the velocities Eqs. 3-4 are to be evaluated with: with ``stick_filter = "none"``
    the measured ones themselves (bit for bit; hysteresis and dwell do not apply); otherwise the decided pattern s ∈ {−1, 0, +1}, to
    be used with the band ``PATTERN_BAND`` (|±1| ≥ ½: moving with that sign; 0: at rest).
    """

    PATTERN_BAND = 0.5

    def __init__(self, stick_filter: str, delta_rad_s: float, cutoff_Hz: float, period_s: float,
                 hysteresis_rad_s: float = 0.0, min_dwell_samples: int = 1, window_samples: int = 50,
                 hand_deadband_N_m: float = 0.0, creep_rad_s: float = 0.005, reframe=None, rest_capacity_N_m: float = 0.0):
        if stick_filter not in STICK_FILTERS:
            raise ValueError(f"stick_filter: expected one of {STICK_FILTERS}, got {stick_filter!r}")
        self.delta = float(delta_rad_s)
        self.window = int(window_samples) if stick_filter == "window" else 0
        self.period_s = float(period_s)
        self.alpha = lowpass_gain(cutoff_Hz, period_s) if stick_filter == "lowpass" else 1.0
        self.hysteresis = float(hysteresis_rad_s)
        self.dwell = int(min_dwell_samples)
        self.literal = stick_filter == "none"  # Eqs. 3-4 on each sample: hysteresis and dwell do not apply
        self.hand_deadband = float(hand_deadband_N_m)
        self.creep = float(creep_rad_s)
        self.rest_capacity = float(rest_capacity_N_m)  # rest_capped's c_r (0: off)
        self.reframe = reframe  # (old frame, new frame) -> A with angles' = A angles; None: restart the window
        self.state: StickSlipState | None = None
        self.hand_signs: tuple | None = None
        self.frame = 0.0

    def reset(self) -> None:
        self.state = None
        self.hand_signs = None

    def hand_torque(self, tau_h_N_m: Sequence[float]) -> Sequence[float]:
        """The hand torques Eq. 4 is to be evaluated with: with ``"none"`` the measured ones; otherwise their
        magnitudes with the held signs of :func:`hand_torque_signs`."""
        if self.literal:
            return tau_h_N_m
        self.hand_signs = hand_torque_signs(self.hand_signs, tau_h_N_m, self.hand_deadband)
        return tuple(s * abs(float(t)) for s, t in zip(self.hand_signs, tau_h_N_m))

    def command(self, jacobian, q_rad: Sequence[float], qdot_rad_s: Sequence[float], tau_h_N_m: Sequence[float],
                force_desired_N: Sequence[float], strategy: str, frame: float = 0.0) -> DecidedCommand:
        """One sample in contact: update the decision (:meth:`velocity`, :meth:`hand_torque`), Eqs. 3-5, 8 with
        it (``plan_brake_torques``), the command's torques (capacity, sign of τ_Cd), and the sign rule on the
        measured ``qdot_rad_s``. ``frame``: what the angles are measured in (the CVT's ratio k; see :meth:`velocity`).
        With ``"none"``: the plain planner's command, bit for bit."""
        qdot, band = self.velocity(q_rad, qdot_rad_s, frame)
        tau_h = self.hand_torque(tau_h_N_m)
        plan = plan_brake_torques(jacobian, qdot, tau_h, force_desired_N, band, strategy)
        torque = [math.copysign(c, d) if c > 0.0 else 0.0 for c, d in zip(plan.capacity, plan.desired_torque)]
        if self.literal:
            modes = list(plan.modes)
        else:
            modes = breakaway_by_velocity(plan.modes, qdot, self.state.velocity_rad_s, self.creep, SLIP, STICK)
            torque = rest_capped(torque, modes, tau_h_N_m, self.hand_deadband, self.rest_capacity, STICK)
        released = sign_rule(torque, qdot_rad_s, self.delta)
        for i in released:  # a lagging decision never pushes along the measured motion
            torque[i], modes[i] = 0.0, RELEASED
        return DecidedCommand(plan, torque, modes, released)

    def observe(self, q_rad: Sequence[float], qdot_rad_s: Sequence[float], frame: float = 0.0) -> None:
        """A valid sample out of contact: the estimate follows it (no lag at the next contact)."""
        if not self.literal:
            self.velocity(q_rad, qdot_rad_s, frame)

    def velocity(self, q_rad: Sequence[float], qdot_rad_s: Sequence[float], frame: float = 0.0) -> tuple[Sequence[float], float]:
        """(velocities, band) to evaluate Eqs. 3-4 with for this sample (see the class docstring). ``frame``: the
        coordinates the angles are in (the CVT's ratio k, whose change re-references the pulley's angle): when it
        changes the window's angles are re-expressed in the new frame (``reframe``, as the device's estimator
        does), or without ``reframe`` the window restarts; never are angles of two frames differenced."""
        if self.literal:
            return qdot_rad_s, self.delta
        window, angles = None, ()
        if self.window:
            history = self.state.angles if self.state is not None else ()
            if frame != self.frame:
                history = reframed(history, self.reframe(self.frame, frame)) if self.reframe and history else ()
            self.frame = frame
            window, angles = window_velocity(history, q_rad, self.window, self.period_s)
            if window is None:
                window = tuple(float(x) for x in qdot_rad_s)  # the first sample: the device's estimate
        self.state = stick_slip_step(self.state, qdot_rad_s, self.delta, self.alpha, self.hysteresis, self.dwell,
                                     window, angles)
        return tuple(float(s) for s in self.state.pattern), self.PATTERN_BAND


# -- the brake current's lag, compensated in the command -----------------------------------------------------
def lag_gain(time_constant_s: float, period_s: float) -> float:
    """g = 1 − e^(−T/τ): the share of a step a first-order lag of time constant τ follows in one sample T
    (1.0 for τ = 0: no lag)."""
    return 1.0 if time_constant_s <= 0.0 else -math.expm1(-period_s / time_constant_s)


def lag_compensated_magnitude(model_N_m: float, wanted_N_m: float, gain: float, target_gain: float,
                              limit_N_m: float) -> tuple[float, float]:
    """(command, model') of one brake: the capacity to command so that the brake's capacity, which follows a
    command u through the first-order current lag cₖ₊₁ = cₖ + g (uₖ − cₖ) (``device.sim``, step 1; g =
    ``lag_gain(τ, T)``), follows the wanted capacity w through a faster lag of gain g_f (``target_gain``):
    u = ĉ + (w − ĉ) g_f / g, clipped to [0, ``limit_N_m``] (the brake node's magnitude limit), and the model ĉ
    stepped with the u sent. w = 0 (free, released, a sign-rule release) commands 0 at once: the
    compensation never engages a brake the plan lets go (and may let one go for a sample, to drop faster). The gain is bounded, |u − w| ≤ (g_f/g − 1)|w − ĉ|.

    >>> g = lag_gain(0.010, 0.001)
    >>> u, c = lag_compensated_magnitude(0.0, 1.0, g, 1.0, 2.0)   # dead-beat: the model is at w after one step
    >>> round(u, 3), round(c, 6)
    (2.0, 0.190325)
    >>> lag_compensated_magnitude(0.5, 0.0, g, 1.0, 2.0)[0]
    0.0
    """
    if wanted_N_m <= 0.0:
        u = 0.0
    else:
        u = min(max(model_N_m + (wanted_N_m - model_N_m) * target_gain / gain, 0.0), limit_N_m)
    return u, model_N_m + (u - model_N_m) * gain


class BrakeLagCompensation:
    """The commanded torques advanced against the brakes' known current lag (``lag_compensated_magnitude``).

    ``time_constant_s`` τ: the brake current's lag (the simulated device's ``brake_time_constant_s``, 10 ms);
    ``target_s`` τ_f < τ: the lag the brake's capacity follows the plan with instead; ``limit_N_m``: the brake
    node's magnitude limit. The sign of each command is the plan's, and a zero stays zero, so the sign rule and
    every release hold as planned; only the magnitude of an engaged brake is advanced. The model holds every
    command sent (releases too): call :meth:`apply` on every command of the node.
    """

    def __init__(self, n: int, time_constant_s: float, target_s: float, period_s: float, limit_N_m: float):
        self.gain = lag_gain(time_constant_s, period_s)
        self.target_gain = lag_gain(min(target_s, time_constant_s), period_s)
        self.limit = float(limit_N_m)
        self.model = [0.0] * n

    def apply(self, torque_N_m: Sequence[float]) -> list[float]:
        """The torques to command for the planned ones (same signs, zeros kept)."""
        if len(torque_N_m) != len(self.model):  # a release for a wrong joint count: nothing to advance
            return [0.0] * len(torque_N_m)
        out = []
        for i, t in enumerate(torque_N_m):
            u, self.model[i] = lag_compensated_magnitude(self.model[i], abs(float(t)), self.gain, self.target_gain,
                                                         self.limit)
            out.append(math.copysign(u, t) if u > 0.0 else 0.0)
        return out


# -- the angle between encoder counts, for the contact law -------------------------------------------------
class SubCountState(NamedTuple):
    """Per brake coordinate: the last count read (rad), the count boundary last crossed (rad; None before the
    first crossing), the time since that crossing (s), the angle moved since it (rad), and the velocity of the
    last count interval (rad/s)."""

    count_rad: tuple
    boundary_rad: tuple
    elapsed_s: tuple
    moved_rad: tuple
    velocity_rad_s: tuple


def _subcount_start(q: tuple) -> tuple[SubCountState, tuple]:
    n = len(q)
    return SubCountState(q, (None,) * n, (0.0,) * n, (0.0,) * n, (0.0,) * n), q


def _subcount_rows(rows: list) -> tuple[SubCountState, tuple]:
    """(state, q̂) from per-coordinate rows (count, boundary, elapsed, moved, velocity, q̂)."""
    counts, boundaries, elapsed, moved, velocities, out = zip(*rows)
    return SubCountState(counts, boundaries, elapsed, moved, velocities), out


def subcount_step(state: SubCountState | None, q_rad: Sequence[float], moving: Sequence[bool],
                  resolution_rad: float, period_s: float) -> tuple[SubCountState, tuple]:
    """(state', q̂): the angles between encoder counts. A count that changes from a to b (rounded to the
    nearest, ``device.sensors.Encoder``) says the joint is at the boundary b − sgn(b − a) Δ/2 now (Δ the
    resolution). From there q̂ moves on at the last interval's velocity (boundary to boundary over the time
    between the two crossings; 0 after a reversal or on the first crossing) on each sample ``moving`` says the
    joint slips, and stays where it is on a sample it sticks. q̂ never leaves the measured count's cell,
    |q̂ − q| ≤ Δ/2, so it is within Δ of the true angle as q is within Δ/2. ``state`` None: q̂ = q.

    >>> s, q = subcount_step(None, [0.0], [True], 1.0, 0.1)
    >>> s, q = subcount_step(s, [1.0], [True], 1.0, 0.1); q          # crossed the boundary 0.5
    (0.5,)
    >>> for _ in range(3): s, q = subcount_step(s, [1.0], [True], 1.0, 0.1)
    >>> s, q = subcount_step(s, [2.0], [True], 1.0, 0.1); q          # 1.5 after 0.4 s: 2.5 rad/s, one step on
    (1.75,)
    >>> subcount_step(s, [2.0], [True], 1.0, 0.1)[1], subcount_step(s, [2.0], [False], 1.0, 0.1)[1]
    ((2.0,), (1.75,))
    """
    q = tuple(float(x) for x in q_rad)
    if state is None:
        return _subcount_start(q)
    half = 0.5 * resolution_rad
    rows = []
    for x, old, b, t, m, v, slipping in zip(q, state.count_rad, state.boundary_rad, state.elapsed_s,
                                            state.moved_rad, state.velocity_rad_s, moving):
        t += period_s
        if x != old:
            crossed = x - math.copysign(half, x - old)
            same_way = b is not None and (x - old) * (old - b) > 0.0
            v = (crossed - b) / t if same_way else 0.0
            b, t, m = crossed, 0.0, 0.0
        if b is not None and slipping:
            m += v * period_s
        rows.append((x, b, t, m, float(v), x if b is None else min(max(b + m, x - half), x + half)))
    return _subcount_rows(rows)


def arm_velocity_step(arm, damping_N_m_s_rad: Sequence[float], period_s: float, gain: float, v_rad_s: Sequence[float],
                      q_rad: Sequence[float], tau_h_N_m: Sequence[float], capacity_N_m: Sequence[float],
                      qdot_rad_s: Sequence[float], braked_gain: float = 0.0) -> list[float]:
    """One step of a 2-link arm's joint velocities from its own dynamics, the simulated device's step 2-3
    (``device.dynamics.brake_step_2``): M(q) u = M v + T (τ_H − h(q, v)) + p, A = M + T D, the brakes' impulses
    |p_i| ≤ T c_i (each joint held or slipping against its brake), on the measured τ_H, the brakes' modelled
    capacities c and the measured angles q (``arm``: ``kernels.two_link.TwoLinkDynamics``). A joint whose
    brake is off (c_i = 0) has no brake to stop it and its velocity is pulled toward the device's measured
    θ̇_i by ``gain`` per sample (its counts come often); a braked joint's is the model's, pulled by the smaller
    ``braked_gain`` only (the device's estimate spikes at each of its rare counts; the pull removes the model's
    slow drift): it sees a breakaway between two counts, and the free joint's pull through M's coupling m₁₂ (a
    one-joint model I v̇ = τ_H − c misses it and runs 10× ahead of the joint's velocity at virtual_wall's first
    breakaway).
    The brakes' impulses only take energy out of the model, as in the device.

    >>> from passive_haptics.mechanism.kernels.two_link import TwoLinkDynamics
    >>> arm = TwoLinkDynamics((0.3, 0.3), (0.3, 0.3), (0.15, 0.15), (0.00225, 0.00225))
    >>> arm_velocity_step(arm, (0.0, 0.0), 0.001, 0.0, [0.0, 0.0], [0.8, 1.6], [0.0, 0.5], [0.0, 1.0], [0.0, 0.0])
    [0.0, 0.0]
    """
    from passive_haptics.device.dynamics import brake_step_2  # the device's own friction step: one implementation

    h = period_s
    m11, m12, m22 = arm.mass_matrix(float(q_rad[1]))
    hq1, hq2 = arm.bias(float(q_rad[1]), float(v_rad_s[0]), float(v_rad_s[1]))
    b1 = m11 * v_rad_s[0] + m12 * v_rad_s[1] + h * (float(tau_h_N_m[0]) - hq1)
    b2 = m12 * v_rad_s[0] + m22 * v_rad_s[1] + h * (float(tau_h_N_m[1]) - hq2)
    c1, c2 = (max(float(c), 0.0) for c in capacity_N_m)
    u = list(brake_step_2(m11 + h * damping_N_m_s_rad[0], m12, m22 + h * damping_N_m_s_rad[1], b1, b2, c1 * h, c2 * h)[:2])
    for i, c in enumerate((c1, c2)):
        u[i] += (gain if c <= 0.0 else braked_gain) * (float(qdot_rad_s[i]) - u[i])
    return u


def subcount_dynamics_step(state: SubCountState | None, q_rad: Sequence[float], velocity_step,
                           resolution_rad: float, period_s: float) -> tuple[SubCountState, tuple]:
    """(state', q̂): the angles between encoder counts from the joints' modelled velocities: q̂ starts at the
    count boundary last crossed (as ``subcount_step``) and moves on by the integral of the velocity
    ``velocity_step(v)`` gives each sample (``arm_velocity_step``), so a joint that breaks away between two
    counts is seen moving at once, not a count later. At a count change a velocity against the count's motion
    is zeroed first; q̂ never leaves the measured count's cell, |q̂ − q| ≤ Δ/2. ``state`` None: q̂ = q.

    >>> step = lambda v: [1.0]                                   # a joint moving at 1 rad/s
    >>> s, q = subcount_dynamics_step(None, [0.0], step, 1.0, 0.001)
    >>> s, q = subcount_dynamics_step(s, [1.0], step, 1.0, 0.001); q   # crossed 0.5, then 1 ms at 1 rad/s
    (0.501,)
    >>> s, q = subcount_dynamics_step(s, [0.0], lambda v: v, 1.0, 0.001); q, s.velocity_rad_s   # back: stopped
    ((0.5,), (0.0,))
    """
    q = tuple(float(x) for x in q_rad)
    if state is None:
        return _subcount_start(q)
    half = 0.5 * resolution_rad
    vel = [0.0 if x != old and v * (x - old) < 0.0 else v for x, old, v in zip(q, state.count_rad, state.velocity_rad_s)]
    vel = velocity_step(vel)
    rows = []
    for x, old, b, t, m, v in zip(q, state.count_rad, state.boundary_rad, state.elapsed_s, state.moved_rad, vel):
        t += period_s
        if x != old:
            b, t, m = x - math.copysign(half, x - old), 0.0, 0.0
        if b is not None:
            m += v * period_s
        rows.append((x, b, t, m, float(v), x if b is None else min(max(b + m, x - half), x + half)))
    return _subcount_rows(rows)


def slipping(tau_h_N_m: Sequence[float], capacity_N_m: Sequence[float], margin_N_m: float) -> tuple[bool, ...]:
    """Eq. 4's breakaway on the brake's modelled capacity c: a joint slips while |τ_H| > c + m (m: the torque
    sensor's noise, a margin), and always with its brake off (c = 0).

    >>> slipping([1.0, 0.5, 0.2], [0.9, 0.9, 0.0], 0.05)
    (True, False, True)
    """
    return tuple(c <= 0.0 or abs(float(h)) > c + margin_N_m for h, c in zip(tau_h_N_m, capacity_N_m))


class SubCountAngles:
    """Holds :func:`subcount_step`'s state: :meth:`angles` on every valid sample (in contact or not), with the
    hand torques and the brakes' modelled capacities (``BrakeLagCompensation.model``, else the last command's
    magnitudes); :meth:`reset` after an invalid sample, a release, or a change of frame (the CVT's k re-references
    the angles: a jump that is no motion)."""

    def __init__(self, resolution_rad: float, period_s: float, margin_N_m: float, arm=None,
                 damping_N_m_s_rad: Sequence[float] = (0.0, 0.0), velocity_gain: float = 0.05,
                 braked_velocity_gain: float = 0.0):
        self.resolution = float(resolution_rad)
        # arm (a TwoLinkDynamics): the velocities between counts from its dynamics (arm_velocity_step); None: the
        # last count interval's, gated on the brake's slip (subcount_step)
        self.arm, self.damping, self.velocity_gain = arm, tuple(damping_N_m_s_rad), float(velocity_gain)
        self.braked_velocity_gain = float(braked_velocity_gain)
        self.period_s = float(period_s)
        self.margin = float(margin_N_m)
        self.state: SubCountState | None = None
        self.frame = 0.0

    def reset(self) -> None:
        self.state = None

    def angles(self, q_rad: Sequence[float], tau_h_N_m: Sequence[float], capacity_N_m: Sequence[float],
               frame: float = 0.0, qdot_rad_s=None) -> tuple:
        if frame != self.frame:
            self.state, self.frame = None, frame
        if self.arm is not None:
            def step(v):
                return arm_velocity_step(self.arm, self.damping, self.period_s, self.velocity_gain, v, q_rad,
                                         tau_h_N_m, capacity_N_m, qdot_rad_s, self.braked_velocity_gain)
            self.state, out = subcount_dynamics_step(self.state, q_rad, step, self.resolution, self.period_s)
            return out
        self.state, out = subcount_step(self.state, q_rad, slipping(tau_h_N_m, capacity_N_m, self.margin),
                                        self.resolution, self.period_s)
        return out
