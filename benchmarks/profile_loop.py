"""Where the 1 kHz loop's CPU goes, per node: wake-ups, receive, decode, handler, encode, send, timers.

    python benchmarks/profile_loop.py [--seconds 5] [--rate-hz 1000] [--sample-hz 250] [--json] [-- launch args]

Runs the realtime virtual-wall experiment (``launch/virtual_wall.toml``, logger
on) and, while it runs, for every node process:

- CPU (user + system, from ``/proc/<pid>/stat``) over the run's steady part,
  as a fraction of one core and in µs per device tick;
- wake-ups per second: voluntary context switches (``/proc/<pid>/status``),
  i.e. how often the process blocked and was woken again;

both measured over ``--clean-seconds`` before py-spy attaches (py-spy stops the
process for every sample: at 250 Hz that alone adds about 250-500 switches a
second, and some CPU), then again while it samples (``*_sampled`` in the JSON);
- the split of its on-CPU time among the runtime's phases, from py-spy
  sampling stacks (``py-spy record --format raw``; a thread blocked in a
  syscall is not sampled, so every sample is Python code running): each
  stack is put in the phase of its innermost frame that names one (below),
  so ``encode`` inside a handler's ``publish`` counts as encode, not handler.

Phases, by the innermost matching frame:
  encode   ``encode``/``packb`` (msgpack, header) under ``publish``
  send     ``send``/``send_multipart`` (pyzmq) under ``publish``
  decode   ``decode``/``validate``/``unpackb`` under ``dispatch``
  receive  ``recv_pending``/``recv`` (the SUB socket)
  timers   ``run_timers``, ``_poll_timeout``, ``publish_status`` (the runtime's bookkeeping)
  handler  ``on_*`` and the node's own code under ``dispatch`` or a timer callback (a
           device's tick is a timer callback: its physics step counts here)
  wake-up  ``poll`` and the loop itself (``run``): the syscall and the loop pass around it
  other    anything else (start-up, imports, GC)
  kernel+native  the process's CPU (from /proc) that py-spy did not sample: it samples a thread
           only while it runs Python code, so this is the kernel's part of poll, send and receive
           and the ZeroMQ I/O thread

py-spy's sampling pauses the sampled process for a moment per sample (at
250 Hz about 1-2 % of its time); the CPU and wake-up figures come from /proc and are the
process's own. Needs ``py-spy`` (``pip install -e '.[bench]'``) and ptrace
rights (root, or ``kernel.yama.ptrace_scope = 0``). Prints a table per node;
``--json`` prints the same as JSON. Nothing asserts a time.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections import Counter

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_loop import experiment_file, phd_command  # noqa: E402  (one way to start the experiment)

PHASES = ("wake-up", "receive", "decode", "handler", "encode", "send", "timers", "other")
COLUMNS = PHASES + ("kernel+native",)
CLK_TCK = os.sysconf("SC_CLK_TCK")


def phase_of(stack: list[str]) -> str:
    """The phase of one sampled stack (frames root first, ``name (file:line)``)."""
    names = [f.split(" (", 1)[0].rsplit(".", 1)[-1] for f in stack]  # "Publisher.publish" -> "publish"
    files = [f.split(" (", 1)[1] if " (" in f else "" for f in stack]
    under = set(names)
    for depth, (name, file) in enumerate(zip(reversed(names), reversed(files))):  # innermost first
        if "publish" in under and (name in ("packb", "encode", "_encode", "stamp") or "msgpack" in file):
            return "encode"
        if "publish" in under and name in ("send", "send_multipart"):
            return "send"
        if "dispatch" in under and (name in ("decode", "validate", "unpackb", "_check") or "schema.py" in file):
            return "decode"
        if name in ("recv_pending", "recv", "recv_multipart"):
            return "receive"
        if name in ("run_timers", "_poll_timeout", "publish_status", "due"):
            # the runtime's own timer bookkeeping, or a node's timer callback (its work: handler)
            return "timers" if depth == 0 or name != "run_timers" else "handler"
        if name.startswith("on_") or name in ("dispatch",):
            return "handler"
        if name in ("poll", "run"):
            return "wake-up"
    return "other"


def read_profile(path: str) -> Counter:
    out: Counter = Counter()
    try:
        with open(path) as fh:
            for line in fh:
                stacks, _, count = line.rstrip("\n").rpartition(" ")
                if stacks and count.isdigit():
                    out[phase_of(stacks.split(";"))] += int(count)
    except OSError:
        pass
    return out


def proc_cpu_s(pid: int) -> float | None:
    try:
        with open(f"/proc/{pid}/stat") as fh:
            fields = fh.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / CLK_TCK
    except (OSError, IndexError, ValueError):
        return None


def proc_switches(pid: int) -> int | None:
    try:
        with open(f"/proc/{pid}/status") as fh:
            for line in fh:
                if line.startswith("voluntary_ctxt_switches"):
                    return int(line.split()[1])
    except (OSError, ValueError):
        pass
    return None


def node_pids(run_dir: str) -> dict[str, int]:
    try:
        with open(os.path.join(run_dir, "graph.json")) as fh:
            g = json.load(fh)
        if g.get("state") != "running":
            return {}
        return {n["name"]: n["pid"] for n in g["nodes"] if n.get("pid")}
    except (OSError, ValueError, KeyError):
        return {}


def profile(seconds: float, rate_hz: float, sample_hz: int, extra: list[str], tmp: str, clean_s: float = 2.0) -> dict:
    if shutil.which("py-spy") is None and not os.path.exists(os.path.join(os.path.dirname(sys.executable), "py-spy")):
        sys.exit("py-spy is not installed: pip install -e '.[bench]'")
    spy = shutil.which("py-spy") or os.path.join(os.path.dirname(sys.executable), "py-spy")
    run_dir = os.path.join(tmp, "run")
    settle_s = 1.0  # start-up and the hand's first waypoint: not the steady loop
    cmd = phd_command() + ["launch", experiment_file(rate_hz, tmp), "clock=realtime",
                           f"sim_duration={seconds + clean_s + settle_s + 1}",
                           *extra, "--run-dir", run_dir, "--no-console", "--quiet"]
    launcher = subprocess.Popen(cmd, start_new_session=True)
    spies: list[subprocess.Popen] = []
    try:
        deadline = time.monotonic() + 60
        pids: dict[str, int] = {}
        while not pids and time.monotonic() < deadline and launcher.poll() is None:
            time.sleep(0.1)
            pids = node_pids(run_dir)
        if not pids:
            raise RuntimeError(f"the graph did not start (see {run_dir}/logs)")
        time.sleep(settle_s)
        clean0 = {n: (proc_cpu_s(p), proc_switches(p)) for n, p in pids.items()}
        c0 = time.monotonic()
        time.sleep(clean_s)  # nothing attached: the process's own CPU and wake-ups
        before = {n: (proc_cpu_s(p), proc_switches(p)) for n, p in pids.items()}
        t0 = time.monotonic()
        clean_wall_s = t0 - c0
        for name, pid in pids.items():
            spies.append(subprocess.Popen([spy, "record", "--pid", str(pid), "--duration", str(int(seconds)),
                                           "--rate", str(sample_hz), "--format", "raw",
                                           "-o", os.path.join(tmp, f"{name}.txt")],
                                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        time.sleep(seconds)
        after = {n: (proc_cpu_s(p), proc_switches(p)) for n, p in pids.items()}
        wall_s = time.monotonic() - t0
        for s in spies:
            s.wait(timeout=30)
        launcher.wait(timeout=seconds * 4 + 60)
    finally:
        for s in spies:
            if s.poll() is None:
                s.kill()
                s.wait()
        if launcher.poll() is None:
            os.killpg(launcher.pid, signal.SIGINT)
            launcher.wait(timeout=30)
    ticks = rate_hz * wall_s
    nodes = {}
    for name in pids:
        (c0, w0), (c1, w1) = before[name], after[name]
        (k0, v0) = clean0[name]
        if None in (c0, c1, w0, w1, k0, v0):
            continue
        cpu_s = c1 - c0
        phases = read_profile(os.path.join(tmp, f"{name}.txt"))
        per_tick = {ph: phases[ph] / sample_hz / ticks * 1e6 for ph in PHASES}
        # py-spy samples a thread only while it runs Python code; the rest of the process's CPU is
        # kernel and native time outside it (poll, send and receive syscalls, the ZeroMQ I/O thread)
        per_tick["kernel+native"] = max(0.0, cpu_s / ticks * 1e6 - sum(per_tick.values()))  # while sampled
        nodes[name] = {
            "cpu_cores": (c0 - k0) / clean_wall_s,
            "cpu_us_per_tick": (c0 - k0) / (rate_hz * clean_wall_s) * 1e6,
            "wakeups_per_s": (w0 - v0) / clean_wall_s,
            "cpu_cores_sampled": cpu_s / wall_s,
            "wakeups_per_s_sampled": (w1 - w0) / wall_s,
            "samples": sum(phases.values()),
            "phase_us_per_tick": per_tick,
        }
    return {"rate_hz": rate_hz, "seconds": wall_s, "nodes": nodes,
            "total_cores": sum(n["cpu_cores"] for n in nodes.values())}


def print_table(r: dict) -> None:
    print(f"virtual_wall realtime at {r['rate_hz']:g} Hz, {r['seconds']:.1f} s profiled; "
          f"graph CPU {r['total_cores']:.2f} cores (cores, µs/tick, wake/s: before py-spy attached)")
    head = f"{'node':<14}{'cores':>7}{'µs/tick':>9}{'wake/s':>8}  " + "".join(f"{p:>{max(9, len(p) + 1)}}" for p in COLUMNS)
    print(head)
    print("-" * len(head))
    for name, n in sorted(r["nodes"].items(), key=lambda kv: -kv[1]["cpu_cores"]):
        ph = n["phase_us_per_tick"]
        print(f"{name:<14}{n['cpu_cores']:>7.3f}{n['cpu_us_per_tick']:>9.1f}{n['wakeups_per_s']:>8.0f}  "
              + "".join(f"{ph[p]:>{max(9, len(p) + 1)}.1f}" for p in COLUMNS))
    print("(phase columns: µs of CPU per device tick while py-spy sampled; py-spy samples of Python code, kernel+native "
          "the rest of /proc's CPU)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=5.0, help="profiled time [s] (default 5)")
    ap.add_argument("--rate-hz", type=float, default=1000.0, help="device rate [Hz] (default 1000)")
    ap.add_argument("--sample-hz", type=int, default=250, help="py-spy sampling rate [Hz] (default 250)")
    ap.add_argument("--clean-seconds", type=float, default=2.0, help="CPU and wake-ups measured this long before py-spy "
                    "attaches [s] (default 2)")
    ap.add_argument("--json", action="store_true", help="print JSON")
    ap.add_argument("launch_args", nargs="*", help="more launch arguments (name=value)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="phd-profile-") as tmp:
        r = profile(args.seconds, args.rate_hz, args.sample_hz, args.launch_args, tmp, args.clean_seconds)
    print(json.dumps(r, indent=1) if args.json else "", end="")
    if not args.json:
        print_table(r)


if __name__ == "__main__":
    main()
