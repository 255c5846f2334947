"""The machine's own wake-up latency: what any 1 kHz process gets from this host, with no graph at all.

    python benchmarks/bench_wakeup.py [--seconds 60] [--priority 50] [--period-us 1000] [--json]

One process per CPU, pinned to it, at SCHED_FIFO ``--priority`` (the control nodes' priority; the normal
scheduler when the call is refused), each sleeping to an absolute deadline every ``--period-us`` (1 ms) and
recording how late it woke: the measurement of rt-tests' ``cyclictest -m -p 50 -i 1000 -a -t``, in Python (the
interpreter's own wake-up path is part of what every node pays). Beside it, the machine's steal (``/proc/stat``).

What it says about the graph: the brake's watchdog releases when no command came for 10 ms. If a lone process that
only sleeps and wakes misses its deadline by 10 ms some number of times a minute on this host, a loop of three such
processes cannot do better; those are the releases without a fault that no change to the graph removes.

``--busy``: the other floor, for a graph that keeps a CPU busy. One SCHED_FIFO process on the last CPU that never
sleeps, beside one normal-scheduler task at nice 19 waiting on the same CPU, and every stretch longer than 1 ms in
which the FIFO process did not run. On Linux 6.12 and later the kernel's fair server (a deadline server for the
normal scheduler's tasks: 50 ms of every 1 s per CPU by default, whatever ``sched_rt_runtime_us`` says) runs the
waiting normal tasks for its whole budget once a period when FIFO work left them none: FIFO processes on that CPU
stop for up to 50 ms, about once a second.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from stalls import cpu_steal_ticks  # noqa: E402

THRESHOLDS_US = (100, 500, 1_000, 5_000, 10_000)


def _sleeper(cpu: int, seconds: float, priority: int, period_ns: int, out) -> None:
    os.sched_setaffinity(0, {cpu})
    policy = "normal"
    if priority:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
            policy = f"SCHED_FIFO {priority}"
        except PermissionError:
            pass
    n = int(seconds * 1e9 / period_ns)
    late = np.empty(n, dtype=np.int64)
    nxt = time.monotonic_ns() + period_ns
    for i in range(n):
        delay = nxt - time.monotonic_ns()
        if delay > 0:
            time.sleep(delay / 1e9)
        late[i] = time.monotonic_ns() - nxt
        nxt += period_ns
        if late[i] > period_ns:  # after a long stall: the next deadline from now, as a pacer that skips does
            nxt = time.monotonic_ns() + period_ns
    out.put((cpu, policy, late.tobytes()))


def lateness(seconds: float, priority: int = 50, period_us: int = 1000) -> list[tuple[int, str, np.ndarray]]:
    """One sleeper per CPU for ``seconds``: (cpu, scheduling policy, how late each wake-up was, µs), by CPU
    (benchmarks/bench_loop.py runs it beside the loops it compares)."""
    cpus = sorted(os.sched_getaffinity(0))
    q = mp.Queue()
    procs = [mp.Process(target=_sleeper, args=(c, seconds, priority, period_us * 1000, q)) for c in cpus]
    for p in procs:
        p.start()
    results = [q.get(timeout=seconds * 3 + 30) for _ in procs]
    for p in procs:
        p.join()
    return [(cpu, policy, np.frombuffer(raw, dtype=np.int64) / 1e3) for cpu, policy, raw in sorted(results)]


def _normal_task(cpu: int, seconds: float) -> None:
    os.sched_setaffinity(0, {cpu})
    os.nice(19)
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        pass


def _spinner(cpu: int, seconds: float, priority: int, out) -> None:
    os.sched_setaffinity(0, {cpu})
    policy = "normal"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        policy = f"SCHED_FIFO {priority}"
    except PermissionError:
        pass
    t0 = last = time.monotonic_ns()
    end = t0 + int(seconds * 1e9)
    gaps = []
    while last < end:
        now = time.monotonic_ns()
        if now - last > 1_000_000:
            gaps.append((last - t0, now - last))
        last = now
    out.put((policy, gaps))


def off_cpu(seconds: float, priority: int = 50, cpu: int | None = None) -> dict:
    """A FIFO process that never sleeps on ``cpu`` (the last one), a nice-19 normal task waiting beside it, for
    ``seconds``: the stretches > 1 ms in which the FIFO process did not run (start s, length ms), and the share of
    its time lost. The normal task is stopped by its pid at the end."""
    cpu = sorted(os.sched_getaffinity(0))[-1] if cpu is None else cpu
    q = mp.Queue()
    normal = mp.Process(target=_normal_task, args=(cpu, seconds + 5.0), daemon=True)
    normal.start()
    spin = mp.Process(target=_spinner, args=(cpu, seconds, priority, q))
    try:
        spin.start()
        policy, gaps = q.get(timeout=seconds * 3 + 30)
        spin.join()
    finally:
        for p in (spin, normal):
            if p.is_alive():
                p.terminate()
                p.join()
    return {"cpu": cpu, "policy": policy, "seconds": seconds,
            "gaps": [(a / 1e9, b / 1e6) for a, b in gaps], "lost_share": sum(b for _, b in gaps) / (seconds * 1e9)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=60.0, help="how long each sleeper runs")
    ap.add_argument("--priority", type=int, default=50, help="SCHED_FIFO priority (0: the normal scheduler)")
    ap.add_argument("--period-us", type=int, default=1000, help="the sleep period [µs]")
    ap.add_argument("--busy", action="store_true", help="a FIFO process that never sleeps, a normal task waiting on "
                    "its CPU (the last): when the kernel stops the FIFO process, and for how long")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    if args.busy:
        r = off_cpu(args.seconds, args.priority)
        if args.json:
            json.dump(r, sys.stdout, indent=1)
            print()
            return
        print(f"a busy {r['policy']} process on cpu{r['cpu']}, a nice-19 task waiting beside it, {args.seconds:g} s: "
              f"off its CPU {100 * r['lost_share']:.2f} % of the time, {len(r['gaps'])} stretches > 1 ms: "
              + ", ".join(f"at {a:.3f} s {b:.1f} ms" for a, b in r["gaps"]))
        return
    cpus = sorted(os.sched_getaffinity(0))
    steal0, t0 = sum(cpu_steal_ticks()), time.monotonic()
    results = lateness(args.seconds, args.priority, args.period_us)
    wall_s = time.monotonic() - t0
    steal_share = (sum(cpu_steal_ticks()) - steal0) * 0.01 / (wall_s * len(cpus))
    out = {"seconds": args.seconds, "period_us": args.period_us, "steal_share": steal_share, "cpus": {}}
    for cpu, policy, late_us in results:
        minutes = args.seconds / 60
        out["cpus"][cpu] = {
            "policy": policy, "wakeups": int(len(late_us)),
            "p50_us": float(np.percentile(late_us, 50)), "p99_us": float(np.percentile(late_us, 99)),
            "p99_99_us": float(np.percentile(late_us, 99.99)), "max_us": float(late_us.max()),
            "later_than_us_per_min": {str(t): float((late_us > t).sum() / minutes) for t in THRESHOLDS_US},
        }
    if args.json:
        json.dump(out, sys.stdout, indent=1)
        print()
        return
    print(f"wake-up latency: one sleeper per CPU, period {args.period_us} µs, {args.seconds:g} s; "
          f"steal {100 * steal_share:.2f} % of the CPUs' time")
    for cpu, r in out["cpus"].items():
        per_min = ", ".join(f">{int(t) // 1000 if int(t) >= 1000 else t}{'ms' if int(t) >= 1000 else 'µs'} "
                            f"{v:.1f}" for t, v in r["later_than_us_per_min"].items())
        print(f"  cpu{cpu} ({r['policy']}): p50 {r['p50_us']:.0f} µs, p99 {r['p99_us']:.0f} µs, "
              f"p99.99 {r['p99_99_us']:.0f} µs, max {r['max_us']:.0f} µs | per minute: {per_min}")


if __name__ == "__main__":
    main()
