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
import sys
import warnings

import numpy as np

from passive_haptics import mechanism as mech
from passive_haptics import plots
from passive_haptics.mechanism.guidance import TANGENT_TOL
from passive_haptics.cli import args as cli_args
from passive_haptics.cli import fivebar as cli_fivebar
from passive_haptics.cli.args import LIMIT, in_range, int_between, numbers, plot_path, positive, require_finite
from passive_haptics.errors import CliError
from passive_haptics.mechanism import analysis
from passive_haptics.plots import vector_text as _fmt

# ---------------------------------------------------------------- parsing ---


# Link lengths, m: a micrometre to a thousand kilometres.
LINK_RANGE = (1e-6, 1e6)
# CVT pulley ratio |k| (Eq. 10): beyond it the Jacobian is numerically singular.
CVT_RANGE = (1e-3, 1e3)


def _quiet(command):
    """Run a command with numpy's floating-point warnings off: inputs are bounded and the results
    checked with ``require_finite``, so a warning could only be noise before a clean error."""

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
        if args.links is None:
            raise CliError("--links: required for a serial arm (link lengths in m, e.g. --links 1,1)")
        for opt in ("brakes",):
            if getattr(args, opt, None) is not None:
                raise CliError(f"--{opt}: only with --design fivebar (a serial arm has a brake on every joint)")
        self.links = np.array(numbers(args.links, "--links", what="link lengths", limit=None))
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
            k = _cvt_ratio(numbers(args.cvt, "--cvt", 1, "ratio", limit=None)[0], "--cvt")
            self.transmission = mech.cvt_transmission(k)
            self.transmission_option = "--cvt"
        elif getattr(args, "transmission", None) is not None:
            text = args.transmission
            T = cli_args.matrix(text, "--transmission", self.n)
            try:
                self.transmission = mech.validate_transmission(T, self.n)
            except mech.MechanismError as exc:
                raise CliError(f"--transmission {text!r}: {exc.reason}") from None
            self.transmission_option = "--transmission"

    def angles(self, text: str, option: str) -> np.ndarray:
        values = np.array(numbers(text, option, self.n, f"angles (one per joint, --links has {self.n})"))
        return values if self.rad else np.radians(values)

    def rates(self, text: str, option: str) -> np.ndarray:
        values = np.array(numbers(text, option, self.n, f"velocities (one per brake, --links has {self.n})"))
        return values if self.rad else np.radians(values)

    def band(self, value: float, option: str = "--delta") -> float:
        """A stick band ≥ 0 in the angle unit per s, returned in rad/s."""
        value = in_range(value, option, 0.0, LIMIT, f"{self.unit}/s")
        return value if self.rad else math.radians(value)

    def out_angle(self, radians):
        return np.asarray(radians) if self.rad else np.degrees(radians)

    def singular(self, theta, option: str = "--q") -> CliError:
        """The error for a configuration where J Jᵀ is singular, naming what is at fault."""
        shown = ",".join(f"{v:g}" for v in self.out_angle(theta))
        if self.transmission is not None and _is_regular(mech.joint_jacobian(self.links, theta)):
            # The arm itself is regular: J_θ T is singular only numerically, T is ill-conditioned.
            return CliError(f"{self.transmission_option}: with --q {shown} the brake-coordinate Jacobian "
                            f"J_θ T is numerically singular although the arm itself is not: the "
                            f"transmission is too close to singular (ill-conditioned)")
        return CliError(f"{option} {shown}: singular configuration (the arm is stretched or folded, "
                        f"J Jᵀ is not invertible): the FME and the reference forces are undefined there")

    def regular_jacobian(self, theta, option: str = "--q") -> np.ndarray:
        J = mech.jacobian(self.links, theta, self.transmission)
        if not _is_regular(J):
            raise self.singular(theta, option)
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
    p.add_argument("--links", metavar="L1,L2[,...]",
                   help=f"two or more link lengths in m, each between {LINK_RANGE[0]:g} and {LINK_RANGE[1]:g} "
                        f"(required for a serial arm); with --design fivebar D,A,B or D,A0,A1,B0,B1 (base distance, "
                        f"proximal, distal; default {cli_fivebar.DEFAULT_LINKS})")
    p.add_argument("--design", choices=("serial", "fivebar"), default="serial",
                   help="serial arm (default) or the planar five-bar (Section 5's parallel mechanism)")
    p.add_argument("--brakes", metavar="I,J[,...]", help="with --design fivebar: the braked joints, 2-5 of 0 left base, "
                   "1 right base, 2 left elbow, 3 right elbow, 4 endpoint (default 0,1)")
    p.add_argument("--assembly", choices=("up", "down"), default="up",
                   help="with --design fivebar: the endpoint on the left (up) or right of the line from the left "
                        "elbow to the right one (default up)")
    if transmission:
        g = p.add_mutually_exclusive_group()
        g.add_argument("--transmission", metavar='"a,b;c,d"',
                       help="n x n matrix T from brake coordinates β to joint angles, θ = T β (rows separated by ';')")
        g.add_argument("--cvt", metavar="K", help="tendon-coupled 2-link of Eq. 10, θ2 = kθ3 − kθ1, brakes on θ1 and θ3 "
                                                   f"({CVT_RANGE[0]:g} ≤ |k| ≤ {CVT_RANGE[1]:g})")
    p.add_argument("--rad", action="store_true", help="angles in rad (velocities rad/s) instead of degrees")
    cli_args.add_json(p, "machine-readable output on stdout")
    cli_args.add_plot(p)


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


def _reference_table(refs) -> list[dict]:
    return [{"label": r.label, "released_brake": r.released_brake, "torque": r.torque_N_m, "force": r.force_N,
             "direction_deg": math.degrees(r.direction_rad)} for r in refs]


def _approximation_json(s: analysis.ForceApproximation) -> dict:
    return {"approximation": s.force_N, "along": s.along, "angle_error_deg": math.degrees(s.angle_error_rad),
            "magnitude_error": s.magnitude_error_N, "error_norm": s.error_norm_N,
            "torque_error_norm": s.torque_error_norm_N_m}


def fme_json(m: Mechanism, a: analysis.FmeAnalysis) -> dict:
    """Everything ``phd fme`` reports, as a JSON-ready dict (SI units, angles per ``m.unit``)."""
    out = {
        "links": m.links, "q": m.out_angle(a.theta_rad), "angle_unit": m.unit,
        "transmission": m.transmission,
        "brake_coordinates": m.out_angle(a.beta_rad),
        "endpoint": a.endpoint_m,
        "jacobian": a.jacobian_m_rad,
        "fme": {"semi_axes": a.fme.semi_axes, "directions": a.fme.directions,
                "isotropy": a.isotropy, "manipulability": a.manipulability},
        "reference_forces": _reference_table(a.reference_forces),
        "units": {"endpoint": "m", "jacobian": "m/rad (w.r.t. brake coordinates)",
                  "fme.semi_axes": "N per N·m of brake torque", "reference_forces.force": "N (‖τ‖ = 1 N·m)",
                  "reference_forces.torque": "N·m", "desired.force": "N", "desired.dot_v": "W (F·v)",
                  "passive_cone.endpoint_velocity": "m/s"},
    }
    c = a.passive_fme
    if c is not None:
        out["passive_cone"] = {
            "pattern": c.pattern, "edges": c.edges_N, "labels": list(c.labels), "full": c.full,
            "endpoint_velocity": c.endpoint_velocity_m_s, "opening_deg": math.degrees(c.opening_rad)}
    d = a.desired
    if d is not None:
        out["desired"] = {
            "force": d.force_N, "displayable": d.displayable, "dot_v": d.dot_v_W,
            "nearest_reference": d.nearest_reference,
            "angle_to_nearest_deg": math.degrees(d.angle_to_nearest_rad) if d.nearest_reference is not None else None,
            "approximation": d.approximation.force_N, "strategy": d.strategy,
            "strategies": {name: _approximation_json(s) for name, s in d.strategies.items()},
            "desired_torque": d.desired_torque_N_m}
    return out


def _cvt_sweep(m: Mechanism, theta, ks: list[float]) -> tuple[analysis.CvtSweepRow, ...]:
    """Reference forces of the Eq. 10 arm for each ratio k (Fig. 11), each ratio checked in turn."""
    rows = []
    for k in ks:
        _cvt_ratio(k, "--cvt-sweep")
        try:
            rows.append(analysis.cvt_reference_forces(m.links, theta, k))
        except mech.SingularConfigurationError:
            raise CliError(f"--cvt-sweep {k:g}: singular configuration for this ratio") from None
    return tuple(rows)


def _write_plot(path: str, draw) -> None:
    """``draw(path)``; a failure to write the file is an error of --plot."""
    try:
        draw(path)
    except OSError as exc:
        raise CliError(f"--plot {path}: cannot write ({exc.strerror or exc})") from None
    except ValueError as exc:  # matplotlib's own refusals; never a traceback
        raise CliError(f"--plot {path}: cannot write ({exc})") from None


def cmd_fme(args) -> int:
    if args.design == "fivebar":
        return cli_fivebar.cmd_fme(args, _print_json)
    plot = plot_path(args.plot)
    m = Mechanism(args)
    theta = m.angles(args.q, "--q")
    qdot = m.rates(args.qdot, "--qdot") if args.qdot is not None else None
    desired = numbers(args.desired, "--desired", 2, "force components") if args.desired is not None else None
    delta = m.band(args.delta)
    ks = None
    if args.cvt_sweep is not None:
        if m.n != 2:
            raise CliError(f"--cvt-sweep: the tendon-coupled arm (Eq. 10) has two links, --links gives {m.n}")
        ks = numbers(args.cvt_sweep, "--cvt-sweep", limit=None)
    try:
        a = analysis.analyse_fme(m.links, theta, m.transmission, qdot, desired, delta, args.strategy)
    except mech.SingularConfigurationError:
        raise m.singular(theta) from None
    out = fme_json(m, a)
    require_finite("--links/--q", out["jacobian"], out["endpoint"], out["fme"]["semi_axes"],
                   [r["force"] for r in out["reference_forces"]])
    if desired is not None:
        require_finite("--desired", out["desired"]["approximation"], out["desired"]["desired_torque"])
    sweep = None
    if ks is not None:
        sweep = _cvt_sweep(m, theta, ks)
        out["cvt_sweep"] = [{"k": row.ratio, "reference_forces": _reference_table(row.reference_forces)}
                            for row in sweep]
    if plot is not None:
        _write_plot(plot, lambda p: plots.fme_figure(a, p, out["q"], m.unit, sweep))
    if args.json:
        _print_json(out)
    else:
        _print_fme(out)
    return 0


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


def _verdict_text(verdict, n: int, normal) -> tuple[bool, str]:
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
        straight = [i for i in out if verdict.bend is not None and abs(float(verdict.bend[i])) <= TANGENT_TOL
                    and abs(float(np.dot(verdict.signed_tangents[i], normal))) <= TANGENT_TOL]
        if straight == out:  # the tie Fig. 9 leaves open: the line neither enters nor leaves the wall
            return True, (f"possible (Fig. 9 extended: {names(out)} runs straight along the wall, to second order, so "
                          f"the endpoint slides on it at constant penetration and the braking never grows)")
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


def _sdof_where(verdict, normal, i: int) -> str:
    """How the signed SDOF line i meets the wall: first order (t · n_s), then its bend where it runs along it."""
    along = float(np.dot(verdict.signed_tangents[i], normal))
    if abs(along) > TANGENT_TOL or verdict.bend is None:
        return f"points {'out of' if along > TANGENT_TOL else 'into'} the wall"
    bend = float(verdict.bend[i])
    if abs(bend) <= TANGENT_TOL:
        return "runs straight along the wall (no bend: it slides on the surface at constant penetration)"
    return f"runs along the wall and bends {'out of' if bend > 0 else 'into'} it"


def cmd_guide(args) -> int:
    if args.design == "fivebar":
        return cli_fivebar.cmd_guide(args, _print_json, _verdict_text)
    plot = plot_path(args.plot)
    m = Mechanism(args)
    theta = m.angles(args.q, "--q") if args.q is not None else np.radians([45.0, 90.0] if m.n == 2 else [45.0] + [90.0 / (m.n - 1)] * (m.n - 1))
    stiffness = positive(args.stiffness, "--stiffness", STIFFNESS_MAX, "N/m")
    damping = in_range(args.damping, "--damping", *DAMPING_RANGE, "N·m·s/rad")
    dt = positive(args.dt, "--dt", DT_MAX, "s")
    if args.steps is not None:
        int_between(args.steps, "--steps", 1, STEPS_MAX)
    steps = GUIDE_MAX_STEPS if args.steps is None else args.steps
    delta = 1e-3 if args.delta is None else m.band(args.delta)
    m.regular_jacobian(theta)
    labels = mech.reference_labels(m.n)
    if args.wall_normal is None:
        args.wall_normal = labels[0]  # A for two brakes: Fig. 7(a)
    if args.wall_normal.strip() in labels:  # a label: the direction of that reference force
        normal = args.wall_normal.strip()
    else:
        if args.wall_normal[:1].isalpha():
            raise CliError(f"--wall-normal {args.wall_normal!r}: expected NX,NY or one of the labels {', '.join(labels)}")
        normal = np.array(numbers(args.wall_normal, "--wall-normal", 2, "components", limit=None))
        if not float(np.abs(normal).max()) > 0:
            raise CliError(f"--wall-normal {args.wall_normal!r}: must be a non-zero vector")
    point = (np.array(numbers(args.wall_point, "--wall-point", 2, "coordinates"))
             if args.wall_point is not None else None)
    human = {}
    if args.human_force is not None:
        human["human_force_N"] = np.array(numbers(args.human_force, "--human-force", 2, "force components"))
    else:
        tau = (numbers(args.human_torque, "--human-torque", m.n, f"torques (one per brake, --links has {m.n})")
               if args.human_torque is not None else [1.0] * m.n)
        human["human_torque_N_m"] = np.array(tau)
    g = analysis.analyse_guidance(m.links, theta, m.transmission, wall_normal=normal, wall_point_m=point,
                                  stiffness_N_m=stiffness, damping_N_m_s_rad=damping, dt_s=dt, steps=steps,
                                  stick_band_rad_s=delta, until_rest=args.steps is None, **human)
    run, verdict = g.run, g.verdict
    # Bounded inputs keep every value finite; should one not be, say so rather than print NaN.
    push = "--human-force" if args.human_force is not None else "--human-torque"
    require_finite(f"{push}, --stiffness, --damping, --dt, --wall-point", run.endpoint, run.penetration,
                   run.velocity, run.brake_torque, run.beta)
    possible, verdict_text = _verdict_text(verdict, m.n, g.wall_normal)
    rows = run.penetration.size
    out = {
        "links": m.links, "q": m.out_angle(theta), "angle_unit": m.unit, "transmission": m.transmission,
        "wall": {"point": g.wall_point_m, "normal": g.wall_normal, "normal_from_reference": g.wall_normal_label,
                 "stiffness": stiffness},
        "human": {"force": g.human_force_N, "torque": g.human_torque_N_m,
                  "initial_torque": g.initial_human_torque_N_m, "presses_into_wall": g.presses_into_wall},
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
        _write_plot(plot, lambda p: plots.guide_figure(g, p, out["guidance_verdict"]))
    if args.json:
        _print_json(out)
    else:
        point, normal, normal_from, tau_h0 = g.wall_point_m, g.wall_normal, g.wall_normal_label, g.initial_human_torque_N_m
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
                where = _sdof_where(verdict, normal, i)
            sign = f"{int(verdict.signs[i]):+d}" if verdict.signs[i] else "0"
            print(f"SDOF{i + 1:<9d} t = {_fmt(verdict.tangents[i])}, sign {sign}: {where}")
        print(f"guidance      {verdict_text}")
    return 0


# -------------------------------------------------------------- workspace ---


WORKSPACE_COUNT_MAX = 10000


def _progress_bar(desc: str):
    from tqdm import tqdm

    return lambda chunks: tqdm(chunks, desc=desc, unit="chunk", file=sys.stderr)


def cmd_workspace(args) -> int:
    if args.design == "fivebar":
        return cli_fivebar.cmd_workspace(args, _print_json)
    plot = plot_path(args.plot)
    m = Mechanism(args)  # rejects fewer than two links
    int_between(args.grid, "--grid", 2, 400)
    for opt, val, lo in (("--postures", args.postures, 1), ("--velocity-directions", args.velocity_directions, 4),
                         ("--force-directions", args.force_directions, 8)):
        int_between(val, opt, lo, WORKSPACE_COUNT_MAX)
    progress = _progress_bar(f"phd workspace {args.index}") if not args.json and sys.stderr.isatty() else None
    w = analysis.workspace_map(m.links, args.index, args.grid, m.transmission, +1 if args.elbow == "up" else -1,
                               args.postures, args.velocity_directions, args.force_directions, progress)
    shown = m.out_angle(w.values) if args.index == "worst_angle" else w.values
    unit = {"displayable_fraction": "fraction of force directions (0-1)", "worst_angle": m.unit,
            "isotropy": "σ_min/σ_max (0-1)", "manipulability": "m²/rad²"}[args.index]
    finite = shown[np.isfinite(shown)]
    summary = {"reachable_fraction": float(np.isfinite(shown).mean()),
               "mean": float(finite.mean()) if finite.size else None,
               "min": float(finite.min()) if finite.size else None,
               "max": float(finite.max()) if finite.size else None}
    design = "cvt k=%g" % (m.transmission[1, 1]) if args.cvt else ("transmission" if m.transmission is not None else f"{m.n}-link")
    out = {"index": args.index, "unit": unit, "links": m.links, "transmission": m.transmission, "design": design,
           "grid": args.grid, "x": w.x_m, "y": w.y_m, "values": shown, "summary": summary,
           "note": "values[iy][ix] at (x[ix], y[iy]) in m; null where unreachable or singular"}
    if plot is not None:
        _write_plot(plot, lambda p: plots.workspace_figure(m.links, w, shown, unit, design, p))
    if args.json:
        _print_json(out)
    else:
        print(f"{args.index} over a {args.grid}x{args.grid} grid ({design}, links {_fmt(m.links)} m), unit {unit}")
        print(f"reachable {summary['reachable_fraction']:.1%}; mean {summary['mean']:.4g}, min {summary['min']:.4g}, max {summary['max']:.4g}"
              if finite.size else "no reachable non-singular point on the grid")
    return 0
