"""Per-call time of the plain-float fast paths of the 1 kHz loops, optionally beside another checkout's.

Timed (one configuration each, hot, the best of ``--rounds`` rounds of ``timeit`` on the process's CPU
time, ``time.process_time``, so that time spent descheduled on a loaded machine does not count):
- ``endpoint_and_jacobian`` of the 2-link, of the 3-link and of the CVT arm (a transmission);
- ``lock_verdict`` of the 2-link (the planner's locking guard, Fig. 9);
- ``SimDevice.step`` of the 2-link with the scripted hand (one 1 ms step: the device node's physics);
- ``FiveBarSimDevice.step`` of ``design=fivebar brakes=0,1,2,3`` (two 0.5 ms substeps of the closed chain
  with four brakes), with the same hand and the brakes on, sliding;
- the planner's five-bar tick in contact (``nodes/planner.py`` ``render_closed_chain``'s library calls:
  ``SensedFiveBar.sense``, ``fivebar.plan_brake_torques``, ``passive_constraint``) and its Fig. 9 verdict
  (``fivebar.lock_verdict``; a checkout without it: ``sdof_curvature`` and ``guidance_verdict``, as its planner).

Usage: python benchmarks/bench_kernels.py [--baseline DIR] [--rounds 5] [--json]
``--baseline DIR``: a checkout of another commit (``git worktree add DIR REV`` or ``git archive REV``);
its code is timed in a child process with ``PYTHONPATH=DIR``, alternating round by round with this
checkout's, so both see the same machine load; the ratio is this checkout's time over the baseline's.
Not a test: it prints figures, it asserts nothing.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time
import timeit

HERE = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def cases():
    """name -> (callable, calls per timing)."""
    from passive_haptics.device import DeviceParams, ScriptedOperator, SimDevice
    from passive_haptics.device.designs import design
    from passive_haptics.device.fivebar import FiveBarSimDevice
    from passive_haptics.mechanism import endpoint_and_jacobian
    from passive_haptics.mechanism.guard import lock_verdict

    q2, q3, cvt_rows = [0.7, 1.4], [0.5, 0.9, 0.6], [[1.0, 0.0], [-2.0, 2.0]]
    _, J = endpoint_and_jacobian([0.3, 0.3], q2)
    waypoints = [{"t_s": 0.0, "x_m": 0.0, "y_m": 0.4243}, {"t_s": 1e6, "x_m": 0.05, "y_m": 0.43}]
    dev = SimDevice(DeviceParams(q0_rad=(math.pi / 4, math.pi / 2), seed=3), ScriptedOperator(waypoints, 200.0, 4.0, 8.0))
    dev.command([0.3, 0.2])
    fb = design("fivebar")
    five = FiveBarSimDevice(DeviceParams(link_lengths_m=fb.link_lengths_m, link_masses_kg=fb.link_masses_kg,
                                         q0_rad=fb.q0_rad, seed=3, **fb.device_fields()),
                            ScriptedOperator(waypoints, 200.0, 4.0, 8.0))
    five.command([0.3, 0.2, 0.1, 0.1])
    tick, verdict = fivebar_planner(fb)
    return {
        "endpoint_and_jacobian 2-link": (lambda: endpoint_and_jacobian([0.3, 0.3], q2), 50_000),
        "endpoint_and_jacobian 3-link": (lambda: endpoint_and_jacobian([0.2, 0.2, 0.2], q3), 20_000),
        "endpoint_and_jacobian cvt": (lambda: endpoint_and_jacobian([0.3, 0.3], q2, cvt_rows), 20_000),
        "lock_verdict 2-link": (lambda: lock_verdict([0.3, 0.3], q2, None, J, [0.0, -1.0], [0.4, -0.2]), 10_000),
        "SimDevice.step 2-link": (lambda: dev.step(0.001), 5_000),
        "FiveBarSimDevice.step 0123": (lambda: five.step(0.001), 500),
        "five-bar planner tick 0123": (tick, 500),
        "five-bar verdict 0123": (verdict, 500),
    }


def fivebar_planner(d):
    """(tick, verdict) of the planner's five-bar path at the design's start, the joints moving, 8 N into a wall."""
    import numpy as np

    from passive_haptics.mechanism import fivebar
    from passive_haptics.mechanism.guidance import guidance_verdict
    from passive_haptics.mechanism.passive import passive_constraint

    fb = d.geometry()
    sensed = fivebar.SensedFiveBar(fb, d.braked_joints)
    q = fivebar.forward_kinematics(fb, np.array(d.q0_rad)).theta[list(d.braked_joints)].tolist()
    qd, tau_h = [0.01, -0.02, 0.0, 0.03], [0.1, -0.1, 0.05, 0.0]

    def tick():
        s = sensed.sense(q, qd)
        plan = fivebar.plan_brake_torques(s.desc, qd, [0.0, -8.0], 0.05, "nearest_reference")
        return passive_constraint(qd, plan.torque, tau_h, 0.05)

    s = sensed.sense(q, qd)
    if hasattr(fivebar, "lock_verdict"):
        def verdict():
            return fivebar.lock_verdict(fb, sensed.brakes, s, [0.0, 1.0], tau_h)
    else:
        def verdict():
            bend = fivebar.sdof_curvature(fb, s.theta, sensed.brakes)
            return guidance_verdict(s.desc, [0.0, 1.0], s.desc.brakes.T @ np.array(tau_h), bend)
    return tick, verdict


def time_round() -> dict[str, float]:
    """One round: µs per call of each case."""
    return {name: timeit.timeit(fn, number=number, timer=time.process_time) / number * 1e6
            for name, (fn, number) in cases().items()}


def child(checkout: str) -> dict[str, float]:
    env = dict(os.environ, PYTHONPATH=checkout)
    out = subprocess.run([sys.executable, os.path.abspath(__file__), "--one-round"], env=env, cwd=checkout,
                         capture_output=True, text=True, check=True)
    return json.loads(out.stdout)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", help="a checkout of another commit, timed alternately with this one")
    ap.add_argument("--rounds", type=int, default=5, help="rounds per checkout, the best kept (default 5)")
    ap.add_argument("--json", action="store_true", help="print the figures as JSON")
    ap.add_argument("--one-round", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.one_round:
        print(json.dumps(time_round()))
        return 0
    best: dict[str, dict[str, float]] = {"this": {}, "baseline": {}}
    for _ in range(args.rounds):
        runs = [("this", child(HERE))] + ([("baseline", child(os.path.abspath(args.baseline)))] if args.baseline else [])
        for which, figures in runs:
            for name, us in figures.items():
                best[which][name] = min(us, best[which].get(name, math.inf))
    if args.json:
        print(json.dumps(best, indent=2))
        return 0
    print(f"bench_kernels  (µs per call, best of {args.rounds} rounds{', alternating with the baseline' if args.baseline else ''})")
    for name, us in best["this"].items():
        line = f"  {name:32s} {us:8.2f}"
        if args.baseline:
            base = best["baseline"][name]
            line += f"   baseline {base:8.2f}   ratio {us / base:5.2f}"
        print(line)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
