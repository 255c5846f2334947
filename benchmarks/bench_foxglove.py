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
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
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


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=5.0, help="simulated (= wall) time of the run [s]")
    ap.add_argument("--no-client", action="store_true", help="no viewer connected")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    port = free_port()
    with tempfile.TemporaryDirectory(prefix="phd-bench-fox-") as tmp:
        run_dir = os.path.join(tmp, "run")
        proc = subprocess.Popen([sys.executable, "-m", "passive_haptics.cli", "launch", os.path.join(REPO, "launch", "virtual_wall.toml"),
                                 "viz=foxglove", f"viz_port={port}", f"sim_duration={args.seconds}", "--run-dir", run_dir,
                                 "--no-console", "--quiet"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                                cwd=REPO, start_new_session=True)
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
    result = {"seconds": args.seconds, "client": not args.no_client, "cpu_cores": cores, "client_received": counts,
              "exit_code": proc.returncode}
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
    return 0 if proc.returncode == 0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
