"""The CAN back-end beside the simulated device, in one run: frame throughput, sensing-to-brake
latency on the shared bus, and the bus load of the frame set.

    python benchmarks/bench_can.py [--seconds 5] [--repeat 10] [--json]

- sim: ``launch/virtual_wall.toml device=sim`` (realtime, 1 kHz, logger on).
- can: ``launch/virtual_wall.toml device=can``: the device emulator plays the boards on a
  python-can-remote server sharing a ``virtual`` bus on 127.0.0.1; can_sensing and the brake
  node are on that bus. The 2 graph hops of sim become: emulator → server → can_sensing
  (CAN), can_sensing → planner → brake (ZeroMQ), brake → server → emulator (CAN).
- sensing-to-brake = brake_drive stamp − its joint_state stamp (from the logs; for can the
  joint_state is stamped by can_sensing when a cycle's frames are in, so the CAN hop from the
  boards is not in it; the frame throughput and the CAN record give that side).
- frame throughput: frames in ``can.blf`` (everything can_sensing saw on the bus) per second.
- releases without a fault: the brake node's watchdog turning released while the device
  still samples (from ``brake_status``; a brake fault aside) plus the drivers' own command
  timeouts (the device's ``driver_timeouts``): on a healthy run, 0.
- graph CPU: utime + stime of every node from ``/proc`` over the steady part (the bus server
  is a child of the launcher, not a node: its share is printed apart when found).
- bus load: the DBC's frame set at 1 kHz, worst-case bit stuffing, as a fraction of 1 Mbit/s
  (the physical budget; python-can-remote over loopback has no bitrate of its own).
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
from bench_loop import HOPS_2, analyse, pool, run_ours  # noqa: E402  (the same runner and figures as bench_loop)

from passive_haptics.can import DEFAULT_DBC, DeviceCodec, read_frames  # noqa: E402
from passive_haptics.records.mcaplog import LogReader  # noqa: E402


def frame_throughput(run_dir: str) -> dict:
    stamps = np.array([m.timestamp for m in read_frames(os.path.join(run_dir, "can.blf"))])
    if len(stamps) < 2:
        return {"frames": int(len(stamps))}
    span = float(stamps[-1] - stamps[0])
    gaps = np.diff(stamps) * 1e6
    return {"frames": int(len(stamps)), "span_s": span, "frames_per_s": (len(stamps) - 1) / span,
            "gap_p99_us": float(np.percentile(gaps, 99)), "gap_max_us": float(gaps.max())}


def release_events(reader: LogReader) -> list[tuple[int, str]]:
    """(stamp_ns, reason) of each turn of the brake watchdog to a release reason other than ``brake_fault``,
    stamped before the device's last ``joint_state``."""
    end_ns = int(reader.arrays("joint_state")["stamp_ns"].max())
    out, reason = [], "ok"
    for m in reader.messages(["brake_status"]):
        r = m.msg["watchdog"]
        if r != reason and r not in ("ok", "brake_fault") and m.msg["stamp_ns"] <= end_ns:
            out.append((int(m.msg["stamp_ns"]), r))
        reason = r
    return out


def releases_without_fault(log_path: str) -> dict:
    """Releases of a run that no fault explains, while the device still sampled.

    The brake node's watchdog turning to a reason other than ``ok`` (``brake_fault`` aside:
    that one has a fault) in its ``brake_status``, stamped before the device's last
    ``joint_state`` (the command timeout once the experiment stopped is the end of the run,
    not a release), plus the drivers' own command timeouts (the device's ``driver_timeouts``
    counter in its last ``node_status``)."""
    reader = LogReader(log_path)
    out: dict[str, int] = {}
    for _, r in release_events(reader):
        out[f"watchdog_{r}"] = out.get(f"watchdog_{r}", 0) + 1
    last = {}
    for m in reader.messages(["node_status"]):
        last[m.msg["node"]] = m.msg["counters"]
    for node, counters in last.items():
        if counters.get("driver_timeouts"):
            out[f"{node}.driver_timeouts"] = int(counters["driver_timeouts"])
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=5.0, help="simulated seconds per run")
    ap.add_argument("--repeat", type=int, default=1, help="runs per device, interleaved (sim, can, sim, ...)")
    ap.add_argument("--devices", default="sim,can", help="back-ends to run, interleaved: DEVICE or DEVICE:ARG=VALUE[+ARG=VALUE] "
                    "(e.g. can:bus_in_emulator=false, the bus in a server process of its own)")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--keep", action="store_true", help="keep the run directories")
    args = ap.parse_args()
    tmp = tempfile.mkdtemp(prefix="phd-bench-can-")
    out = {}
    try:
        devices = args.devices.split(",")
        runs = {d: [] for d in devices}
        releases = {d: [] for d in devices}
        frames = []
        for i in range(args.repeat):
            for device in devices:
                name, _, more = device.partition(":")
                cols, cpu, log = run_ours(1000.0, args.seconds, tmp, f"{name}-{devices.index(device)}-{i}",
                                          extra=[f"device={name}", *filter(None, more.split("+"))])
                runs[device].append(analyse(cols, cpu, 1000.0, HOPS_2))
                releases[device].append(releases_without_fault(log))
                if device.startswith("can"):
                    frames.append(frame_throughput(os.path.dirname(log)))
                if not args.keep:
                    shutil.rmtree(os.path.dirname(log), ignore_errors=True)
        for device in devices:
            out[device] = pool(runs[device])
            out[device]["releases_without_fault_per_run"] = [sum(r.values()) for r in releases[device]]
            out[device]["releases_without_fault_by_counter"] = {
                k: sum(r.get(k, 0) for r in releases[device]) for k in sorted({k for r in releases[device] for k in r})}
        if frames:
            out["can_frames"] = frames[-1]
        codec = DeviceCodec(DEFAULT_DBC, joints=2)
        out["bus_load_1kHz"] = codec.bus_load(1000.0)
    finally:
        if not args.keep:
            shutil.rmtree(tmp, ignore_errors=True)
    if args.json:
        print(json.dumps(out, indent=1, default=float))
        return
    print(f"virtual wall, realtime 1 kHz, logger on, {args.seconds:g} s simulated per run, {args.repeat} run(s) per device")
    print(f"  {'device':<6} {'n':>6} {'p50 µs':>8} {'p99 µs':>8} {'max µs':>8} | {'period mean':>11} {'std':>6} {'>1.5T':>6} | "
          f"{'seq gaps':>8} {'unanswered':>10} | {'CPU cores':>9} | releases without a fault per run")
    for device in devices:
        r = out[device]
        s, p = r["sensing_to_brake"], r["tick_period"]
        print(f"  {device:<6} {s['n']:>6} {s['p50_us']:8.0f} {s['p99_us']:8.0f} {s['max_us']:8.0f} | {p['mean_us']:11.1f} "
              f"{p['std_us']:6.1f} {p['late_gt_1.5T']:>6} | {sum(r['seq_gaps'].values()):>8} {r['unanswered_joint_states']:>10} | "
              f"{np.mean(r['per_run_cpu_total']):9.2f} | {r['releases_without_fault_per_run']}")
        for key, n in r["releases_without_fault_by_counter"].items():
            print(f"           {key}: {n}")
    f = out.get("can_frames", {"frames": 0})
    print(f"  can frames on the shared bus: {f['frames']} in {f.get('span_s', 0):.2f} s = {f.get('frames_per_s', 0):,.0f} frames/s, "
          f"gap p99 {f.get('gap_p99_us', 0):.0f} µs, max {f.get('gap_max_us', 0):.0f} µs")
    print(f"  bus load of the frame set at 1 kHz (2 joints, worst-case stuffing): {out['bus_load_1kHz'] * 100:.1f} % of 1 Mbit/s")


if __name__ == "__main__":
    main()
