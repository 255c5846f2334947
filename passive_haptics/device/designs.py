"""The paper's designs as devices: one description of each mechanism, read by every node.

A ``Design`` is what a node must know of the arm it serves: the link lengths
and masses, the transmission θ = T β between the brake coordinates β (what the
brakes act on and the encoders measure) and the joint angles θ, hence the
number of brakes and encoders, and the initial pose β0. ``design(name,
cvt_ratio)`` gives one of ``DESIGNS``:

- ``2link``: the paper's plain 2-link arm (Sections 3-5), brakes on the joints,
  l1 = l2 = 0.3 m, θ0 = (45°, 90°): the endpoint at (0, 0.4243) m. Four
  reference forces A-D.
- ``3link``: the kinematically redundant 3-link arm of Section 6 (six reference
  forces R1±, R2±, R3±), l = 0.2 m each (the same reach, 0.6 m, and the same
  total mass), brakes on the joints, posed with the endpoint at the same
  (0, 0.4243) m and the last link at 135° (as the 2-link's second link):
  θ0 = (25.67°, 75.52°, 33.80°).
- ``cvt``: the tendon-coupled 2-DOF arm of Eq. 10 (Fig. 10): l1 = l2 = 0.3 m,
  brakes on θ1 and on the pulley θ3, θ2 = k θ3 − k θ1, so β = (θ1, θ3) and
  T = [[1, 0], [−k, k]] (``cvt_transmission``); k is the pulley ratio, fixed or
  set by a CVT. β0 = (45°, 45° + 90°/k) puts the arm at the 2-link's θ0 for
  every k. The pulley and tendon inertia is neglected: the masses are the links'.
  The encoders sit on the brake shafts and measure β (a real tendon arm
  carries them there, with the brakes); θ2 follows through T. Four reference forces.
  With a CVT k may change during a run: ``cvt_ratio_range`` (the actuator's
  range, default 0.5-4) and ``cvt_rate_limit_per_s`` (how fast it changes k,
  default 4 per second) are the actuator's (``passive_haptics.device.cvt``).

- ``fivebar``: the planar five-bar of Section 5's parallel mechanism (``mechanism.fivebar``): base
  joints 0.1 m apart, proximal links 0.2 m, distal 0.3 m, 0.15 kg each, the endpoint at
  (0, 0.4243) m with both elbows outwards; brakes on ``brakes`` (default 0-3: both base joints,
  which the live path needs for the pose, and both elbows). One encoder per braked joint.

Every design starts with its endpoint at the same point, so the same walls and
the same scripted hand give runs that compare.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from passive_haptics.errors import KeyedError
from passive_haptics.mechanism import MechanismError, cvt_transmission, fivebar


class DesignError(KeyedError):
    """A design that cannot be built, or a parameter that disagrees with it; ``key`` names the parameter."""


@dataclass(frozen=True)
class Design:
    """One mechanism (SI units, tuples of floats).

    name: the key of ``DESIGNS``. link_lengths_m, link_masses_kg: per link from the base.
    transmission: rows of T in θ = T β, or None for brakes on the joints.
    q0_rad: the initial pose in brake coordinates β0, rad. cvt_ratio: k of Eq. 10 (None: no CVT).
    cvt_ratio_range: (min, max) of k the CVT's actuator reaches; cvt_rate_limit_per_s: the largest |dk/dt|, 1/s.
    """

    name: str
    link_lengths_m: tuple
    link_masses_kg: tuple
    q0_rad: tuple
    transmission: tuple | None = None
    cvt_ratio: float | None = None
    cvt_ratio_range: tuple | None = None
    cvt_rate_limit_per_s: float | None = None
    mechanism: str = "serial"
    braked_joints: tuple | None = None
    base_m: float | None = None

    @property
    def brakes(self) -> int:
        """Number of brakes (one per brake coordinate; T is square; the five-bar: its braked joints)."""
        return len(self.braked_joints) if self.mechanism == "fivebar" else len(self.link_lengths_m)

    def device_fields(self) -> dict:
        """The ``DeviceParams`` fields this design fixes (besides the links, masses and pose)."""
        if self.mechanism == "fivebar":
            return {"mechanism": "fivebar", "base_m": self.base_m, "brakes": self.braked_joints}
        return {"transmission": self.transmission}

    def geometry(self):
        """The five-bar's ``mechanism.fivebar.FiveBar`` in the modes of its initial pose (None: a serial arm)."""
        if self.mechanism != "fivebar":
            return None
        L = self.link_lengths_m
        fb = fivebar.make_fivebar(self.base_m, L[:2], L[2:])
        return fb._replace(working=fivebar.working_modes(fb, fivebar.forward_kinematics(fb, self.q0_rad)))

    @property
    def encoders(self) -> int:
        """Number of encoders: one on each brake shaft, measuring β."""
        return self.brakes

    @property
    def transmission_rows(self) -> list | None:
        """T as a list of rows of floats (what the per-tick kinematics take), or None."""
        return None if self.transmission is None else [list(r) for r in self.transmission]

    def transmission_rows_at(self, ratio: float) -> list | None:
        """T as rows at the CVT ratio ``ratio`` (a sample's ``cvt_ratio``; 0: this design's own k); the
        fixed T of a design without a CVT, whatever ``ratio``."""
        if self.cvt_ratio is None or not ratio or ratio == self.cvt_ratio:
            return self.transmission_rows
        return [[1.0, 0.0], [-float(ratio), float(ratio)]]  # Eq. 10, as cvt_transmission


_THREE_LINK_Q0 = (0.4480906819676813, 1.3181160716528182, 0.5899877365718453)  # endpoint (0, 0.4243), φ3 = 135°


def _two_link(cvt_ratio: float) -> Design:
    return Design("2link", (0.3, 0.3), (0.3, 0.3), (math.pi / 4, math.pi / 2))


def _three_link(cvt_ratio: float) -> Design:
    return Design("3link", (0.2, 0.2, 0.2), (0.2, 0.2, 0.2), _THREE_LINK_Q0)


CVT_RATIO_RANGE = (0.5, 4.0)  # the CVT actuator's reach, k
CVT_RATE_LIMIT_PER_S = 4.0  # its largest |dk/dt|: the whole range in under a second


def _cvt(cvt_ratio: float) -> Design:
    try:
        T = cvt_transmission(cvt_ratio)
    except MechanismError as exc:
        raise DesignError("cvt_ratio", exc.reason) from None
    k = float(cvt_ratio)
    return Design("cvt", (0.3, 0.3), (0.3, 0.3), (math.pi / 4, math.pi / 4 + math.pi / (2 * k)),
                  tuple(tuple(float(x) for x in row) for row in T.tolist()), k, CVT_RATIO_RANGE, CVT_RATE_LIMIT_PER_S)


FIVEBAR_BRAKES = (0, 1, 2, 3)  # both base joints (the pose) and both elbows: six reference forces beyond the base pair


def _fivebar(cvt_ratio: float, brakes=None) -> Design:
    # d = 0.1 m, proximal 0.2 m, distal 0.3 m: the endpoint at the 2-link's (0, 0.4243) m, both elbows outwards
    L, start = (0.2, 0.2, 0.3, 0.3), (0.0, 0.4243)
    fb = fivebar.make_fivebar(0.1, L[:2], L[2:])
    q0 = tuple(float(x) for x in fivebar.inverse_kinematics(fb, start).theta[:2])
    try:
        if isinstance(brakes, str):
            brakes = [int(x) for x in brakes.split(",")]
        joints = fivebar.parse_brakes(FIVEBAR_BRAKES if brakes is None else brakes)
    except ValueError:
        raise DesignError("brakes", f"expected joint indices 'I,J,...' (0-4), got {brakes!r}") from None
    except MechanismError as exc:
        raise DesignError("brakes", exc.reason) from None
    if joints[:2] != (0, 1):
        raise DesignError("brakes", f"the live five-bar brakes both base joints 0 and 1 (their encoders give the pose), "
                                    f"got {list(joints)}")
    return Design("fivebar", L, (0.15,) * 4, q0, mechanism="fivebar", braked_joints=joints, base_m=0.1)


DESIGNS = {"2link": _two_link, "3link": _three_link, "cvt": _cvt, "fivebar": _fivebar}


def design(name: str, cvt_ratio: float = 1.0, cvt_ratio_range=None, cvt_rate_limit_per_s: float | None = None,
           brakes=None) -> Design:
    """The design ``name`` (a key of ``DESIGNS``); ``cvt_ratio`` is k of Eq. 10 and only the cvt design has one.

    ``cvt_ratio_range`` ([min, max]) and ``cvt_rate_limit_per_s`` replace the CVT actuator's (None or
    empty: the design's). A fixed k may lie outside the range (a pulley pair, or crossed tendons for
    k < 0); a k the CVT turns starts inside it (``passive_haptics.parameters.resolve_design``).

    >>> from passive_haptics.device.designs import design
    >>> d = design("cvt", 2.0)
    >>> d.brakes, d.transmission, [round(math.degrees(b), 3) for b in d.q0_rad]
    (2, ((1.0, 0.0), (-2.0, 2.0)), [45.0, 90.0])
    """
    if name not in DESIGNS:
        raise DesignError("design", f"expected one of {', '.join(DESIGNS)}, got {name!r}")
    if name != "cvt" and cvt_ratio != 1.0:
        raise DesignError("cvt_ratio", f"the {name} design has no CVT (brakes on the joints): "
                                       f"cvt_ratio is for design = \"cvt\", got {cvt_ratio:g}")
    if isinstance(cvt_ratio, bool) or not isinstance(cvt_ratio, (int, float)) or not math.isfinite(cvt_ratio):
        raise DesignError("cvt_ratio", f"expected a finite number, got {cvt_ratio!r}")
    if brakes and name != "fivebar":
        raise DesignError("brakes", f"the {name} design brakes every joint: brakes is for design = \"fivebar\"")
    d = _fivebar(cvt_ratio, brakes or None) if name == "fivebar" else DESIGNS[name](cvt_ratio)
    if d.cvt_ratio is None:
        if cvt_ratio_range or cvt_rate_limit_per_s:
            raise DesignError("cvt_ratio_range" if cvt_ratio_range else "cvt_rate_limit_per_s",
                              f"the {name} design has no CVT: the actuator's range and rate are for design = \"cvt\"")
        return d
    lo, hi = d.cvt_ratio_range if not cvt_ratio_range else _ratio_range(cvt_ratio_range)
    rate = d.cvt_rate_limit_per_s if not cvt_rate_limit_per_s else float(cvt_rate_limit_per_s)
    if not (isinstance(rate, float) and math.isfinite(rate) and rate > 0):
        raise DesignError("cvt_rate_limit_per_s", f"expected a rate > 0 per second, got {cvt_rate_limit_per_s!r}")
    return replace(d, cvt_ratio_range=(lo, hi), cvt_rate_limit_per_s=rate)


def _ratio_range(value) -> tuple[float, float]:
    ok = (isinstance(value, (list, tuple)) and len(value) == 2
          and all(not isinstance(x, bool) and isinstance(x, (int, float)) and math.isfinite(x) for x in value))
    if not ok or not 0 < value[0] <= value[1]:
        raise DesignError("cvt_ratio_range", f"expected [min, max] with 0 < min ≤ max, got {value!r}")
    return float(value[0]), float(value[1])


def launch_args(spec: str) -> list[str]:
    """The experiments' launch arguments of a design written ``NAME``, ``cvt:K`` (the tendon arm at ratio K),
    ``cvt:K:MODE`` (its CVT in ``cvt_mode`` MODE from K on, e.g. ``cvt:1:planner``) or ``fivebar:IJ...`` (the
    five-bar braked on the joints of those digits, no commas, so a list of designs stays comma-separated).

    >>> launch_args("cvt:2"), launch_args("3link"), launch_args("cvt:1:planner")
    (['design=cvt', 'cvt_ratio=2'], ['design=3link'], ['design=cvt', 'cvt_ratio=1', 'cvt_mode=planner'])
    >>> launch_args("fivebar:012")
    ['design=fivebar', 'brakes=0,1,2']
    """
    name, _, rest = spec.partition(":")
    if name == "fivebar":
        return [f"design={name}"] + ([f"brakes={','.join(rest)}"] if rest else [])
    k, _, mode = rest.partition(":")
    return [f"design={name}"] + ([f"cvt_ratio={k}"] if k else []) + ([f"cvt_mode={mode}"] if mode else [])


def arm_of(params: dict) -> tuple[list[float], list | None]:
    """(links, T rows or None) of a node's parameter table (a run's manifest), as the node resolved them.

    A node's ``link_lengths_m`` ([] = the design's) and its ``design``/``cvt_ratio``;
    tables from before the designs (no ``design`` key) keep their links and ``transmission``.
    """
    if "design" not in params:
        return [float(x) for x in params.get("link_lengths_m", [0.3, 0.3])], params.get("transmission") or None
    d = design(params["design"], params.get("cvt_ratio", 1.0))
    links = params.get("link_lengths_m") or d.link_lengths_m
    return [float(x) for x in links], d.transmission_rows
