"""The realtime soak: the virtual-wall graph on the simulated device and on the CAN back-end, each for a long
run, and what must not happen in one (docs/safety.md, "The soak").

    python benchmarks/bench_faults.py [--seconds 600] [--devices sim,can] [--compose none] [--json] [--keep]
    python benchmarks/bench_faults.py --seconds 300 --devices sim --compose none,loop   # issue 20: composed beside processes

Per device (``launch/virtual_wall.toml device=sim`` and ``device=can``, realtime clock, 1 kHz, logger on):

- releases without a fault (target 0): the brake watchdog turning released while the device still samples, no
  brake fault behind it, plus the drivers' own command timeouts (``bench_can.releases_without_fault``);
- seq gaps (target 0): messages lost on each control topic, from the seq numbers in the log, and the
  joint states no brake drive answered;
- RSS growth per node (target: none that grows with the run): resident memory of every node process read from
  ``/proc/<pid>/stat`` every 0.25 s while the device samples; growth = RSS at the last joint_state − RSS once the
  run is warm (``--warmup`` s after the first joint_state), and that growth per minute;
- the loop's sensing-to-brake latency p50/p99/max (brake_drive stamp − its joint_state stamp, from the log).

``--compose none,loop`` soaks each device's graph in processes and with ``compose=loop`` (the control chain in
one container, docs/launch.md), one after the other in the same invocation; issue 20's target: the composed
graph's releases without a fault ≤ 1/5 of the process graph's.
The default 600 s is the soak the lead runs on a quiet machine; ``--seconds 30`` is a smoke run. Figures taken
while other work loads the machine say little about the realtime path (releases, p99) but do tell memory growth.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_can import release_events, releases_without_fault  # noqa: E402
from bench_loop import HOPS_2, CpuSampler, analyse, run_ours  # noqa: E402
from stalls import StallProbe, chance_of_steal, explain_releases  # noqa: E402

from passive_haptics.records.mcaplog import LogReader  # noqa: E402

MiB = 1024 * 1024


def rss_growth(cpu: CpuSampler, start_ns: int, end_ns: int) -> dict[str, dict]:
    """Per process, over the samples in [start_ns, end_ns] (the device sampling, once warm): RSS at the first and
    the last of them, the growth between them (MiB) and per minute, the largest. A process not running (RSS 0:
    exited, a zombie) is left out."""
    out = {}
    inside = [(t, v) for t, v in cpu.rss if start_ns <= t <= end_ns]
    for name in sorted({n for _, v in inside for n in v}):
        have = [(t, v[name]) for t, v in inside if v.get(name)]
        if not have:
            continue
        (tw, rw), (te, re) = have[0], have[-1]
        minutes = (te - tw) / 60e9
        growth = (re - rw) / MiB
        out[name] = {"warm_MiB": rw / MiB, "end_MiB": re / MiB, "max_MiB": max(r for _, r in have) / MiB,
                     "growth_MiB": growth, "growth_MiB_per_min": growth / minutes if minutes > 0 else 0.0,
                     "samples": len(have)}
    return out


def soak(device: str, seconds: float, warmup_s: float, tmp: str, keep: bool, explain: bool = False,
         compose: str = "none") -> dict:
    cpu = StallProbe() if explain else CpuSampler()
    try:
        cols, cores, log = run_ours(1000.0, seconds, tmp, f"soak-{device}-{compose}",
                                    extra=[f"device={device}", f"compose={compose}"], cpu=cpu)
    finally:
        if explain:
            cpu.stop()
    try:
        r = analyse(cols, cores, 1000.0, HOPS_2)
        releases = releases_without_fault(log)
        lat_us = r["lat_ns"] / 1e3
        stamps = cols["joint_state"]["stamp_ns"]
        window = (int(stamps.min()) + int(warmup_s * 1e9), int(stamps.max())) if len(stamps) else (0, 0)
        p50, p99 = np.percentile(lat_us, [50, 99]) if len(lat_us) else (float("nan"), float("nan"))
        return {
            "seconds": seconds, "ticks": r["ticks"],
            "releases_without_fault": int(sum(releases.values())), "releases_by_counter": releases,
            "seq_gaps": r["seq_gaps"], "seq_gaps_total": int(sum(r["seq_gaps"].values())),
            "unanswered_joint_states": r["unanswered"],
            "sensing_to_brake": {"n": int(len(lat_us)), "p50_us": float(p50), "p99_us": float(p99),
                                 "max_us": float(lat_us.max()) if len(lat_us) else float("nan")},
            "rss": rss_growth(cpu, *window), "cpu_cores": cores,
            "run_dir": os.path.dirname(log) if keep else None,
            **({"explained": explained(log, cpu, device, window, compose)} if explain else {}),
        }
    finally:
        if not keep:
            shutil.rmtree(os.path.dirname(log), ignore_errors=True)


def explained(log: str, probe: StallProbe, device: str, window: tuple[int, int], compose: str = "none") -> dict:
    """Each release without a fault of the run, explained from the probe (stalls.py), the machine's steal share
    over the run, and how often the steal test fires at a random instant (the chance a 'vcpu_stolen' is one)."""
    reader = LogReader(log)
    out = explain_releases(release_events(reader), reader.arrays("joint_state")["stamp_ns"],
                           reader.arrays("brake_command")["stamp_ns"], probe,
                           device_node="loop" if compose == "loop" else "sim_device" if device == "sim" else "can_sensing")
    out["steal_share"] = probe.steal_share()
    out["steal_by_chance"] = chance_of_steal(probe, *window)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=600.0, help="realtime seconds per device (default 600)")
    ap.add_argument("--devices", default="sim,can", help="comma-separated: sim, can")
    ap.add_argument("--warmup", type=float, default=5.0, help="seconds before the RSS baseline is taken")
    ap.add_argument("--compose", default="none", help="comma-separated: none (a process per node), loop (the chain in "
                    "one container); both: each device's graph both ways, one after the other")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--keep", action="store_true", help="keep the run directories")
    ap.add_argument("--explain", action="store_true", help="probe the loop's nodes every 1 ms (benchmarks/stalls.py: "
                    "~5 %% of a core) and say why each release came: the silent node waited for a CPU, its vCPU "
                    "was stolen, or it ran")
    args = ap.parse_args()
    devices = [d.strip() for d in args.devices.split(",") if d.strip()]
    bad = [d for d in devices if d not in ("sim", "can")]
    if bad or not devices:
        ap.error(f"--devices: unknown device(s) {bad or devices}; use sim and/or can")
    if args.seconds <= args.warmup:
        ap.error(f"--seconds ({args.seconds:g}) must exceed --warmup ({args.warmup:g})")
    composes = [c.strip() for c in args.compose.split(",") if c.strip()]
    if not composes or any(c not in ("none", "loop") for c in composes):
        ap.error(f"--compose: expected none and/or loop, got {args.compose!r}")
    tmp = tempfile.mkdtemp(prefix="phd-bench-faults-")
    out = {d if c == "none" else f"{d}+{c}": soak(d, args.seconds, args.warmup, tmp, args.keep, args.explain, c)
           for d in devices for c in composes}  # each removes its run dir
    if not args.keep:
        os.rmdir(tmp)
    if args.json:
        json.dump(out, sys.stdout, indent=1, default=float)
        print()
        return
    print(f"soak: virtual wall, realtime 1 kHz, logger on, {args.seconds:g} s per device")
    for d, r in out.items():
        s = r["sensing_to_brake"]
        print(f"  {d}: {r['ticks']} ticks | releases without a fault {r['releases_without_fault']} (target 0) "
              f"{r['releases_by_counter'] or ''} | seq gaps {r['seq_gaps_total']} (target 0), unanswered "
              f"{r['unanswered_joint_states']} | sensing-to-brake p50 {s['p50_us']:.0f} µs, p99 {s['p99_us']:.0f} µs, "
              f"max {s['max_us']:.0f} µs")
        for name, m in r["rss"].items():
            print(f"      {name:<14} RSS {m['warm_MiB']:7.1f} → {m['end_MiB']:7.1f} MiB "
                  f"(growth {m['growth_MiB']:+6.2f} MiB, {m['growth_MiB_per_min']:+6.3f} MiB/min)")
        if "explained" in r:
            e = r["explained"]
            print(f"      releases by silent node and cause: {e['by_cause'] or 'none'}; steal "
                  f"{100 * e['steal_share']:.2f} % of the CPUs' time, the steal test true at "
                  f"{100 * e['steal_by_chance']:.1f} % of random instants")
    for d in devices:  # issue 20: the composed graph's releases ≤ 1/5 of the process graph's
        if d in out and f"{d}+loop" in out:
            a, b = out[d]["releases_without_fault"], out[f"{d}+loop"]["releases_without_fault"]
            print(f"  {d}: composed releases without a fault {b} against {a} in processes: "
                  f"{'met' if 5 * b <= a else 'NOT MET'} (target ≤ 1/5)")


if __name__ == "__main__":
    main()
