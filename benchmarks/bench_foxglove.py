"""What the Foxglove bridge costs: its own CPU over a realtime virtual-wall run at 1 kHz.

    python benchmarks/bench_foxglove.py [--seconds 5] [--no-client] [--json]

Runs ``launch/virtual_wall.toml viz=foxglove`` (realtime clock, 1 kHz, logger
on) for ``--seconds`` of simulated time with the bridge on a free port of
127.0.0.1 and, unless ``--no-client``, a Foxglove WebSocket client subscribed
to every advertised channel that reads everything it is sent (what a viewer
costs the bridge). CPU is utime + stime from ``/proc/<pid>/stat``, sampled
every 0.25 s, over the steady part (from 0.5 s after the graph runs to the
last sample), as a fraction of one core, for the bridge and, for scale, the
logger and the other nodes. Target: the bridge ≤ 10 % of a core. Nothing
asserts a time; every process it starts it stops by pid.

``--profile``: the bridge's main thread runs under cProfile on its own CPU
clock (``time.thread_time``; a ``sitecustomize`` on the bridge's PYTHONPATH
starts it), and the split of its CPU is printed: receive (the state drain and
the runtime's socket), decode, scene (building the frame's Foxglove
messages), JSON (encoding), send (the SDK's ``log`` into its queues), timers
and loop (the rest of the main thread), and, from ``/proc/<pid>/task`` at
exit, ZeroMQ's I/O thread (reading the graph's sockets: every message of the
watched topics, in C++) and the SDK's own threads (the WebSocket server:
framing and sends). Per
second of the run, over the whole process (setup and imports in "setup").
cProfile's own cost inflates the Python parts (about 2x): read it as a split.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import pstats
import shutil
import threading
import time

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)
sys.path.insert(0, HERE)
from bench_loop import CpuSampler  # noqa: E402


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def client(port: int, stop: threading.Event, counts: dict) -> None:
    """Subscribe to every channel and read until ``stop``."""
    from websockets.sync.client import connect

    end = time.monotonic() + 30
    while not stop.is_set():
        try:
            ws = connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.websocket.v1", "foxglove.sdk.v1"], max_size=None)
            break
        except OSError:
            if time.monotonic() > end:
                return
            time.sleep(0.1)
    with ws:
        seen = set()
        while not stop.is_set():
            try:
                frame = ws.recv(timeout=0.2)
            except TimeoutError:
                continue
            except Exception:
                return
            if isinstance(frame, str):
                op = json.loads(frame)
                if op["op"] == "advertise":
                    subs = [{"id": ch["id"], "channelId": ch["id"]} for ch in op["channels"] if ch["id"] not in seen]
                    seen.update(ch["id"] for ch in op["channels"])
                    ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
            else:
                counts["messages"] = counts.get("messages", 0) + 1
                counts["bytes"] = counts.get("bytes", 0) + len(frame)


# started in the profiled node's interpreter (PYTHONPATH): cProfile on the main thread's CPU clock,
# and at exit the CPU of each of the process's threads (the SDK's are not Python)
SITECUSTOMIZE = """
import os
if os.environ.get("PHD_NODE") == os.environ.get("PHD_BENCH_PROFILE_NODE"):
    import atexit, cProfile, json, time
    _prof = cProfile.Profile(time.thread_time)
    _prof.enable()

    def _dump():
        _prof.disable()
        out = os.environ["PHD_BENCH_PROFILE_OUT"]
        _prof.dump_stats(out + ".prof")
        tick, threads = os.sysconf("SC_CLK_TCK"), {}
        for tid in os.listdir("/proc/self/task"):
            try:
                with open(f"/proc/self/task/{tid}/stat") as fh:
                    name, f = fh.read().split("(", 1)[1].rsplit(")", 1)
                f = f.split()
                threads[tid] = {"name": name, "cpu_s": (int(f[11]) + int(f[12])) / tick, "main": int(tid) == os.getpid()}
            except (OSError, IndexError, ValueError):
                pass
        with open(out + ".threads.json", "w") as fh:
            json.dump(threads, fh)

    atexit.register(_dump)
"""

# the split of the bridge's CPU: (category, functions whose cumulative time it is; file suffix, name)
SPLIT = (
    ("receive", (("bus.py", "recv_pending"), ("foxglove_bridge.py", "drain_newest"))),
    ("decode", (("schema.py", "decode"),)),
    ("scene", (("foxglove.py", "frame"),)),
    ("JSON", (("json/__init__.py", "dumps"), ("foxglove_bridge.py", "to_json"))),
)


def profile_split(out: str, seconds: float) -> dict:
    """ms of CPU per second of the run, by category (see the module's docstring)."""
    stats = pstats.Stats(out + ".prof").stats
    total = sum(tt for _, _, tt, _, _ in stats.values())

    def cum(*keys) -> float:
        return sum(ct for (path, _, name), (_, _, _, ct, _) in stats.items()
                   if any(path.endswith(suffix) and name == fn for suffix, fn in keys))

    split = {name: cum(*keys) for name, keys in SPLIT}
    # the SDK's log (its native queueing, and the JSON when it encodes it) less the JSON
    split["send"] = max(0.0, cum(("channel.py", "log")) - cum(("json/__init__.py", "dumps")))
    in_run = cum(("node.py", "run"))
    split["setup"] = total - in_run + cum(("foxglove_bridge.py", "setup"))  # imports, the server, the channels
    split["timers and loop"] = total - sum(split.values())
    with open(out + ".threads.json") as fh:
        threads = json.load(fh)
    zmq_io = [t for t in threads.values() if t["name"].startswith("ZMQbg")]
    split["ZeroMQ I/O thread"] = sum(t["cpu_s"] for t in zmq_io)
    split["SDK threads"] = sum(t["cpu_s"] for t in threads.values() if not t["main"] and t not in zmq_io)
    split["main thread (/proc)"] = sum(t["cpu_s"] for t in threads.values() if t["main"])
    return {k: 1000 * v / seconds for k, v in split.items()}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=5.0, help="simulated (= wall) time of the run [s]")
    ap.add_argument("--no-client", action="store_true", help="no viewer connected")
    ap.add_argument("--profile", action="store_true", help="the bridge under cProfile: the split of its CPU")
    ap.add_argument("--profile-out", metavar="FILE", help="with --profile: keep the cProfile stats there (pstats)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    port = free_port()
    with tempfile.TemporaryDirectory(prefix="phd-bench-fox-") as tmp:
        run_dir = os.path.join(tmp, "run")
        env = dict(os.environ)
        if args.profile:
            site = os.path.join(tmp, "site")
            os.mkdir(site)
            with open(os.path.join(site, "sitecustomize.py"), "w") as fh:
                fh.write(SITECUSTOMIZE)
            env.update(PYTHONPATH=os.pathsep.join(p for p in (site, env.get("PYTHONPATH")) if p),
                       PHD_BENCH_PROFILE_NODE="foxglove_bridge", PHD_BENCH_PROFILE_OUT=os.path.join(tmp, "bridge"))
        proc = subprocess.Popen([sys.executable, "-m", "passive_haptics.cli", "launch", os.path.join(REPO, "launch", "virtual_wall.toml"),
                                 "viz=foxglove", f"viz_port={port}", f"sim_duration={args.seconds}", "--run-dir", run_dir,
                                 "--no-console", "--quiet"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                                cwd=REPO, start_new_session=True, env=env)
        stop, counts = threading.Event(), {}
        reader = None if args.no_client else threading.Thread(target=client, args=(port, stop, counts), daemon=True)
        if reader:
            reader.start()
        sampler, pids, running_ns = CpuSampler(), {}, None

        def node_pids():
            nonlocal running_ns
            try:
                with open(os.path.join(run_dir, "graph.json")) as fh:
                    m = json.load(fh)
            except (OSError, ValueError):
                return pids
            if m.get("state") == "running" and running_ns is None:
                running_ns = time.monotonic_ns()
            pids.update({n["name"]: n["pid"] for n in m["nodes"] if n.get("pid")})
            return pids

        try:
            sampler.watch(proc, node_pids, timeout_s=args.seconds + 60)
        finally:
            stop.set()
            if proc.poll() is None:
                proc.terminate()
            proc.wait()
        if reader:
            reader.join(timeout=5)
        cores = sampler.cores((running_ns or 0) + 500_000_000, time.monotonic_ns())
        split = None
        if args.profile:
            prof = os.path.join(tmp, "bridge")
            if not os.path.exists(prof + ".prof"):
                print(f"no profile: the bridge did not exit normally\n{proc.stderr.read()[-2000:]}", file=sys.stderr)
                return 1
            split = profile_split(prof, args.seconds)
            if args.profile_out:
                shutil.copy(prof + ".prof", args.profile_out)
    result = {"seconds": args.seconds, "client": not args.no_client, "cpu_cores": cores, "client_received": counts,
              "exit_code": proc.returncode}
    if split is not None:
        result["bridge_split_ms_per_s"] = split
    if args.json:
        print(json.dumps(result, indent=1))
    else:
        for name, c in sorted(cores.items(), key=lambda kv: -kv[1]):
            print(f"{name:<16} {100 * c:5.1f} % of a core")
        if counts:
            print(f"client received {counts.get('messages', 0)} messages, {counts.get('bytes', 0) / 1024:.0f} KiB")
        bridge = cores.get("foxglove_bridge")
        if bridge is not None:
            print(f"target bridge ≤ 10 % of a core: {'met' if bridge <= 0.10 else 'NOT met'} ({100 * bridge:.1f} %)")
        if split is not None:
            print("bridge CPU split, ms per second of the run (cProfile on the main thread; SDK threads from /proc):")
            for name, ms in split.items():
                print(f"  {name:<20} {ms:6.1f}")
    return 0 if proc.returncode == 0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
