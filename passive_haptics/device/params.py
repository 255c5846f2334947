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

from passive_haptics.mechanism import MechanismError, fivebar, validate_transmission

from .config import DeviceConfigError, check_keys, check_number

MAX_LINK_LENGTH_M = 100.0  # a desktop or room-sized device; far beyond any real one


def _per_joint(value, n: int, key: str, minimum: float | None, strict: bool,
               each: str = "one per joint, as link_lengths_m") -> tuple[float, ...]:
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return (check_number(value, key, minimum=minimum, strict=strict),) * n
    if isinstance(value, (str, bytes)) or not hasattr(value, "__len__"):
        raise DeviceConfigError(key, f"expected a number or a list of {n} numbers, got {value!r}")
    if len(value) != n:
        raise DeviceConfigError(key, f"expected {n} values ({each}), got {len(value)}")
    return tuple(check_number(v, f"{key}[{i}]", minimum=minimum, strict=strict) for i, v in enumerate(value))



MECHANISMS = ("serial", "fivebar")
# per mechanism, the defaults of the fields that default to None (the serial arm's are the desktop 2-link's)
_DEFAULTS = {
    "serial": {"link_lengths_m": (0.3, 0.3), "link_masses_kg": 0.3, "joint_damping_N_m_s_rad": 0.005,
               "handle_mass_kg": 0.0},
    "fivebar": {"link_lengths_m": (0.15, 0.15, 0.2, 0.2), "link_masses_kg": 0.1, "joint_damping_N_m_s_rad": 0.002,
                "handle_mass_kg": 0.05, "base_m": 0.1, "brakes": (0, 1, 2, 3), "assembly": 1,
                "q0_rad": (2 * math.pi / 3, math.pi / 3)},
}
_FIVEBAR_ONLY = ("base_m", "brakes", "assembly")

MAX_COUNTS_PER_REV = 2**32  # a 32-bit count, beyond any encoder: bounds the integer before any float is made of it

@dataclass(frozen=True)
class DeviceParams:
    """Physical and sensing constants of the simulated brake-based device (SI units).

    mechanism: "serial" (a chain of links from the base, the default) or "fivebar" (the planar
      five-bar of ``mechanism.fivebar``, closed-chain dynamics in ``device.fivebar``). Fields left
      None take the mechanism's defaults (serial: the desktop 2-link arm below; five-bar: d = 0.1 m,
      links 0.15, 0.15, 0.2, 0.2 m of 0.1 kg, damping 0.002, handle 0.05 kg, brakes 0-3, base angles
      (120°, 60°)).
    The five-bar: its four links in ``link_lengths_m`` and every per-link field in the order left
      proximal, right proximal, left distal, right distal; ``joint_damping_N_m_s_rad`` per joint (five,
      ``mechanism.fivebar.JOINTS``); the brake fields per braked joint (``brakes``); q0_rad the two base
      angles; it starts at rest (qdot0_rad_s None) and has no transmission. Its own fields:
      base_m: distance d of the base joints, m; brakes: the braked joints (2-5 of 0-4);
      assembly: +1 / −1 (``mechanism.fivebar``); handle_mass_kg: the mass at the endpoint, kg
      (a serial arm has none: 0).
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

    link_lengths_m: Any = None
    link_masses_kg: Any = None
    com_m: Any = None
    inertia_com_kg_m2: Any = None
    joint_damping_N_m_s_rad: Any = None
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
    mechanism: str = "serial"
    base_m: Any = None
    brakes: Any = None
    assembly: Any = None
    handle_mass_kg: Any = None

    def __post_init__(self):
        # Normalise in place (frozen): every per-joint field becomes a tuple of n floats.
        put = lambda name, value: object.__setattr__(self, name, value)  # noqa: E731
        if self.mechanism not in MECHANISMS:
            raise DeviceConfigError("mechanism", f"expected one of {', '.join(MECHANISMS)}, got {self.mechanism!r:.80}")
        five = self.mechanism == "fivebar"
        for name, value in _DEFAULTS[self.mechanism].items():
            if getattr(self, name) is None:
                put(name, value)
        if not five:
            for name in _FIVEBAR_ONLY:
                if getattr(self, name) is not None:
                    raise DeviceConfigError(name, "a field of the five-bar (mechanism = \"fivebar\"), not of a serial arm")
        links = self.link_lengths_m
        if isinstance(links, (str, bytes)) or not hasattr(links, "__len__") or len(links) == 0:
            raise DeviceConfigError("link_lengths_m", f"expected a non-empty list of lengths in m, got {links!r}")
        n = len(links)
        joints, brakes, per_link = n, n, "one per joint, as link_lengths_m"
        if five:
            per_link = "one per link: left proximal, right proximal, left distal, right distal"
            if n != 4:
                raise DeviceConfigError("link_lengths_m", f"expected the five-bar's 4 links ({per_link}), got {n}")
            try:
                put("brakes", fivebar.parse_brakes(self.brakes))
            except MechanismError as exc:
                raise DeviceConfigError("brakes", exc.reason) from None
            joints, brakes = len(fivebar.JOINTS), len(self.brakes)
            put("base_m", check_number(self.base_m, "base_m", minimum=0.0))
            if self.assembly not in (1, -1) or isinstance(self.assembly, bool):
                raise DeviceConfigError("assembly", f"expected +1 or −1, got {self.assembly!r:.80}")
            for name in ("transmission", "qdot0_rad_s"):
                if getattr(self, name) is not None:
                    raise DeviceConfigError(name, "the five-bar has no transmission and starts at rest: leave it out")
        put("handle_mass_kg", check_number(self.handle_mass_kg, "handle_mass_kg", minimum=0.0))
        if not five and self.handle_mass_kg:
            raise DeviceConfigError("handle_mass_kg", "a serial arm's dynamics has no handle mass (the links carry it)")
        put("link_lengths_m", _per_joint(links, n, "link_lengths_m", 0.0, True, per_link))
        for i, length in enumerate(self.link_lengths_m):
            if length > MAX_LINK_LENGTH_M:  # beyond, inertias (m l²) and the dynamics overflow to NaN
                raise DeviceConfigError(f"link_lengths_m[{i}]", f"expected a length ≤ {MAX_LINK_LENGTH_M:g} m "
                                                                f"(a physical device), got {length:g}")
        put("link_masses_kg", _per_joint(self.link_masses_kg, n, "link_masses_kg", 0.0, True, per_link))
        masses, lengths = self.link_masses_kg, self.link_lengths_m
        put("com_m", tuple(l / 2 for l in lengths) if self.com_m is None
            else _per_joint(self.com_m, n, "com_m", 0.0, False, per_link))
        put("inertia_com_kg_m2", tuple(m * l * l / 12 for m, l in zip(masses, lengths))
            if self.inertia_com_kg_m2 is None
            else _per_joint(self.inertia_com_kg_m2, n, "inertia_com_kg_m2", 0.0, False, per_link))
        put("joint_damping_N_m_s_rad", _per_joint(self.joint_damping_N_m_s_rad, joints, "joint_damping_N_m_s_rad", 0.0,
                                                  False, "one per joint" + (" of the five" if five else "")))
        per_brake = "one per braked joint, as brakes" if five else "one per joint, as link_lengths_m"
        for name in ("torque_constant_N_m_A", "max_current_A", "brake_time_constant_s"):
            put(name, _per_joint(getattr(self, name), brakes, name, 0.0, False, per_brake))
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
            put("q0_rad", _per_joint(self.q0_rad, 2 if five else n, "q0_rad", None, False,
                                     "the two base angles" if five else "one per joint, as link_lengths_m"))
        put("qdot0_rad_s", (0.0,) * len(self.q0_rad) if self.qdot0_rad_s is None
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
        """Number of joints: n of a serial arm (one brake each), 5 of the five-bar."""
        return len(fivebar.JOINTS) if self.mechanism == "fivebar" else len(self.link_lengths_m)

    @property
    def braked_joints(self) -> tuple[int, ...]:
        """The joints (or brake coordinates) that carry a brake, in the order of the brake fields."""
        return self.brakes if self.mechanism == "fivebar" else tuple(range(self.joints))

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
