"""Sensors as on the real device: encoders, a board-style velocity estimator, torque sensors.

Shared by the simulated device and the CAN device emulator (and usable on
recorded angles), so each is a small class over plain floats.
"""

from __future__ import annotations

import math

import numpy as np

from .config import DeviceConfigError


class Encoder:
    """Incremental encoder with ``counts_per_rev`` counts per revolution (resolution 2π/counts rad).

    Rounds to the nearest count, so the quantisation error is at most half a count.
    """

    def __init__(self, counts_per_rev: int):
        if isinstance(counts_per_rev, bool) or not isinstance(counts_per_rev, int) or counts_per_rev < 1:
            raise DeviceConfigError("counts_per_rev", f"expected an integer ≥ 1, got {counts_per_rev!r}")
        self.counts_per_rev = counts_per_rev
        self.resolution_rad = 2 * math.pi / counts_per_rev

    def counts(self, q_rad: float) -> int:
        """Encoder count for the angle ``q_rad`` (rad)."""
        return math.floor(q_rad / self.resolution_rad + 0.5)

    def angle(self, q_rad: float) -> float:
        """Quantised angle, rad."""
        return self.counts(q_rad) * self.resolution_rad


class VelocityEstimator:
    """Velocity of n joints the way a sensor board estimates it.

    Finite difference of successive (quantised) angles, then a first-order
    low-pass y += α (raw − y) with α = 1 − exp(−2π f_c dt), the exact
    discretisation of a first-order filter with cut-off f_c (Hz) at sample
    period dt (s). ``cutoff_Hz = math.inf`` gives the raw difference.
    The first sample only primes the estimator (velocity 0): prime it with the
    initial angles via ``reset`` when the device starts at rest.
    """

    def __init__(self, joints: int, cutoff_Hz: float):
        if not (cutoff_Hz == math.inf or (isinstance(cutoff_Hz, (int, float)) and math.isfinite(cutoff_Hz)
                                         and cutoff_Hz > 0)):
            raise DeviceConfigError("velocity_cutoff_Hz", f"expected a number > 0 (or inf), got {cutoff_Hz!r}")
        self.joints = joints
        self.cutoff_Hz = float(cutoff_Hz)
        self._prev: list[float] | None = None
        self._vel = [0.0] * joints
        self._dt = -1.0
        self._alpha = 1.0

    @property
    def primed(self) -> bool:
        """True once an angle sample has been seen (velocities are meaningful)."""
        return self._prev is not None

    @property
    def velocity(self) -> tuple[float, ...]:
        """Latest estimate, rad/s."""
        return tuple(self._vel)

    def reset(self, q_rad=None, qdot_rad_s=None) -> None:
        """Forget the history; optionally prime with angles (rad) and a velocity (rad/s, default 0)."""
        self._prev = None if q_rad is None else [float(x) for x in q_rad]
        self._vel = [0.0] * self.joints if qdot_rad_s is None else [float(x) for x in qdot_rad_s]

    def transform(self, A) -> None:
        """Re-express the history in new coordinates q' = A q (``A`` rows): a re-referenced coordinate
        (the CVT's pulley, ``SimDevice.set_transmission``) is no motion, so no velocity spike follows."""
        n = self.joints
        if self._prev is not None:
            self._prev = [sum(A[i][j] * self._prev[j] for j in range(n)) for i in range(n)]
        self._vel = [sum(A[i][j] * self._vel[j] for j in range(n)) for i in range(n)]

    def update(self, q_rad, dt_s: float) -> tuple[float, ...]:
        """Feed the angles (rad) sampled ``dt_s`` (s, > 0) after the previous ones; returns rad/s."""
        q = [float(x) for x in q_rad]
        if self._prev is None:
            self._prev = q
            return tuple(self._vel)
        if not dt_s > 0:
            raise ValueError(f"dt_s: expected a sample period > 0 s, got {dt_s!r}")
        if dt_s != self._dt:
            self._dt = dt_s
            self._alpha = 1.0 if self.cutoff_Hz == math.inf else -math.expm1(-2 * math.pi * self.cutoff_Hz * dt_s)
        a = self._alpha
        vel, prev = self._vel, self._prev
        for i in range(self.joints):
            vel[i] += a * ((q[i] - prev[i]) / dt_s - vel[i])
        self._prev = q
        return tuple(vel)


class TorqueSensor:
    """Joint torque sensors with additive Gaussian noise of standard deviation ``sigma_N_m`` (N·m).

    The noise is drawn from ``rng`` in blocks of ``NOISE_BLOCK`` ahead of use (one numpy call per
    block instead of one per sample): a generator's normals come as one sequence however many are asked
    for at a time, so the samples are those of one draw per measurement, provided the sensor is the
    generator's only user (the simulated device gives it its own).
    """

    NOISE_BLOCK = 512

    def __init__(self, sigma_N_m: float, rng: np.random.Generator):
        if not (isinstance(sigma_N_m, (int, float)) and math.isfinite(sigma_N_m) and sigma_N_m >= 0):
            raise DeviceConfigError("torque_noise_N_m", f"expected a number ≥ 0, got {sigma_N_m!r}")
        self.sigma_N_m = float(sigma_N_m)
        self.rng = rng
        self._noise: list[float] = []  # drawn, not yet used: self._noise[self._next:]
        self._next = 0

    def measure(self, tau_N_m) -> tuple[float, ...]:
        """Measured torques (N·m) for the true torques ``tau_N_m``."""
        if self.sigma_N_m == 0.0:
            return tuple(float(t) for t in tau_N_m)
        n, i = len(tau_N_m), self._next
        if i + n > len(self._noise):
            self._noise = self._noise[i:] + self.rng.standard_normal(max(self.NOISE_BLOCK, n)).tolist()
            i = 0
        self._next = i + n
        s = self.sigma_N_m
        return tuple([float(t) + s * e for t, e in zip(tau_N_m, self._noise[i:i + n])])  # a list: no generator per sample
