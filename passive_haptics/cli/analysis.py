"""``phd fme``, ``phd guide``, ``phd workspace``: mechanism analysis on the command line.

Thin front end over ``passive_haptics.mechanism``: parse and check the values
(every bad one is a ``CliError`` naming the option, exit code 2), call the
library, print text or ``--json`` on stdout, draw ``--plot FILE.png``.
Angles are in degrees unless ``--rad`` is given (velocities then in deg/s).
Every number is bounded to a physically sensible range, so nothing overflows:
a command never prints a numpy warning, a traceback or a NaN.
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import os
import sys
import warnings

import numpy as np

from passive_haptics import mechanism as mech
from passive_haptics.errors import CliError

# ---------------------------------------------------------------- parsing ---


# Magnitude bound for forces (N), torques (N·m), positions (m), angles and velocities
# (deg or rad): far beyond any device, far below where products of them overflow.
LIMIT = 1e6
# Link lengths, m: a micrometre to a thousand kilometres.
LINK_RANGE = (1e-6, 1e6)
# CVT pulley ratio |k| (Eq. 10): beyond it the Jacobian is numerically singular.
CVT_RANGE = (1e-3, 1e3)


def _numbers(text: str, option: str, count: int | None = None, what: str = "values",
             limit: float | None = LIMIT, shown: str | None = None) -> list[float]:
    """Comma-separated finite numbers, |x| ≤ ``limit``; ``count`` checks how many.

    ``shown`` is the whole option value quoted in errors (a row of --transmission is part of one).
    """
    shown = text if shown is None else shown
    try:
        values = [float(tok) for tok in text.split(",")]
    except ValueError:
        raise CliError(f"{option} {shown!r}: expected comma-separated numbers") from None
    if not all(math.isfinite(v) for v in values):
        raise CliError(f"{option} {shown!r}: values must be finite (no NaN or inf)")
    if count is not None and len(values) != count:
        raise CliError(f"{option} {shown!r}: expected {count} {what}, got {len(values)}")
    if limit is not None and any(abs(v) > limit for v in values):
        raise CliError(f"{option} {shown!r}: values must be at most {limit:g} in magnitude")
    return values


def _in_range(value: float, option: str, low: float, high: float, unit: str = "", low_open: bool = False) -> float:
    """A finite number in [low, high] (or (low, high] with ``low_open``)."""
    ok = math.isfinite(value) and (value > low if low_open else value >= low) and value <= high
    if not ok:
        lo = f"> {low:g}" if low_open else f"≥ {low:g}"
        raise CliError(f"{option} {value:g}: must be a finite number {lo} and ≤ {high:g}{' ' + unit if unit else ''}")
    return value


def _positive(value: float, option: str, high: float = LIMIT, unit: str = "") -> float:
    return _in_range(value, option, 0.0, high, unit, low_open=True)


def _require_finite(option: str, *arrays) -> None:
    """The last guard against a silent NaN: results of bounded inputs must be finite."""
    for a in arrays:
        if a is not None and not np.all(np.isfinite(np.asarray(a, dtype=float))):
            raise CliError(f"{option}: the result is not finite (overflow); use smaller values")


def _plot_path(path: str | None) -> str | None:
    """``--plot FILE.png``, checked before any work: PNG only, a file in an existing directory."""
    if path is None:
        return None
    if not path.strip():
        raise CliError("--plot '': expected a file name ending in .png")
    if os.path.isdir(path):
        raise CliError(f"--plot {path!r}: is a directory; expected a file name ending in .png")
    if not path.lower().endswith(".png") or os.path.basename(path).lower() == ".png":
        raise CliError(f"--plot {path!r}: only PNG figures are written; the file name must end in .png")
    parent = os.path.dirname(path) or "."
    if not os.path.isdir(parent):
        raise CliError(f"--plot {path!r}: directory {parent!r} does not exist")
    return path


def _quiet(command):
    """Run a command with numpy's floating-point warnings off: inputs are bounded and the results
    checked with ``_require_finite``, so a warning could only be noise before a clean error."""

    @functools.wraps(command)
    def run(args):
        with np.errstate(all="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            return command(args)

    return run


def _cvt_ratio(k: float, option: str) -> float:
    if k == 0:
        raise CliError(f"{option} 0: the ratio k must be non-zero (k = 0 decouples θ2 from the brakes)")
    if not CVT_RANGE[0] <= abs(k) <= CVT_RANGE[1]:
        raise CliError(f"{option} {k:g}: the ratio |k| must be between {CVT_RANGE[0]:g} and {CVT_RANGE[1]:g} "
                       f"(beyond, the arm of Eq. 10 is numerically singular)")
    return k


class Mechanism:
    """The mechanism named on the command line: links, transmission, angle units."""

    def __init__(self, args: argparse.Namespace):
        self.links = np.array(_numbers(args.links, "--links", what="link lengths", limit=None))
        if np.any(self.links <= 0):
            raise CliError(f"--links {args.links!r}: link lengths must be > 0 (m)")
        if np.any((self.links < LINK_RANGE[0]) | (self.links > LINK_RANGE[1])):
            raise CliError(f"--links {args.links!r}: link lengths must be between {LINK_RANGE[0]:g} and "
                           f"{LINK_RANGE[1]:g} m")
        self.n = self.links.size
        if self.n < 2:
            # One link moves the endpoint on a circle only: no 2x2 Jacobian, FME or wall to follow.
            raise CliError(f"--links {args.links!r}: the analysis needs at least two links (a planar "
                           f"endpoint has two coordinates), got {self.n}")
        self.rad = bool(getattr(args, "rad", False))
        self.unit = "rad" if self.rad else "deg"
        self.transmission = None
        self.transmission_option = None
        if getattr(args, "cvt", None) is not None:
            if self.n != 2:
                raise CliError(f"--cvt: the tendon-coupled arm (Eq. 10) has two links, --links gives {self.n}")
            k = _cvt_ratio(_numbers(args.cvt, "--cvt", 1, "ratio", limit=None)[0], "--cvt")
            self.transmission = mech.cvt_transmission(k)
            self.transmission_option = "--cvt"
        elif getattr(args, "transmission", None) is not None:
            text = args.transmission
            rows = [r for r in text.split(";")]
            if len(rows) != self.n:
                raise CliError(f"--transmission {text!r}: expected {self.n} rows separated by ';' "
                               f"(a {self.n}x{self.n} matrix for {self.n} joints), got {len(rows)}")
            T = [_numbers(r, "--transmission", self.n, f"entries per row ({self.n}x{self.n} matrix)", shown=text)
                 for r in rows]
            try:
                self.transmission = mech.validate_transmission(T, self.n)
            except mech.MechanismError as exc:
                raise CliError(f"--transmission {text!r}: {exc.reason}") from None
            self.transmission_option = "--transmission"

    def angles(self, text: str, option: str) -> np.ndarray:
        values = np.array(_numbers(text, option, self.n, f"angles (one per joint, --links has {self.n})"))
        return values if self.rad else np.radians(values)

    def rates(self, text: str, option: str) -> np.ndarray:
        values = np.array(_numbers(text, option, self.n, f"velocities (one per brake, --links has {self.n})"))
        return values if self.rad else np.radians(values)

    def band(self, value: float, option: str = "--delta") -> float:
        """A stick band ≥ 0 in the angle unit per s, returned in rad/s."""
        value = _in_range(value, option, 0.0, LIMIT, f"{self.unit}/s")
        return value if self.rad else math.radians(value)

    def out_angle(self, radians):
        return np.asarray(radians) if self.rad else np.degrees(radians)

    def jacobian(self, theta) -> np.ndarray:
        return mech.jacobian(self.links, theta, self.transmission)

    def regular_jacobian(self, theta, option: str = "--q") -> np.ndarray:
        J = self.jacobian(theta)
        try:
            mech.require_regular(J, option)
        except mech.SingularConfigurationError:
            shown = ",".join(f"{v:g}" for v in self.out_angle(theta))
            if self.transmission is not None and _is_regular(mech.joint_jacobian(self.links, theta)):
                # The arm itself is regular: J_θ T is singular only numerically, T is ill-conditioned.
                raise CliError(f"{self.transmission_option}: with --q {shown} the brake-coordinate Jacobian "
                               f"J_θ T is numerically singular although the arm itself is not: the "
                               f"transmission is too close to singular (ill-conditioned)") from None
            raise CliError(f"{option} {shown}: singular configuration (the arm is stretched or folded, "
                           f"J Jᵀ is not invertible): the FME and the reference forces are undefined there") from None
        return J


def _is_regular(J) -> bool:
    try:
        mech.require_regular(J)
    except mech.SingularConfigurationError:
        return False
    return True


def _jsonable(x):
    """numpy → plain Python for json; NaN/inf become null (documented, never silent)."""
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, (np.bool_, bool)):
        return bool(x)
    if isinstance(x, (np.integer, int)):
        return int(x)
    if isinstance(x, (np.floating, float)):
        return float(x) if math.isfinite(x) else None
    return x


def _print_json(payload: dict) -> None:
    print(json.dumps(_jsonable(payload), indent=2, allow_nan=False))


def _common(p: argparse.ArgumentParser, transmission: bool = True) -> None:
    p.add_argument("--links", required=True, metavar="L1,L2[,...]",
                   help=f"two or more link lengths in m, each between {LINK_RANGE[0]:g} and {LINK_RANGE[1]:g}")
    if transmission:
        g = p.add_mutually_exclusive_group()
        g.add_argument("--transmission", metavar='"a,b;c,d"',
                       help="n x n matrix T from brake coordinates β to joint angles, θ = T β (rows separated by ';')")
        g.add_argument("--cvt", metavar="K", help="tendon-coupled 2-link of Eq. 10, θ2 = kθ3 − kθ1, brakes on θ1 and θ3 "
                                                   f"({CVT_RANGE[0]:g} ≤ |k| ≤ {CVT_RANGE[1]:g})")
    p.add_argument("--rad", action="store_true", help="angles in rad (velocities rad/s) instead of degrees")
    p.add_argument("--json", action="store_true", help="machine-readable output on stdout")
    p.add_argument("--plot", metavar="FILE.png", help="write a figure; PNG only, the name must end in .png")


# phd guide: without --steps, run until at rest for good, at most this many steps.
GUIDE_MAX_STEPS = 5000
STEPS_MAX = 1_000_000
DT_MAX = 1.0                  # s: a quasi-static step longer than a second says nothing
STIFFNESS_MAX = 1e9           # N/m
DAMPING_RANGE = (1e-6, 1e6)   # N·m·s/rad: β̇ = τ / b stays far from overflow


def register(subparsers) -> None:
    """Add ``fme``, ``guide`` and ``workspace`` to the ``phd`` subcommands."""
    p = subparsers.add_parser(
        "fme", help="FME, reference forces, passive FME and displayability at one configuration (Figs. 4-5, 11)",
        description="Force manipulability ellipsoid (Eq. 6) of a planar arm with brakes, its reference forces, "
                    "the passive FME for a joint-velocity sign pattern and the display of a desired force "
                    "(Eq. 8). Forces in N per N·m of brake torque (‖τ‖ ≤ 1), lengths in m.")
    _common(p)
    p.add_argument("--q", required=True, metavar="Q1,Q2[,...]", help="joint angles θ (deg, or rad with --rad)")
    p.add_argument("--qdot", metavar="V1,V2[,...]",
                   help="brake-coordinate velocities (deg/s, or rad/s with --rad); only their signs select the passive FME")
    p.add_argument("--delta", type=float, default=0.0,
                   help="stick band: |velocity| below it counts as at rest (deg/s or rad/s; default 0)")
    p.add_argument("--desired", metavar="FX,FY", help="desired endpoint force F_Cd in N")
    p.add_argument("--strategy", choices=mech.STRATEGIES, default="nearest_reference",
                   help="approximation reported as desired.approximation (both are in desired.strategies)")
    p.add_argument("--cvt-sweep", metavar="K1,K2,...",
                   help="with a 2-link: reference forces for each CVT ratio k (Fig. 11), added to the JSON and the plot")
    p.set_defaults(func=_quiet(cmd_fme))

    p = subparsers.add_parser(
        "guide", help="quasi-static wall following: penetration, modes, locking, SDOF verdict (Figs. 7-9)",
        description="Simulate a human pushing the endpoint along a virtual wall rendered by brakes "
                    "(Section 5): inertia neglected, joint velocity = net torque / damping, brakes as Coulomb "
                    "friction with the capacity of the passive constraint (Eqs. 3-4). With --links 1,1 the "
                    "defaults are the paper's Fig. 7(a) (q = 45,90 deg, wall through the endpoint with its "
                    "normal along reference force A, τ_H = 1 N·m per brake), which locks at step 321; add '--wall-normal C' "
                    "for Fig. 7(b), which does not lock. Without --steps the run stops once the arm is at "
                    f"rest for good (e.g. locked), or after {GUIDE_MAX_STEPS} steps: the same set-up with "
                    "equal links of 0.05 m or longer locks within that.")
    _common(p)
    p.add_argument("--q", default=None, metavar="Q1,Q2[,...]", help="initial joint angles θ (default 45,90 deg)")
    p.add_argument("--wall-normal", default=None, metavar="NX,NY|LABEL",
                   help="outward wall normal n_s, or a reference-force label (A-D, R1+...) to take its direction "
                        "(default A, or R1- for other than two brakes)")
    p.add_argument("--wall-point", metavar="X,Y", help="a point of the wall in m (default: the initial endpoint)")
    h = p.add_mutually_exclusive_group()
    h.add_argument("--human-force", metavar="FX,FY", help="constant human endpoint force in N")
    h.add_argument("--human-torque", metavar="T1,T2[,...]",
                   help="constant human torques per brake in N·m (default 1 each: τ_H1 > 0, τ_H2 > 0 as in Fig. 7)")
    p.add_argument("--stiffness", type=float, default=1000.0,
                   help=f"wall stiffness k in N/m, > 0 and ≤ {STIFFNESS_MAX:g} (default 1000)")
    p.add_argument("--damping", type=float, default=1.0,
                   help=f"joint damping b in N·m·s/rad, {DAMPING_RANGE[0]:g} to {DAMPING_RANGE[1]:g} (default 1)")
    p.add_argument("--steps", type=int, default=None,
                   help=f"run exactly this many steps, 1 to {STEPS_MAX} (default: until the arm is at rest for "
                        f"good, e.g. locked, at most {GUIDE_MAX_STEPS} steps)")
    p.add_argument("--dt", type=float, default=1e-3, help=f"step in s, > 0 and ≤ {DT_MAX:g} (default 0.001)")
    p.add_argument("--delta", type=float, default=None,
                   help="stick band in deg/s (rad/s with --rad); default 0.001 rad/s")
    p.set_defaults(func=_quiet(cmd_guide))

    p = subparsers.add_parser(
        "workspace", help="heat map of a design index over the reachable workspace (Section 6)",
        description="Evaluate an index at every reachable point of an N x N grid over the workspace: "
                    "displayable_fraction (fraction of force directions in the passive FME, averaged over "
                    "velocity directions), worst_angle (worst angle to the nearest displayable direction), "
                    "isotropy (FME σ_min/σ_max), manipulability (√det J Jᵀ, m²). A redundant arm takes its "
                    "best posture at each point.")
    _common(p)
    p.add_argument("--index", choices=mech.INDEXES, default="displayable_fraction", help="index to map")
    p.add_argument("--grid", type=int, default=41, help="N for an N x N grid of endpoint positions (default 41)")
    p.add_argument("--elbow", choices=("up", "down"), default="up",
                   help="inverse-kinematics branch: up is θ2 ≥ 0, the paper's posture (default up)")
    p.add_argument("--postures", type=int, default=12, help="postures tried per point for 3+ links (default 12)")
    p.add_argument("--velocity-directions", type=int, default=24, help="velocity directions sampled (default 24)")
    p.add_argument("--force-directions", type=int, default=180, help="force directions sampled (default 180)")
    p.set_defaults(func=_quiet(cmd_workspace))


# -------------------------------------------------------------------- fme ---


def _cone_opening(cone_edges: np.ndarray, full: bool) -> float:
    if full:
        return 2 * math.pi
    if len(cone_edges) < 2:
        return 0.0
    a, b = cone_edges[0], cone_edges[1]
    return math.acos(max(-1.0, min(1.0, float(a @ b) / float(np.linalg.norm(a) * np.linalg.norm(b)))))


def _reference_table(refs: mech.ReferenceForces) -> list[dict]:
    return [{"label": label, "released_brake": int(refs.released[k]) + 1, "torque": refs.torques[k],
             "force": refs.forces[k], "direction_deg": math.degrees(math.atan2(refs.forces[k][1], refs.forces[k][0]))}
            for k, label in enumerate(refs.labels)]


def analyse_fme(m: Mechanism, theta, qdot=None, desired=None, delta=0.0, strategy="nearest_reference") -> dict:
    """Everything ``phd fme`` reports, as a JSON-ready dict (SI units, angles per ``m.unit``)."""
    J = m.regular_jacobian(theta)
    ell = mech.fme(J)
    refs = mech.reference_forces(J)
    out = {
        "links": m.links, "q": m.out_angle(theta), "angle_unit": m.unit,
        "transmission": m.transmission,
        "brake_coordinates": m.out_angle(mech.brake_coordinates(theta, m.transmission)),
        "endpoint": mech.forward_kinematics(m.links, theta),
        "jacobian": J,
        "fme": {"semi_axes": ell.semi_axes, "directions": ell.directions,
                "isotropy": mech.isotropy(J), "manipulability": mech.manipulability(J)},
        "reference_forces": _reference_table(refs),
        "units": {"endpoint": "m", "jacobian": "m/rad (w.r.t. brake coordinates)",
                  "fme.semi_axes": "N per N·m of brake torque", "reference_forces.force": "N (‖τ‖ = 1 N·m)",
                  "reference_forces.torque": "N·m", "desired.force": "N", "desired.dot_v": "W (F·v)",
                  "passive_cone.endpoint_velocity": "m/s"},
    }
    qd = np.zeros(m.n) if qdot is None else qdot
    pattern = mech.velocity_pattern(qd, delta)
    cone = mech.passive_cone(J, pattern, refs)
    v = J @ qd
    if qdot is not None:
        edges = cone.edges[cone.mask]
        out["passive_cone"] = {
            "pattern": pattern, "edges": edges, "labels": [l for l, k in zip(cone.labels, cone.mask) if k],
            "full": bool(cone.full), "endpoint_velocity": v,
            "opening_deg": math.degrees(_cone_opening(edges, bool(cone.full)))}
    if desired is not None:
        F = np.asarray(desired, dtype=float)
        strategies = {}
        for name in mech.STRATEGIES:
            a = mech.approximate_force(J, pattern, F, name, cone=cone)
            strategies[name] = {
                "approximation": a.force, "along": cone.labels[a.edge] if a.edge >= 0 else None,
                "angle_error_deg": math.degrees(a.angle_error), "magnitude_error": a.magnitude_error,
                "error_norm": float(np.linalg.norm(a.force - F)),
                "torque_error_norm": float(np.linalg.norm(J.T @ (a.force - F)))}
        a = mech.approximate_force(J, pattern, F, strategy, cone=cone)
        dot_v = float(F @ v)
        # F ⊥ v computes as ±1e-18, not 0: rounding noise would read as a sign for Eq. 8.
        dot_v = 0.0 if abs(dot_v) <= 1e-12 * float(np.linalg.norm(F) * np.linalg.norm(v)) else dot_v
        out["desired"] = {
            "force": F, "displayable": bool(a.displayable), "dot_v": dot_v,
            "nearest_reference": cone.labels[a.nearest] if a.nearest >= 0 else None,
            "angle_to_nearest_deg": math.degrees(a.angle_to_nearest) if a.nearest >= 0 else None,
            "approximation": a.force, "strategy": strategy, "strategies": strategies,
            "desired_torque": J.T @ F}
    return out


def cvt_sweep(m: Mechanism, theta, ks: list[float]) -> list[dict]:
    """Reference forces of the Eq. 10 arm for each ratio k (Fig. 11)."""
    rows = []
    for k in ks:
        _cvt_ratio(k, "--cvt-sweep")
        J = mech.jacobian(m.links, theta, mech.cvt_transmission(k))
        try:
            mech.require_regular(J, "--cvt-sweep")
        except mech.SingularConfigurationError:
            raise CliError(f"--cvt-sweep {k:g}: singular configuration for this ratio") from None
        rows.append({"k": k, "reference_forces": _reference_table(mech.reference_forces(J))})
    return rows


def cmd_fme(args) -> int:
    plot = _plot_path(args.plot)
    m = Mechanism(args)
    theta = m.angles(args.q, "--q")
    qdot = m.rates(args.qdot, "--qdot") if args.qdot is not None else None
    desired = _numbers(args.desired, "--desired", 2, "force components") if args.desired is not None else None
    delta = m.band(args.delta)
    ks = None
    if args.cvt_sweep is not None:
        if m.n != 2:
            raise CliError(f"--cvt-sweep: the tendon-coupled arm (Eq. 10) has two links, --links gives {m.n}")
        ks = _numbers(args.cvt_sweep, "--cvt-sweep", limit=None)
    out = analyse_fme(m, theta, qdot, desired, delta, args.strategy)
    _require_finite("--links/--q", out["jacobian"], out["endpoint"], out["fme"]["semi_axes"],
                    [r["force"] for r in out["reference_forces"]])
    if desired is not None:
        _require_finite("--desired", out["desired"]["approximation"], out["desired"]["desired_torque"])
    if ks is not None:
        out["cvt_sweep"] = cvt_sweep(m, theta, ks)
    if plot is not None:
        plot_fme(m, theta, out, plot, qdot is not None)
    if args.json:
        _print_json(out)
    else:
        _print_fme(out)
    return 0


def _fmt(v, digits=4) -> str:
    arr = np.atleast_1d(np.asarray(v, dtype=float))
    # Rounding noise (1e-16 beside 1) reads as a real component; show it as 0.
    arr = np.where(np.abs(arr) < 1e-12 * max(1.0, float(np.abs(arr).max(initial=0.0))), 0.0, arr)
    return "[" + ", ".join(f"{x:.{digits}g}" for x in arr) + "]"


def _print_fme(out: dict) -> None:
    print(f"endpoint      {_fmt(out['endpoint'])} m")
    print(f"jacobian      {_fmt(out['jacobian'][0])}\n              {_fmt(out['jacobian'][1])} m/rad")
    f = out["fme"]
    print(f"FME           semi-axes {_fmt(f['semi_axes'])} N, major along {_fmt(f['directions'][0])}, "
          f"isotropy {float(f['isotropy']):.3f}")
    print("reference forces (one brake released, ‖τ‖ = 1 N·m):")
    for r in out["reference_forces"]:
        print(f"  {r['label']:4s} τ = {_fmt(r['torque'], 3):18s} F = {_fmt(r['force'])} N  ({r['direction_deg']:.1f}°)")
    if "passive_cone" in out:
        c = out["passive_cone"]
        shape = "whole FME (no brake moving)" if c["full"] else f"bounded by {', '.join(c['labels']) or 'nothing (only F = 0)'}"
        print(f"passive FME   pattern {list(map(int, c['pattern']))}: {shape}, opening {c['opening_deg']:.1f}°")
    if "desired" in out:
        d = out["desired"]
        verdict = "displayable" if d["displayable"] else "NOT displayable"
        print(f"desired       F = {_fmt(d['force'])} N: {verdict} (F·v = {d['dot_v']:.4g} W)")
        if d["nearest_reference"] is not None:
            print(f"              nearest bounding reference force {d['nearest_reference']}, {d['angle_to_nearest_deg']:.1f}° away")
        for name, s in d["strategies"].items():
            print(f"  {name:18s} {_fmt(s['approximation'])} N, angle error {s['angle_error_deg']:.1f}°, "
                  f"magnitude error {s['magnitude_error']:+.4g} N")
    for row in out.get("cvt_sweep", []):
        dirs = ", ".join(f"{r['label']} {r['direction_deg']:.1f}°" for r in row["reference_forces"])
        print(f"cvt k = {row['k']:<6g} {dirs}")


# ------------------------------------------------------------------ guide ---


def _verdict_text(verdict, n: int) -> tuple[bool, str]:
    """(JSON value, text) of the Fig. 9 verdict: impossible when every signed SDOF tangent points
    into the wall, possible when one points out; not applicable when τ_H = 0 sets no sign at all
    (the JSON stays a bool, true: no signed tangent points into the wall, so nothing can lock)."""
    pushed = [i for i in range(n) if verdict.signs[i] != 0]
    if not pushed:
        return True, "not applicable (no human push, τ_H = 0: no SDOF line has a direction to take)"

    def names(idx):
        return " and ".join(", ".join(f"SDOF{i + 1}" for i in idx).rsplit(", ", 1))

    if verdict.possible:
        out = [i for i in range(n) if verdict.outward[i]]
        many = len(out) > 1
        return True, (f"possible (Fig. 9: the signed tangent{'s' if many else ''} of {names(out)} "
                      f"point{'' if many else 's'} out of the wall)")
    if len(pushed) == n:
        every = "both signed SDOF tangents point" if n == 2 else f"all {n} signed SDOF tangents point"
    else:
        many = len(pushed) > 1
        every = (f"the signed tangent{'s' if many else ''} of {names(pushed)}, the only "
                 f"line{'s' if many else ''} pushed, point{'' if many else 's'}")
    return False, f"impossible (Fig. 9: {every} into the wall)"


def cmd_guide(args) -> int:
    plot = _plot_path(args.plot)
    m = Mechanism(args)
    theta = m.angles(args.q, "--q") if args.q is not None else np.radians([45.0, 90.0] if m.n == 2 else [45.0] + [90.0 / (m.n - 1)] * (m.n - 1))
    stiffness = _positive(args.stiffness, "--stiffness", STIFFNESS_MAX, "N/m")
    damping = _in_range(args.damping, "--damping", *DAMPING_RANGE, "N·m·s/rad")
    dt = _positive(args.dt, "--dt", DT_MAX, "s")
    if args.steps is not None and not 1 <= args.steps <= STEPS_MAX:
        raise CliError(f"--steps {args.steps}: must be between 1 and {STEPS_MAX}")
    steps = GUIDE_MAX_STEPS if args.steps is None else args.steps
    delta = 1e-3 if args.delta is None else m.band(args.delta)
    J = m.regular_jacobian(theta)
    x0 = mech.forward_kinematics(m.links, theta)
    labels = mech.reference_labels(m.n)
    if args.wall_normal is None:
        args.wall_normal = labels[0]  # A for two brakes: Fig. 7(a)
    if args.wall_normal.strip() in labels:  # a label: the direction of that reference force
        normal = mech.reference_forces(J).forces[labels.index(args.wall_normal.strip())]
        normal_from = args.wall_normal.strip()
    else:
        if args.wall_normal[:1].isalpha():
            raise CliError(f"--wall-normal {args.wall_normal!r}: expected NX,NY or one of the labels {', '.join(labels)}")
        normal = np.array(_numbers(args.wall_normal, "--wall-normal", 2, "components", limit=None))
        normal_from = None
    top = float(np.abs(normal).max())
    if not top > 0:
        raise CliError(f"--wall-normal {args.wall_normal!r}: must be a non-zero vector")
    normal = normal / top  # scaled first: hypot of huge components would overflow
    normal = normal / np.hypot(*normal)
    point = (np.array(_numbers(args.wall_point, "--wall-point", 2, "coordinates"))
             if args.wall_point is not None else x0)
    human = {}
    if args.human_force is not None:
        human["human_force"] = np.array(_numbers(args.human_force, "--human-force", 2, "force components"))
        tau_h0 = J.T @ human["human_force"]
    else:
        tau = (_numbers(args.human_torque, "--human-torque", m.n, f"torques (one per brake, --links has {m.n})")
               if args.human_torque is not None else [1.0] * m.n)
        human["human_torque"] = np.array(tau)
        tau_h0 = human["human_torque"]
    beta0 = mech.brake_coordinates(theta, m.transmission)
    run = mech.simulate_guidance(m.links, beta0, point, normal, stiffness=stiffness, damping=damping, dt=dt,
                                 steps=steps, delta=delta, transmission=m.transmission,
                                 until_rest=args.steps is None, **human)
    # Bounded inputs keep every value finite; should one not be, say so rather than print NaN.
    push = "--human-force" if args.human_force is not None else "--human-torque"
    _require_finite(f"{push}, --stiffness, --damping, --dt, --wall-point", run.endpoint, run.penetration,
                    run.velocity, run.brake_torque, run.beta)
    curvature = mech.sdof_acceleration(m.links, theta, m.transmission)
    verdict = mech.guidance_verdict(J, normal, tau_h0, curvature)
    possible, verdict_text = _verdict_text(verdict, m.n)
    f_h0 = np.linalg.lstsq(J.T, tau_h0, rcond=None)[0]
    rows = run.penetration.size
    out = {
        "links": m.links, "q": m.out_angle(theta), "angle_unit": m.unit, "transmission": m.transmission,
        "wall": {"point": point, "normal": normal, "normal_from_reference": normal_from, "stiffness": stiffness},
        "human": {"force": human.get("human_force"), "torque": human.get("human_torque"),
                  "initial_torque": tau_h0, "presses_into_wall": bool(f_h0 @ normal < 0)},
        "damping": damping, "dt": dt, "steps": rows, "max_steps": steps, "until_rest": args.steps is None,
        "at_rest": run.at_rest, "delta_rad_s": delta,
        "penetration": run.penetration, "endpoint": run.endpoint,
        "modes": [[mech.MODE_NAMES[int(c)] for c in row] for row in run.modes],
        "velocity": m.out_angle(run.velocity), "brake_torque": run.brake_torque,
        "locked": run.locked, "locked_step": run.locked_step if run.locked else None,
        "locked_time": run.locked_step * dt if run.locked else None,
        "max_penetration": float(run.penetration.max()),
        "sdof": {"tangents": verdict.tangents, "normals": verdict.normals, "signs": verdict.signs,
                 "signed_tangents": verdict.signed_tangents, "outward": verdict.outward},
        "guidance_possible": possible, "guidance_verdict": verdict_text.split(" (")[0],
        "units": {"penetration": "m (≥ 0)", "endpoint": "m", "velocity": f"{m.unit}/s per brake",
                  "brake_torque": "N·m", "wall.stiffness": "N/m", "damping": "N·m·s/rad", "dt": "s"},
    }
    if plot is not None:
        plot_guide(m, theta, run, out, plot)
    if args.json:
        _print_json(out)
    else:
        state = f"LOCKED at step {run.locked_step} (t = {run.locked_step * dt:.3f} s)" if run.locked else "did not lock"
        if args.steps is not None:
            stop = ""
        elif run.at_rest:
            stop = " (stopped: at rest for good)"
        else:
            stop = f" (the {steps}-step limit: still moving)"
        print(f"wall          point {_fmt(point)} m, normal {_fmt(normal)}" + (f" (reference force {normal_from})" if normal_from else ""))
        print(f"human         τ_H = {_fmt(tau_h0)} N·m at start" + (" (pressing into the wall)" if out["human"]["presses_into_wall"] else ""))
        print(f"run           {rows} steps of {dt:g} s{stop}: {state}; max penetration {run.penetration.max() * 1000:.3f} mm")
        print(f"final modes   {', '.join(out['modes'][-1])}; endpoint {_fmt(run.endpoint[-1])} m")
        for i in range(m.n):
            if verdict.signs[i] == 0:
                where = f"does not move (τ_H{i + 1} = 0)"
            else:
                where = f"points {'out of' if verdict.outward[i] else 'into/along'} the wall"
            sign = f"{int(verdict.signs[i]):+d}" if verdict.signs[i] else "0"
            print(f"SDOF{i + 1:<9d} t = {_fmt(verdict.tangents[i])}, sign {sign}: {where}")
        print(f"guidance      {verdict_text}")
    return 0


# -------------------------------------------------------------- workspace ---


def compute_workspace(m: Mechanism, index: str, grid: int, elbow: int, postures: int,
                      n_velocity: int, n_force: int, progress: bool = False):
    """Index map (grid, grid) over the workspace, NaN where unreachable; best posture for 3+ links."""
    from tqdm import tqdm

    g = mech.workspace_grid(m.links, grid, postures, elbow)
    theta = g.theta.reshape(-1, m.n)
    ok = np.all(np.isfinite(theta), axis=-1)
    values = np.full(theta.shape[0], np.nan)
    func = mech.workspace.INDEX_FUNCTIONS[index]
    todo = np.flatnonzero(ok)
    chunks = np.array_split(todo, max(1, len(todo) // 512))
    for chunk in tqdm(chunks, desc=f"phd workspace {index}", unit="chunk", disable=not progress, file=sys.stderr):
        if chunk.size:
            values[chunk] = func(m.jacobian(theta[chunk]), n_velocity, n_force)
    values = values.reshape(g.theta.shape[:-1])
    if np.all(np.isnan(values), axis=-1).all():
        return g, np.full((grid, grid), np.nan)
    pick = np.nanmax if mech.workspace.HIGHER_IS_BETTER[index] else np.nanmin
    with np.errstate(all="ignore"):
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            best = pick(values, axis=-1)
    return g, best


def cmd_workspace(args) -> int:
    plot = _plot_path(args.plot)
    m = Mechanism(args)  # rejects fewer than two links
    if not 2 <= args.grid <= 400:
        raise CliError(f"--grid {args.grid}: must be between 2 and 400")
    for opt, val, lo in (("--postures", args.postures, 1), ("--velocity-directions", args.velocity_directions, 4),
                         ("--force-directions", args.force_directions, 8)):
        if not lo <= val <= 10000:
            raise CliError(f"{opt} {val}: must be between {lo} and 10000")
    progress = not args.json and sys.stderr.isatty()
    g, values = compute_workspace(m, args.index, args.grid, +1 if args.elbow == "up" else -1, args.postures,
                                  args.velocity_directions, args.force_directions, progress)
    shown = m.out_angle(values) if args.index == "worst_angle" else values
    unit = {"displayable_fraction": "fraction of force directions (0-1)", "worst_angle": m.unit,
            "isotropy": "σ_min/σ_max (0-1)", "manipulability": "m²/rad²"}[args.index]
    finite = shown[np.isfinite(shown)]
    summary = {"reachable_fraction": float(np.isfinite(shown).mean()),
               "mean": float(finite.mean()) if finite.size else None,
               "min": float(finite.min()) if finite.size else None,
               "max": float(finite.max()) if finite.size else None}
    design = "cvt k=%g" % (m.transmission[1, 1]) if args.cvt else ("transmission" if m.transmission is not None else f"{m.n}-link")
    out = {"index": args.index, "unit": unit, "links": m.links, "transmission": m.transmission, "design": design,
           "grid": args.grid, "x": g.x, "y": g.y, "values": shown, "summary": summary,
           "note": "values[iy][ix] at (x[ix], y[iy]) in m; null where unreachable or singular"}
    if plot is not None:
        plot_workspace(m, g, shown, args.index, unit, design, plot)
    if args.json:
        _print_json(out)
    else:
        print(f"{args.index} over a {args.grid}x{args.grid} grid ({design}, links {_fmt(m.links)} m), unit {unit}")
        print(f"reachable {summary['reachable_fraction']:.1%}; mean {summary['mean']:.4g}, min {summary['min']:.4g}, max {summary['max']:.4g}"
              if finite.size else "no reachable non-singular point on the grid")
    return 0


# ------------------------------------------------------------------ plots ---


def _figure(ncols: int = 1, size=(6.0, 5.5)):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, ncols, figsize=(size[0] * ncols, size[1]), squeeze=False)
    return plt, fig, axes[0]


def _save(plt, fig, path: str) -> None:
    fig.tight_layout()
    try:
        fig.savefig(path, dpi=110, format="png")  # format pinned: the name was checked for .png
    except OSError as exc:
        raise CliError(f"--plot {path}: cannot write ({exc.strerror or exc})") from None
    except ValueError as exc:  # matplotlib's own refusals; never a traceback
        raise CliError(f"--plot {path}: cannot write ({exc})") from None
    finally:
        plt.close(fig)


def _arc_runs(ok: np.ndarray) -> list[np.ndarray]:
    """Index runs of True in a circular boolean array."""
    if ok.all():
        return [np.arange(ok.size + 1) % ok.size]
    start = int(np.argmin(ok))
    rolled = np.roll(ok, -start)
    runs, cur = [], []
    for i, flag in enumerate(rolled):
        if flag:
            cur.append((i + start) % ok.size)
        elif cur:
            runs.append(np.array(cur))
            cur = []
    if cur:
        runs.append(np.array(cur))
    return runs


def _ellipse(J, phis):
    u = np.stack([np.cos(phis), np.sin(phis)], -1)
    r = 1.0 / np.sqrt(np.einsum("ki,ij,kj->k", u, J @ J.T, u))
    return u * r[:, None]


REGION_PATTERNS = ((1, 1), (-1, 1), (-1, -1), (1, -1))  # the paper's regions 1-4
REGION_COLOURS = ("#9ecae1", "#fdd0a2", "#c7e9c0", "#dadaeb")


def plot_fme(m: Mechanism, theta, out: dict, path: str, have_qdot: bool) -> None:
    """Fig. 4 (allowed brake torques) and Fig. 5 (FME, passive FME, reference forces, desired force)."""
    J = np.asarray(out["jacobian"], dtype=float)
    two = m.n == 2
    sweep = out.get("cvt_sweep")
    plt, fig, axes = _figure(2 if (two and not sweep) else 1)
    phis = np.linspace(0, 2 * np.pi, 721)[:-1]
    pts = _ellipse(J, phis)
    refs = out["reference_forces"]
    if sweep:
        ax = axes[0]
        cmap = plt.get_cmap("viridis")
        for j, row in enumerate(sweep):
            colour = cmap(j / max(1, len(sweep) - 1))
            Jk = mech.jacobian(m.links, theta, mech.cvt_transmission(row["k"]))
            e = _ellipse(Jk, phis)
            ax.plot(*np.vstack([e, e[:1]]).T, color=colour, lw=0.8, alpha=0.5)
            for r in row["reference_forces"]:
                f = np.asarray(r["force"])
                ax.annotate("", xy=f, xytext=(0, 0), arrowprops=dict(arrowstyle="->", color=colour, lw=1.4))
                ax.text(*(f * 1.06), r["label"], color=colour, fontsize=8, ha="center", va="center")
            ax.plot([], [], color=colour, label=f"k = {row['k']:g}")
        ax.set_title("Reference forces of the Eq. 10 arm vs CVT ratio k (Fig. 11)\n"
                     "A, C (brake θ1 released) turn with k; B, D keep their direction")
        ax.legend(loc="best", fontsize=8)
        _force_axes(ax)
        _save(plt, fig, path)
        return
    ax_f = axes[-1]
    ax_f.plot(*np.vstack([pts, pts[:1]]).T, color="0.3", lw=1.2, label="FME (Eq. 6)")
    if have_qdot:
        pattern = np.asarray(out["passive_cone"]["pattern"], dtype=float)
        ok = mech.is_displayable(J, pattern, np.stack([np.cos(phis), np.sin(phis)], -1))
        for run in _arc_runs(ok):
            poly = np.vstack([[0, 0], pts[run], [0, 0]])
            ax_f.fill(*poly.T, color="#fdae6b", alpha=0.7, lw=0)
        ax_f.fill([], [], color="#fdae6b", alpha=0.7, label=f"passive FME, pattern {list(map(int, pattern))}")
        v = np.asarray(out["passive_cone"]["endpoint_velocity"], dtype=float)
        if np.hypot(*v) > 0:
            vv = v / np.hypot(*v) * 0.5 * float(np.max(np.abs(pts)))
            ax_f.annotate("", xy=vv, xytext=(0, 0), arrowprops=dict(arrowstyle="-|>", color="tab:green", lw=2))
            ax_f.text(*(vv * 1.12), "v", color="tab:green", fontsize=11, ha="center")
    elif two:
        for k, pat in enumerate(REGION_PATTERNS):
            ok = mech.is_displayable(J, np.array(pat, float), np.stack([np.cos(phis), np.sin(phis)], -1))
            for run in _arc_runs(ok):
                ax_f.fill(*np.vstack([[0, 0], pts[run], [0, 0]]).T, color=REGION_COLOURS[k], alpha=0.55, lw=0)
                mid = pts[run[len(run) // 2]] * 0.55
                ax_f.text(*mid, str(k + 1), fontsize=12, ha="center", va="center", weight="bold")
    for r in refs:
        f = np.asarray(r["force"])
        ax_f.annotate("", xy=f, xytext=(0, 0), arrowprops=dict(arrowstyle="->", color="k", lw=1.3))
        ax_f.text(*(f * 1.1), r["label"], fontsize=11, ha="center", va="center")
    if "desired" in out:
        d = out["desired"]
        F = np.asarray(d["force"], dtype=float)
        ax_f.annotate("", xy=F, xytext=(0, 0), arrowprops=dict(arrowstyle="-|>", color="tab:red", lw=2))
        ax_f.plot([], [], color="tab:red", lw=2, label=f"F_Cd ({'displayable' if d['displayable'] else 'not displayable'})")
        styles = {"nearest_reference": ("tab:purple", "--"), "projection": ("tab:blue", ":")}
        for name, s in d["strategies"].items():
            a = np.asarray(s["approximation"], dtype=float)
            if not d["displayable"] and np.hypot(*a) > 0:
                col, ls = styles[name]
                ax_f.plot([0, a[0]], [0, a[1]], color=col, ls=ls, lw=2.2, marker="o", markevery=[1], ms=7,
                          label=f"{name}: {s['angle_error_deg']:.0f}° off, |F| {np.hypot(*a):.2f} N")
    title = "Passive FME (Fig. 5)" if have_qdot else ("FME and passive FMEs of regions 1-4 (Fig. 5(a))" if two else "FME and reference forces")
    ax_f.set_title(f"{title}\nq = {_fmt(out['q'], 3)} {m.unit}")
    _force_axes(ax_f)
    ax_f.legend(loc="lower left", fontsize=8)
    if two:
        _plot_torque_plane(axes[0], out, have_qdot)
    _save(plt, fig, path)


def _force_axes(ax) -> None:
    ax.axhline(0, color="0.8", lw=0.6)
    ax.axvline(0, color="0.8", lw=0.6)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("F_x (N)")
    ax.set_ylabel("F_y (N)")


def _plot_torque_plane(ax, out: dict, have_qdot: bool) -> None:
    """Fig. 4: brake torques allowed by the passive constraint, inside ‖τ‖ ≤ 1."""
    phis = np.linspace(0, 2 * np.pi, 721)[:-1]
    circle = np.stack([np.cos(phis), np.sin(phis)], -1)
    ax.plot(*np.vstack([circle, circle[:1]]).T, color="0.3", lw=1.2)
    patterns = [np.asarray(out["passive_cone"]["pattern"], float)] if have_qdot else [np.array(p, float) for p in REGION_PATTERNS]
    for k, pat in enumerate(patterns):
        ok = np.all(pat * circle <= 1e-12, axis=-1)
        colour = "#fdae6b" if have_qdot else REGION_COLOURS[k]
        for run in _arc_runs(ok):
            ax.fill(*np.vstack([[0, 0], circle[run], [0, 0]]).T, color=colour, alpha=0.6, lw=0)
            if not have_qdot:
                ax.text(*(circle[run[len(run) // 2]] * 0.55), str(k + 1), fontsize=12, ha="center", weight="bold")
    for r in out["reference_forces"]:
        t = np.asarray(r["torque"])
        ax.plot(*t, "ko")
        ax.text(*(t * 1.15), r["label"], fontsize=11, ha="center", va="center")
    if "desired" in out:
        t = np.asarray(out["desired"]["desired_torque"], float)
        if np.hypot(*t) > 0:
            t = t / max(1.0, np.hypot(*t))
            ax.annotate("", xy=t, xytext=(0, 0), arrowprops=dict(arrowstyle="-|>", color="tab:red", lw=2))
            ax.text(*(t * 1.12), "τ_Cd", color="tab:red")
    ax.axhline(0, color="0.8", lw=0.6)
    ax.axvline(0, color="0.8", lw=0.6)
    ax.set_aspect("equal")
    ax.set_xlim(-1.35, 1.35)
    ax.set_ylim(-1.35, 1.35)
    ax.set_xlabel("τ_C1 (N·m)")
    ax.set_ylabel("τ_C2 (N·m)")
    ax.set_title("Allowed brake torques, ‖τ‖ ≤ 1 (Fig. 4)" + (
        f"\npattern {list(map(int, out['passive_cone']['pattern']))}" if have_qdot else "\nregions 1-4 of joint-velocity signs"))


def _sdof_path(m: Mechanism, theta, i: int, span: float = math.pi) -> np.ndarray:
    beta = mech.brake_coordinates(theta, m.transmission)
    s = np.linspace(-span, span, 361)
    b = np.repeat(beta[None, :], s.size, 0)
    b[:, i] += s
    return mech.forward_kinematics(m.links, mech.joint_angles(b, m.transmission))


def plot_guide(m: Mechanism, theta, run: mech.GuidanceRun, out: dict, path: str) -> None:
    """Figs. 7-9: the wall, the arm, the SDOF lines with t_i and n_i, the endpoint path."""
    plt, fig, axes = _figure(2, size=(6.0, 5.5))
    ax = axes[0]
    point = np.asarray(out["wall"]["point"], float)
    normal = np.asarray(out["wall"]["normal"], float)
    reach = float(m.links.sum())
    along = np.array([-normal[1], normal[0]])
    w = np.array([point - along * 2 * reach, point + along * 2 * reach])
    inside = np.array([w[0], w[1], w[1] - normal * 3 * reach, w[0] - normal * 3 * reach])
    ax.fill(*inside.T, color="0.85", label="wall W (inside)")
    ax.plot(*w.T, color="k", lw=1.5)
    ax.annotate("", xy=point + normal * 0.25 * reach, xytext=point,
                arrowprops=dict(arrowstyle="-|>", color="tab:red", lw=2))
    ax.text(*(point + normal * 0.3 * reach), "n_s", color="tab:red")
    colours = ("tab:blue", "tab:orange", "tab:green", "tab:purple")
    p0 = run.endpoint[0]
    for i in range(m.n):
        c = colours[i % 4]
        ax.plot(*_sdof_path(m, theta, i).T, color=c, lw=1, ls="--", label=f"SDOF{i + 1} (brake {i + 1} free)")
        t = np.asarray(out["sdof"]["signed_tangents"][i], float)
        t = t if np.hypot(*t) > 0 else np.asarray(out["sdof"]["tangents"][i], float)
        ax.annotate("", xy=p0 + t * 0.3 * reach, xytext=p0, arrowprops=dict(arrowstyle="-|>", color=c, lw=2))
        ax.text(*(p0 + t * 0.36 * reach), f"{'−' if out['sdof']['signs'][i] < 0 else ''}t{i + 1}", color=c)
        nrm = np.asarray(out["sdof"]["normals"][i], float)
        ax.annotate("", xy=p0 + nrm * 0.15 * reach, xytext=p0, arrowprops=dict(arrowstyle="->", color=c, lw=1))
        ax.text(*(p0 + nrm * 0.2 * reach), f"n{i + 1}", color=c, fontsize=8)
    arm0 = mech.joint_positions(m.links, theta)
    arm1 = mech.joint_positions(m.links, mech.joint_angles(run.beta[-1] + run.velocity[-1] * out["dt"], m.transmission))
    ax.plot(*arm0.T, "o-", color="0.2", lw=3, ms=5, label="arm at start")
    ax.plot(*arm1.T, "o-", color="0.6", lw=2, ms=4, label="arm at end")
    ax.plot(*run.endpoint.T, color="tab:red", lw=2, label="endpoint path")
    verdict = f"guidance {out['guidance_verdict']}"
    state = f"LOCKED at t = {out['locked_time']:.3f} s" if out["locked"] else "no locking"
    ax.set_title(f"Path guidance on a virtual wall (Figs. 7-9)\n{state}; Fig. 9: {verdict}")
    ax.set_aspect("equal")
    ax.set_xlim(-1.1 * reach, 1.1 * reach)
    ax.set_ylim(-1.1 * reach, 1.1 * reach)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.legend(loc="lower left", fontsize=7)
    ax2 = axes[1]
    t = np.arange(run.penetration.size) * out["dt"]
    ax2.plot(t, run.penetration * 1000, color="tab:red", label="penetration (mm)")
    ax2.set_xlabel("t (s)")
    ax2.set_ylabel("penetration (mm)")
    ax3 = ax2.twinx()
    for i in range(m.n):
        ax3.step(t, run.modes[:, i] + 0.08 * i, where="post", color=colours[i % 4], lw=1, label=f"mode brake {i + 1}")
    ax3.set_yticks(list(mech.MODE_NAMES), [mech.MODE_NAMES[k] for k in mech.MODE_NAMES])
    if out["locked"]:
        ax2.axvline(out["locked_time"], color="k", ls=":", label="locked")
    ax2.set_title("Penetration and brake modes per step")
    h1, l1 = ax2.get_legend_handles_labels()
    h2, l2 = ax3.get_legend_handles_labels()
    ax2.legend(h1 + h2, l1 + l2, loc="center right", fontsize=8)
    _save(plt, fig, path)


def plot_workspace(m: Mechanism, g: mech.workspace.WorkspaceGrid, values, index: str, unit: str, design: str,
                   path: str) -> None:
    """Heat map of a design index over the reachable workspace (Section 6)."""
    plt, fig, axes = _figure(1, size=(6.4, 5.5))
    ax = axes[0]
    mesh = ax.pcolormesh(g.x, g.y, np.ma.masked_invalid(values), shading="nearest", cmap="viridis")
    fig.colorbar(mesh, ax=ax, label=f"{index} ({unit})")
    phis = np.linspace(0, 2 * np.pi, 361)
    reach = m.links.sum()
    inner = max(0.0, m.links.max() - (m.links.sum() - m.links.max()))
    for r in (reach, inner):
        if r > 0:
            ax.plot(r * np.cos(phis), r * np.sin(phis), color="0.4", lw=0.8)
    ax.plot(0, 0, "k+", ms=10)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"{index} over the workspace\n{design}, links {_fmt(m.links, 3)} m")
    _save(plt, fig, path)
