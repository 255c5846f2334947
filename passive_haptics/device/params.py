"""Parameters of the simulated device, with defaults for a desktop 2-link arm.

One dataclass, ``DeviceParams``, holds every physical and sensing constant
with its unit in its name; a launch file overrides only what it needs through
``DeviceParams.from_dict`` (what ``tomllib`` gives for a table). Per-joint
values accept one number for every joint or a list with one value per joint.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any, Mapping

from passive_haptics.mechanism import MechanismError, validate_transmission

from .config import DeviceConfigError, check_keys, check_number

MAX_LINK_LENGTH_M = 100.0  # a desktop or room-sized device; far beyond any real one


def _per_joint(value, n: int, key: str, minimum: float | None, strict: bool) -> tuple[float, ...]:
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return (check_number(value, key, minimum=minimum, strict=strict),) * n
    if isinstance(value, (str, bytes)) or not hasattr(value, "__len__"):
        raise DeviceConfigError(key, f"expected a number or a list of {n} numbers, got {value!r}")
    if len(value) != n:
        raise DeviceConfigError(key, f"expected {n} values (one per joint, as link_lengths_m), got {len(value)}")
    return tuple(check_number(v, f"{key}[{i}]", minimum=minimum, strict=strict) for i, v in enumerate(value))



MAX_COUNTS_PER_REV = 2**32  # a 32-bit count, beyond any encoder: bounds the integer before any float is made of it

@dataclass(frozen=True)
class DeviceParams:
    """Physical and sensing constants of the simulated brake-based arm (SI units).

    Geometry and inertia (planar, horizontal: no gravity), per link from the base:
      link_lengths_m: link lengths l_i, m (its length sets the number of joints n).
      link_masses_kg: link masses m_i, kg.
      com_m: distance of link i's centre of mass from its proximal joint along the link, m
        (None: l_i / 2, a uniform link).
      inertia_com_kg_m2: moment of inertia of link i about its centre of mass, kg·m²
        (None: m_i l_i² / 12, a uniform rod).
      joint_damping_N_m_s_rad: viscous damping at joint i, N·m·s/rad.
      transmission: rows of T in θ = T β (n × n, non-singular), or None for brakes on the joints.
        With a transmission the brakes act on the brake coordinates β, the encoders measure β
        and every per-joint brake/sensor field and q0_rad, qdot0_rad_s are per brake coordinate
        (see ``passive_haptics.device.designs`` and ``dynamics``).
    Brakes (Coulomb friction whose capacity c_i = k_t,i · i_i follows the current):
      torque_constant_N_m_A: k_t,i, N·m/A.
      max_current_A: command saturation, A.
      brake_time_constant_s: first-order lag from commanded to effective current, s.
    Sensors:
      counts_per_rev: encoder counts per revolution (resolution 2π / counts rad).
      velocity_cutoff_Hz: cut-off of the first-order low-pass after the finite difference, Hz
        (``math.inf``: raw finite difference).
      torque_noise_N_m: standard deviation σ of the Gaussian torque-sensor noise, N·m.
    Integration and initial state:
      max_substep_s: longest internal integration step, s; ``step(dt)`` takes
        ceil(dt / max_substep_s) equal substeps.
      q0_rad: initial joint angles, rad (None: the paper's θ1 = 45°, θ2 = 90° for two links).
      qdot0_rad_s: initial joint velocities, rad/s (None: at rest).
      seed: seed of the ``numpy.random.Generator`` behind the sensor noise.
    """

    link_lengths_m: Any = (0.3, 0.3)
    link_masses_kg: Any = 0.3
    com_m: Any = None
    inertia_com_kg_m2: Any = None
    joint_damping_N_m_s_rad: Any = 0.005
    torque_constant_N_m_A: Any = 1.0
    max_current_A: Any = 2.0
    brake_time_constant_s: Any = 0.010
    counts_per_rev: int = 10000
    velocity_cutoff_Hz: float = 50.0
    torque_noise_N_m: float = 0.005
    max_substep_s: float = 0.5e-3
    q0_rad: Any = None
    qdot0_rad_s: Any = None
    seed: int = 0
    transmission: Any = None

    def __post_init__(self):
        # Normalise in place (frozen): every per-joint field becomes a tuple of n floats.
        links = self.link_lengths_m
        if isinstance(links, (str, bytes)) or not hasattr(links, "__len__") or len(links) == 0:
            raise DeviceConfigError("link_lengths_m", f"expected a non-empty list of lengths in m, got {links!r}")
        n = len(links)
        put = lambda name, value: object.__setattr__(self, name, value)  # noqa: E731
        put("link_lengths_m", _per_joint(links, n, "link_lengths_m", 0.0, True))
        for i, length in enumerate(self.link_lengths_m):
            if length > MAX_LINK_LENGTH_M:  # beyond, inertias (m l²) and the dynamics overflow to NaN
                raise DeviceConfigError(f"link_lengths_m[{i}]", f"expected a length ≤ {MAX_LINK_LENGTH_M:g} m "
                                                                f"(a physical device), got {length:g}")
        put("link_masses_kg", _per_joint(self.link_masses_kg, n, "link_masses_kg", 0.0, True))
        masses, lengths = self.link_masses_kg, self.link_lengths_m
        put("com_m", tuple(l / 2 for l in lengths) if self.com_m is None
            else _per_joint(self.com_m, n, "com_m", 0.0, False))
        put("inertia_com_kg_m2", tuple(m * l * l / 12 for m, l in zip(masses, lengths))
            if self.inertia_com_kg_m2 is None
            else _per_joint(self.inertia_com_kg_m2, n, "inertia_com_kg_m2", 0.0, False))
        for name in ("joint_damping_N_m_s_rad", "torque_constant_N_m_A", "max_current_A"):
            put(name, _per_joint(getattr(self, name), n, name, 0.0, False))
        put("brake_time_constant_s", _per_joint(self.brake_time_constant_s, n, "brake_time_constant_s", 0.0, False))
        if (isinstance(self.counts_per_rev, bool) or not isinstance(self.counts_per_rev, int)
                or not 1 <= self.counts_per_rev <= MAX_COUNTS_PER_REV):
            raise DeviceConfigError("counts_per_rev", f"expected an integer from 1 to 2**32 (an encoder's counts), "
                                                      f"got {self.counts_per_rev!r:.80}")
        cutoff = self.velocity_cutoff_Hz
        if not (isinstance(cutoff, (int, float)) and not isinstance(cutoff, bool) and cutoff == math.inf):
            cutoff = check_number(cutoff, "velocity_cutoff_Hz", minimum=0.0, strict=True)
        put("velocity_cutoff_Hz", float(cutoff))
        put("torque_noise_N_m", check_number(self.torque_noise_N_m, "torque_noise_N_m", minimum=0.0))
        put("max_substep_s", check_number(self.max_substep_s, "max_substep_s", minimum=0.0, strict=True))
        if self.q0_rad is None:
            if n != 2:
                raise DeviceConfigError("q0_rad", f"no default initial configuration for {n} links: give {n} angles in rad")
            put("q0_rad", (math.pi / 4, math.pi / 2))
        else:
            put("q0_rad", _per_joint(self.q0_rad, n, "q0_rad", None, False))
        put("qdot0_rad_s", (0.0,) * n if self.qdot0_rad_s is None
            else _per_joint(self.qdot0_rad_s, n, "qdot0_rad_s", None, False))
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise DeviceConfigError("seed", f"expected an integer ≥ 0, got {self.seed!r}")
        if self.transmission is not None:
            try:
                T = validate_transmission(self.transmission, n)
            except MechanismError as exc:
                raise DeviceConfigError("transmission", exc.reason) from None
            put("transmission", tuple(tuple(float(x) for x in row) for row in T.tolist()))
        for i, (c, l) in enumerate(zip(self.com_m, lengths)):
            if c > l:
                raise DeviceConfigError(f"com_m[{i}]", f"centre of mass {c:g} m lies beyond the link length {l:g} m")

    @property
    def joints(self) -> int:
        """Number of joints (and brakes) n."""
        return len(self.link_lengths_m)

    @property
    def max_capacity_N_m(self) -> tuple[float, ...]:
        """Largest brake capacity k_t,i · i_max,i per joint, N·m."""
        return tuple(k * i for k, i in zip(self.torque_constant_N_m_A, self.max_current_A))

    @classmethod
    def from_dict(cls, config: Mapping[str, Any] | None, key: str = "") -> "DeviceParams":
        """Parameters from a plain mapping (a TOML table); unknown keys are errors.

        ``key`` prefixes error messages (e.g. ``"device."`` gives ``device.link_masses_kg: ...``).
        """
        if config is None:
            return cls()
        if not isinstance(config, Mapping):
            raise DeviceConfigError(key.rstrip(".") or "device", f"expected a table of parameters, got {config!r}")
        check_keys(config, [f.name for f in fields(cls)], key, "device parameter")
        try:
            return cls(**dict(config))
        except DeviceConfigError as err:
            raise err.under(key) from None
