"""``phd fme|guide|workspace --design fivebar --brakes 0,1,2,3``: the five-bar's analysis on the command line.

The same commands as ``cli/analysis.py`` over the five-bar's mechanism description
(``mechanism.fivebar``): ``--links D,A,B`` (base distance, proximal and distal lengths, m; or
``D,A0,A1,B0,B1``), ``--q`` the two base angles, ``--assembly up|down``, ``--brakes`` the braked
joints (0 left base, 1 right base, 2 left elbow, 3 right elbow, 4 endpoint joint). Every bad value
is a ``CliError`` naming the option (exit 2).
"""

from __future__ import annotations

import math

import numpy as np

from passive_haptics import mechanism as mech
from passive_haptics.cli.args import in_range, int_between, numbers, positive, require_finite
from passive_haptics.errors import CliError
from passive_haptics.mechanism import analysis
from passive_haptics.mechanism import fivebar as fb_mod
from passive_haptics.plots import vector_text as _fmt

DEFAULT_LINKS = "0.1,0.15,0.2"
DEFAULT_Q_DEG = (120.0, 60.0)


class FiveBarArgs:
    """The five-bar named on the command line: geometry, brakes, angle unit."""

    def __init__(self, args):
        if getattr(args, "plot", None) is not None:
            raise CliError("--plot: not drawn for --design fivebar yet (use --json)")
        for opt in ("transmission", "cvt", "cvt_sweep"):
            if getattr(args, opt, None) is not None:
                raise CliError(f"--{opt.replace('_', '-')}: a serial-arm option, not for --design fivebar")
        text = args.links if args.links is not None else DEFAULT_LINKS
        values = numbers(text, "--links", what="lengths", limit=None)
        if len(values) not in (3, 5):
            raise CliError(f"--links {text!r}: --design fivebar takes D,A,B or D,A0,A1,B0,B1 (base distance, "
                           f"proximal and distal lengths in m), got {len(values)} values")
        if any(not 1e-6 <= v <= 1e6 for v in values[1:]) or not 0 <= values[0] <= 1e6:
            raise CliError(f"--links {text!r}: link lengths must be between 1e-06 and 1e+06 m, the base distance ≥ 0")
        d, prox, dist = (values[0], values[1], values[2]) if len(values) == 3 else (values[0], values[1:3], values[3:5])
        assembly = 1 if getattr(args, "assembly", "up") == "up" else -1
        self.fb = fb_mod.make_fivebar(d, prox, dist, assembly)
        try:
            self.brakes = fb_mod.parse_brakes(numbers(args.brakes or "0,1", "--brakes", limit=None))
        except mech.MechanismError as exc:
            raise CliError(f"--brakes {args.brakes!r}: {exc.reason}") from None
        if any(not float(b).is_integer() for b in numbers(args.brakes or "0,1", "--brakes", limit=None)):
            raise CliError(f"--brakes {args.brakes!r}: expected whole joint numbers 0-4")
        self.rad = bool(getattr(args, "rad", False))
        self.unit = "rad" if self.rad else "deg"

    def two(self, text, option, what):
        values = np.array(numbers(text, option, 2, what))
        return values if self.rad else np.radians(values)

    def out_angle(self, radians):
        return np.asarray(radians) if self.rad else np.degrees(radians)

    def header(self) -> dict:
        fb = self.fb
        return {"design": "fivebar", "base": fb.base_m, "proximal": fb.proximal_m, "distal": fb.distal_m,
                "assembly": "up" if fb.assembly > 0 else "down", "brakes": list(self.brakes),
                "braked_joints": [fb_mod.JOINTS[i] for i in self.brakes], "angle_unit": self.unit}

    def singular(self, exc, q) -> CliError:
        return CliError(f"--q {','.join(f'{v:g}' for v in self.out_angle(q))}: {exc.reason}")


def _refs(a) -> list[dict]:
    # one brake applied (the one with a torque), the others released: F = ±g of that joint
    return [{"label": r.label, "applied_brake": int(np.argmax(np.abs(r.torque_N_m))), "torque": r.torque_N_m,
             "force": r.force_N, "direction_deg": math.degrees(r.direction_rad)} for r in a.reference_forces]


def cmd_fme(args, print_json) -> int:
    f = FiveBarArgs(args)
    q = f.two(args.q, "--q", "base angles (left, right)") if args.q is not None else np.radians(DEFAULT_Q_DEG)
    qdot = f.two(args.qdot, "--qdot", "base-joint rates (left, right)") if args.qdot is not None else None
    desired = numbers(args.desired, "--desired", 2, "force components") if args.desired is not None else None
    delta = in_range(args.delta, "--delta", 0.0, 1e12, f"{f.unit}/s")
    delta = delta if f.rad else math.radians(delta)
    try:
        a = analysis.analyse_fme_fivebar(f.fb, q, f.brakes, qdot, desired, delta, args.strategy)
    except mech.SingularConfigurationError as exc:
        raise f.singular(exc, q) from None
    rates = fb_mod.rate_gradients(f.fb, a.theta_rad).gradients
    sing = fb_mod.singularities(a.theta_rad)
    out = {**f.header(), "q": f.out_angle(q), "joint_angles": f.out_angle(a.theta_rad), "endpoint": a.endpoint_m,
           "rate_gradients": rates, "leg_sines": sing.leg_sine, "distal_sine": float(sing.distal_sine),
           "brake_jacobian": a.jacobian_m_rad,
           "fme": {"semi_axes": a.fme.semi_axes, "directions": a.fme.directions, "isotropy": a.isotropy,
                   "manipulability": a.manipulability},
           "reference_forces": _refs(a),
           "units": {"endpoint": "m", "rate_gradients": "rad/m (θ̇_i = g_i · v)", "brake_jacobian": "rad/m",
                     "fme.semi_axes": "N per N·m of brake torque", "reference_forces.force": "N (τ = ±1 N·m on one brake)"}}
    c = a.passive_fme
    if c is not None:
        out["passive_cone"] = {"pattern": c.pattern, "edges": c.edges_N, "labels": list(c.labels), "full": c.full,
                               "endpoint_velocity": c.endpoint_velocity_m_s, "opening_deg": math.degrees(c.opening_rad)}
    d = a.desired
    if d is not None:
        out["desired"] = {"force": d.force_N, "displayable": d.displayable, "dot_v": d.dot_v_W,
                          "nearest_reference": d.nearest_reference, "approximation": d.approximation.force_N,
                          "strategy": d.strategy, "desired_torque": d.desired_torque_N_m,
                          "strategies": {n: {"approximation": s.force_N, "along": s.along,
                                             "angle_error_deg": math.degrees(s.angle_error_rad)}
                                         for n, s in d.strategies.items()}}
    require_finite("--links/--q", out["endpoint"], out["fme"]["semi_axes"], [r["force"] for r in out["reference_forces"]])
    if args.json:
        print_json(out)
        return 0
    print(f"five-bar      d = {f.fb.base_m:g} m, proximal {_fmt(f.fb.proximal_m)} m, distal {_fmt(f.fb.distal_m)} m, "
          f"brakes on {', '.join(out['braked_joints'])}")
    print(f"endpoint      {_fmt(a.endpoint_m)} m; joint angles {_fmt(out['joint_angles'], 2)} {f.unit}")
    print(f"singularity   leg sines {_fmt(sing.leg_sine, 3)} (type 1 at 0), distal sine {float(sing.distal_sine):.3f} (type 2 at 0)")
    print(f"FME           semi-axes {_fmt(a.fme.semi_axes)} N, isotropy {a.isotropy:.3f}")
    print("reference forces (one brake applied, τ = ±1 N·m: F = ±g_i):")
    for r in out["reference_forces"]:
        joint = fb_mod.JOINTS[f.brakes[r["applied_brake"]]]
        print(f"  {r['label']:4s} F = {_fmt(r['force'])} N  ({r['direction_deg']:.1f}°, {joint})")
    if c is not None:
        shape = "whole FME (no brake moving)" if c.full else f"bounded by {', '.join(c.labels) or 'nothing'}"
        print(f"passive FME   pattern {list(map(int, c.pattern))}: {shape}, opening {math.degrees(c.opening_rad):.1f}°")
    if d is not None:
        print(f"desired       F = {_fmt(d.force_N)} N: {'displayable' if d.displayable else 'NOT displayable'} (F·v = {d.dot_v_W:.4g} W)")
        for n, s in d.strategies.items():
            print(f"  {n:18s} {_fmt(s.force_N)} N, angle error {math.degrees(s.angle_error_rad):.1f}°")
    return 0


def cmd_guide(args, print_json, verdict_text) -> int:
    f = FiveBarArgs(args)
    q = f.two(args.q, "--q", "base angles (left, right)") if args.q is not None else np.radians(DEFAULT_Q_DEG)
    pose = fb_mod.forward_kinematics(f.fb, q)
    if not pose.reachable:
        raise CliError(f"--q {args.q}: out of reach (the distal links cannot meet)")
    try:
        desc = fb_mod.require_regular(f.fb, pose.theta, f.brakes)
    except mech.SingularConfigurationError as exc:
        raise f.singular(exc, q) from None
    refs = mech.reference_forces(desc)
    wall = (args.wall_normal or refs.labels[0]).strip()
    if wall in refs.labels:
        normal, label = refs.forces[refs.labels.index(wall)], wall
    else:
        if wall[:1].isalpha():
            raise CliError(f"--wall-normal {wall!r}: expected NX,NY or one of the labels {', '.join(refs.labels)}")
        normal, label = np.array(numbers(wall, "--wall-normal", 2, "components", limit=None)), None
        if not float(np.abs(normal).max()) > 0:
            raise CliError(f"--wall-normal {wall!r}: must be a non-zero vector")
    normal = normal / np.hypot(*normal)
    if args.human_torque is not None:
        raise CliError("--human-torque: the five-bar takes --human-force (its joint torques are not unique)")
    # default push: 1 N into the wall and along it, 45° (the serial default pushes every joint)
    FH = (np.array(numbers(args.human_force, "--human-force", 2, "force components")) if args.human_force is not None
          else (-normal + np.array([-normal[1], normal[0]])) / math.sqrt(2))
    point = np.array(numbers(args.wall_point, "--wall-point", 2, "coordinates")) if args.wall_point else pose.endpoint
    stiffness = positive(args.stiffness, "--stiffness", 1e9, "N/m")
    damping = in_range(args.damping, "--damping", 1e-6, 1e6, "N·m·s/rad")
    dt = positive(args.dt, "--dt", 1.0, "s")
    steps = 5000 if args.steps is None else int_between(args.steps, "--steps", 1, 1_000_000)
    delta = 1e-3 if args.delta is None else (args.delta if f.rad else math.radians(args.delta))
    run = fb_mod.simulate_guidance(f.fb, q, f.brakes, point, normal, FH, stiffness=stiffness, damping=damping, dt=dt,
                                   steps=steps, delta=delta, until_rest=args.steps is None)
    verdict = mech.guidance_verdict(desc, normal, FH, fb_mod.sdof_curvature(f.fb, pose.theta, f.brakes))
    possible, text = verdict_text(verdict, len(f.brakes), normal)
    out = {**f.header(), "q": f.out_angle(q), "wall": {"point": point, "normal": normal, "normal_from_reference": label,
                                                        "stiffness": stiffness},
           "human": {"force": FH, "presses_into_wall": bool(FH @ normal < 0)}, "steps": int(run.penetration.size),
           "locked": run.locked, "locked_step": run.locked_step if run.locked else None, "at_rest": run.at_rest,
           "max_penetration": float(run.penetration.max()) if run.penetration.size else 0.0,
           "modes": [[mech.MODE_NAMES[int(c)] for c in row] for row in run.modes],
           "sdof": {"locked_brake": list(f.brakes), "tangents": verdict.tangents, "signs": verdict.signs,
                    "signed_tangents": verdict.signed_tangents, "outward": verdict.outward},
           "guidance_possible": possible, "guidance_verdict": text.split(" (")[0],
           "units": {"max_penetration": "m", "wall.stiffness": "N/m", "human.force": "N"}}
    if args.json:
        print_json(out)
        return 0
    print(f"wall          point {_fmt(point)} m, normal {_fmt(normal)}" + (f" (reference force {label})" if label else ""))
    print(f"human         F_H = {_fmt(FH)} N" + (" (pressing into the wall)" if out["human"]["presses_into_wall"] else ""))
    state = f"LOCKED at step {run.locked_step} (t = {run.locked_step * dt:.3f} s)" if run.locked else "did not lock"
    # the step limit is no verdict: a signed SDOF line that bends into the wall locks only after a long slide
    # (brakes 0,1 on walls C and D: 16.5 s and 20.4 s of quasi-static time, --dt 0.005 shows it)
    stop = "" if args.steps is not None or run.locked or run.at_rest else f" (the {steps}-step limit: still moving)"
    print(f"run           {out['steps']} steps of {dt:g} s{stop}: {state}; max penetration {out['max_penetration'] * 1000:.3f} mm")
    for i, j in enumerate(f.brakes):
        print(f"SDOF{i + 1:<9d} ({fb_mod.JOINTS[j]} locked) t = {_fmt(verdict.tangents[i])}, sign {int(verdict.signs[i]):+d}, "
              f"{'out of' if verdict.outward[i] else 'into'} the wall")
    print(f"guidance      {text}")
    return 0


def cmd_workspace(args, print_json) -> int:
    f = FiveBarArgs(args)
    int_between(args.grid, "--grid", 2, 400)
    int_between(args.velocity_directions, "--velocity-directions", 4, 10000)
    int_between(args.force_directions, "--force-directions", 8, 10000)
    w = analysis.workspace_map_fivebar(f.fb, f.brakes, args.index, args.grid, args.velocity_directions,
                                       args.force_directions)
    shown = f.out_angle(w.values) if args.index == "worst_angle" else w.values
    finite = shown[np.isfinite(shown)]
    summary = {"reachable_fraction": float(np.isfinite(shown).mean()),
               "mean": float(finite.mean()) if finite.size else None,
               "min": float(finite.min()) if finite.size else None, "max": float(finite.max()) if finite.size else None}
    out = {**f.header(), "index": args.index, "grid": args.grid, "x": w.x_m, "y": w.y_m, "values": shown,
           "summary": summary, "note": "values[iy][ix] at (x[ix], y[iy]) in m; null where unreachable or singular"}
    if args.json:
        print_json(out)
        return 0
    print(f"{args.index} over a {args.grid}x{args.grid} grid (five-bar, brakes {list(f.brakes)})")
    print(f"reachable {summary['reachable_fraction']:.1%}; mean {summary['mean']:.4g}, min {summary['min']:.4g}, "
          f"max {summary['max']:.4g}" if finite.size else "no reachable non-singular point on the grid")
    return 0
