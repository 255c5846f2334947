"""Throughput of the mechanism library, beside plain-Python baselines measured in the same run.

1. Workspace analysis: Jacobian + FME (Eq. 6) + the four reference forces for a
   grid of 2-link configurations, vectorised numpy vs a per-configuration loop
   of plain float math (the way one would write it without arrays).
2. Planner tick: ``plan_brake_torques`` for one 2-link state (passive cone,
   displayability, approximation, passive constraint), its plain-float fast
   path vs the general numpy path on the same single state.

Usage: python benchmarks/bench_mechanism.py [--grid 1000] [--json]
Not a test: it prints figures, it asserts nothing. Pinned to one thread.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
import timeit  # noqa: E402

import numpy as np  # noqa: E402

from passive_haptics import mechanism as mech  # noqa: E402

LINKS = (1.0, 1.0)


def grid_configurations(n_side: int) -> np.ndarray:
    t1 = np.linspace(-math.pi, math.pi, n_side)
    t2 = np.linspace(0.05, math.pi - 0.05, n_side)  # elbow up, away from the singularities
    return np.stack(np.meshgrid(t1, t2), axis=-1).reshape(-1, 2)


def analyse_vectorised(theta: np.ndarray, chunk: int = 1 << 16) -> float:
    """Jacobian + FME + reference forces over all configurations; returns a checksum."""
    total = 0.0
    for start in range(0, theta.shape[0], chunk):
        J = mech.jacobian(LINKS, theta[start:start + chunk])
        e = mech.fme(J)
        refs = mech.reference_forces(J)
        total += float(e.semi_axes[:, 0].sum()) + float(refs.forces[:, 0, 1].sum())
    return total


def analyse_loop(theta) -> float:
    """The same per configuration with plain floats (the baseline)."""
    l1, l2 = LINKS
    total = 0.0
    for t1, t2 in theta:
        s1, c1 = math.sin(t1), math.cos(t1)
        s12, c12 = math.sin(t1 + t2), math.cos(t1 + t2)
        j00, j01 = -l1 * s1 - l2 * s12, -l2 * s12
        j10, j11 = l1 * c1 + l2 * c12, l2 * c12
        a = j00 * j00 + j01 * j01
        b = j00 * j10 + j01 * j11
        c = j10 * j10 + j11 * j11
        mean, radius = 0.5 * (a + c), math.hypot(0.5 * (a - c), b)
        major = 1.0 / math.sqrt(max(mean - radius, 1e-300))
        _minor = 1.0 / math.sqrt(mean + radius)
        _psi = 0.5 * math.atan2(2 * b, a - c)
        det = j00 * j11 - j01 * j10
        refs = ((j10 / det, -j00 / det), (j11 / det, -j01 / det), (-j10 / det, j00 / det), (-j11 / det, j01 / det))
        total += major + refs[0][1]
    return total


def best_time(fn, repeat: int = 3) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def per_call_us(fn, number: int, repeat: int = 5) -> float:
    return min(timeit.repeat(fn, number=number, repeat=repeat)) / number * 1e6


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grid", type=int, default=1000, help="grid side: grid² configurations (default 1000)")
    ap.add_argument("--loop-configs", type=int, default=50_000, help="configurations timed in the loop baseline")
    ap.add_argument("--json", action="store_true", help="print the figures as JSON")
    args = ap.parse_args()

    theta = grid_configurations(args.grid)
    analyse_vectorised(theta[:1000])  # warm up
    t_vec = best_time(lambda: analyse_vectorised(theta))
    sub = theta[: args.loop_configs].tolist()
    t_loop = best_time(lambda: analyse_loop(sub))
    assert math.isclose(analyse_vectorised(theta[:2000]), analyse_loop(theta[:2000].tolist()), rel_tol=1e-9)
    vec_rate = theta.shape[0] / t_vec
    loop_rate = len(sub) / t_loop

    q = np.radians([45.0, 90.0])
    J = mech.jacobian(LINKS, q)
    state = dict(qdot=(-0.5, 0.5), tau_h=(0.2, 0.3), f_desired=(-1.0, 0.0), delta=0.01)
    fast_us = per_call_us(lambda: mech.plan_brake_torques(J, **state), 20_000)
    full_us = per_call_us(lambda: mech.plan_brake_torques(mech.jacobian(LINKS, q), **state), 5_000)
    numpy_us = per_call_us(lambda: mech.plan_brake_torques_batch(J, **state), 2_000)
    n_batch = 10_000
    Jb = np.broadcast_to(J, (n_batch, 2, 2))
    batch = {k: np.broadcast_to(np.asarray(v, float), (n_batch,) + np.shape(v)) for k, v in state.items() if k != "delta"}
    batch_us = per_call_us(lambda: mech.plan_brake_torques_batch(Jb, delta=0.01, **batch), 3, 3) / n_batch

    figures = {
        "machine": f"{platform.processor() or platform.machine()}, Python {platform.python_version()}, numpy {np.__version__}, 1 thread",
        "workspace_configs": int(theta.shape[0]),
        "configs_per_s_vectorised": vec_rate,
        "configs_per_s_loop_baseline": loop_rate,
        "speedup": vec_rate / loop_rate,
        "planner_tick_us_fast_path": fast_us,
        "planner_tick_us_with_jacobian": full_us,
        "planner_tick_us_numpy_baseline": numpy_us,
        "planner_tick_us_batched_per_state": batch_us,
    }
    if args.json:
        print(json.dumps(figures, indent=2))
        return 0
    print(f"bench_mechanism  ({figures['machine']})")
    print()
    print(f"Jacobian + FME + reference forces, 2-link, {theta.shape[0]:,} configurations")
    print(f"  {'vectorised numpy':34s} {vec_rate:14,.0f} configs/s   (target >= 1,000,000)")
    print(f"  {'plain-Python loop (baseline)':34s} {loop_rate:14,.0f} configs/s   ({len(sub):,} timed)")
    print(f"  {'speed-up':34s} {vec_rate / loop_rate:14.1f} x")
    print()
    print("Planner tick, 2-link, one state (cone + displayability + approximation + Eqs. 3-4)")
    print(f"  {'plan_brake_torques (fast path)':34s} {fast_us:10.2f} us/tick    (target <= 20)")
    print(f"  {'  + jacobian() from joint angles':34s} {full_us:10.2f} us/tick")
    print(f"  {'numpy path, one state (baseline)':34s} {numpy_us:10.2f} us/tick")
    print(f"  {'numpy path, batch of 10,000':34s} {batch_us:10.2f} us/state")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
