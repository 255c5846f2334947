"""What the Foxglove bridge costs: its own CPU over a realtime virtual-wall run at 1 kHz.

    python benchmarks/bench_foxglove.py [--seconds 5] [--forms sampled,every] [--repeat N] [--no-client] [--json]
    python benchmarks/bench_foxglove.py --scene-log RUN/log.mcap     # the cost of building one displayed frame

Runs ``launch/virtual_wall.toml viz=foxglove`` (realtime clock, 1 kHz, logger
on) for ``--seconds`` of simulated time with the bridge on a free port of
127.0.0.1 and, unless ``--no-client``, a Foxglove WebSocket client subscribed
to every advertised channel that reads everything it is sent (what a viewer
costs the bridge). CPU is utime + stime from ``/proc/<pid>/stat``, sampled
every 0.25 s, over the steady part (from 0.5 s after the graph runs to the
last sample), as a fraction of one core, for the bridge and, for scale, the
logger and the other nodes, and per thread of the bridge (its main thread,
ZeroMQ's I/O thread, the SDK's WebSocket threads). ``--forms`` runs the
bridge's ways of reading the 1 kHz topics interleaved in one benchmark:
``sampled`` (the publishers' sampled feed at 2 × rate_hz, the default) and
``every`` (every message, as before the feed: ``viz_sampled=false``), medians
of ``--repeat`` runs each. Target: the bridge ≤ 10 % of a core. Nothing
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
    in_run = cum(("executors.py", "run"))
    split["setup"] = total - in_run + cum(("foxglove_bridge.py", "setup"))  # imports, the server, the channels
    split["timers and loop"] = total - sum(split.values())
    with open(out + ".threads.json") as fh:
        threads = json.load(fh)
    zmq_io = [t for t in threads.values() if t["name"].startswith("ZMQbg")]
    split["ZeroMQ I/O thread"] = sum(t["cpu_s"] for t in zmq_io)
    split["SDK threads"] = sum(t["cpu_s"] for t in threads.values() if not t["main"] and t not in zmq_io)
    split["main thread (/proc)"] = sum(t["cpu_s"] for t in threads.values() if t["main"])
    return {k: 1000 * v / seconds for k, v in split.items()}


FORMS = {"sampled": "viz_sampled=true", "every": "viz_sampled=false"}  # the 1 kHz topics: sampled feed, or every message


def thread_ticks(pid: int) -> dict[str, int]:
    """CPU ticks (utime + stime) of each of a process's threads, by kind: main, ZeroMQ I/O, the SDK's (Rust)."""
    out = {"main": 0, "ZeroMQ I/O": 0, "SDK": 0}
    try:
        tids = os.listdir(f"/proc/{pid}/task")
    except OSError:
        return out
    for tid in tids:
        try:
            with open(f"/proc/{pid}/task/{tid}/stat") as fh:
                name, f = fh.read().split("(", 1)[1].rsplit(")", 1)
        except OSError:
            continue
        f = f.split()
        kind = "main" if int(tid) == pid else "ZeroMQ I/O" if name.startswith("ZMQbg") else "SDK"
        out[kind] += int(f[11]) + int(f[12])
    return out


def run_once(args, form: str) -> dict:
    """One run of virtual_wall with the bridge reading the 1 kHz topics in ``form``; its figures."""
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
                                 "viz=foxglove", f"viz_port={port}", FORMS[form], f"sim_duration={args.seconds}",
                                 "--run-dir", run_dir, "--no-console", "--quiet"], stdout=subprocess.DEVNULL,
                                stderr=subprocess.PIPE, text=True, cwd=REPO, start_new_session=True, env=env)
        stop, counts = threading.Event(), {}
        reader = None if args.no_client else threading.Thread(target=client, args=(port, stop, counts), daemon=True)
        if reader:
            reader.start()
        sampler, pids, running_ns = CpuSampler(), {}, None
        threads: list[tuple[int, dict]] = []  # (monotonic ns, the bridge's ticks by thread kind)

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
            if "foxglove_bridge" in pids:
                threads.append((time.monotonic_ns(), thread_ticks(pids["foxglove_bridge"])))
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
        t0 = (running_ns or 0) + 500_000_000
        cores = sampler.cores(t0, time.monotonic_ns())
        steady = [(t, v) for t, v in threads if t >= t0 and sum(v.values())]
        by_thread = {}
        if len(steady) > 1:
            (ta, a), (tb, b) = steady[0], steady[-1]
            by_thread = {k: (b[k] - a[k]) / sampler.tick / ((tb - ta) / 1e9) for k in a}
        split = None
        if args.profile:
            prof = os.path.join(tmp, "bridge")
            if not os.path.exists(prof + ".prof"):
                print(f"no profile: the bridge did not exit normally\n{proc.stderr.read()[-2000:]}", file=sys.stderr)
                return {"form": form, "exit_code": proc.returncode or 1}
            split = profile_split(prof, args.seconds)
            if args.profile_out:
                shutil.copy(prof + ".prof", args.profile_out)
    out = {"form": form, "seconds": args.seconds, "client": not args.no_client, "cpu_cores": cores,
           "bridge_threads_cores": by_thread, "client_received": counts, "exit_code": proc.returncode}
    if split is not None:
        out["bridge_split_ms_per_s"] = split
    return out


def scene_cost(log_path: str, every: int = 200, passes: int = 5) -> dict:
    """µs to build one displayed frame (scene, transforms, joint states: ``records.foxglove.Frames.frame``) from a
    recorded run, warm: every ``every``-th message's newest states, the best of ``passes`` passes over them."""
    from passive_haptics.records.foxglove import Frames, geometry_from_manifest
    from passive_haptics.records.mcaplog import LogReader

    reader = LogReader(log_path)
    graph = reader.attachment("graph.json")
    frames = Frames(geometry_from_manifest(json.loads(graph) if graph else {}, os.path.dirname(log_path)))
    moments = []
    for i, (topic, _, msg) in enumerate(reader.messages(None, None, None)):
        frames.take(topic, msg)
        if i % every == 0 and frames.topics[0] in frames.latest:
            moments.append(dict(frames.latest))
    best = float("inf")
    for _ in range(passes):
        t0 = time.perf_counter()
        for latest in moments:
            frames.latest = latest
            frames.frame(0)
        best = min(best, (time.perf_counter() - t0) / max(1, len(moments)))
    return {"log": log_path, "frames": len(moments), "frame_us": 1e6 * best}


def median(values):
    v = sorted(values)
    return v[len(v) // 2] if len(v) % 2 else 0.5 * (v[len(v) // 2 - 1] + v[len(v) // 2]) if v else float("nan")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=5.0, help="simulated (= wall) time of the run [s]")
    ap.add_argument("--forms", default="sampled", help="comma-separated, interleaved: sampled (the publishers' "
                    "sampled feed, the default), every (every message of the 1 kHz topics, as before it)")
    ap.add_argument("--repeat", type=int, default=1, help="runs of each form, interleaved (medians reported)")
    ap.add_argument("--no-client", action="store_true", help="no viewer connected")
    ap.add_argument("--profile", action="store_true", help="the bridge under cProfile: the split of its CPU")
    ap.add_argument("--profile-out", metavar="FILE", help="with --profile: keep the cProfile stats there (pstats)")
    ap.add_argument("--scene-log", metavar="LOG.mcap", help="instead of a run: µs to build one displayed frame from "
                    "this recorded run (warm, best of 5 passes over every 200th message's states)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    if args.scene_log:
        cost = scene_cost(args.scene_log)
        print(json.dumps(cost) if args.json else f"{cost['frame_us']:.1f} µs per frame (scene, transforms, joint "
              f"states), best of 5 passes over {cost['frames']} frames of {cost['log']}")
        return 0
    forms = [f.strip() for f in args.forms.split(",") if f.strip()]
    bad = [f for f in forms if f not in FORMS]
    if bad or not forms or args.repeat < 1:
        ap.error(f"--forms: expected some of {', '.join(FORMS)}, got {args.forms!r}" if bad or not forms
                 else "--repeat: expected ≥ 1")
    runs = [run_once(args, form) for _ in range(args.repeat) for form in forms]
    medians = {}
    for form in forms:
        mine = [r for r in runs if r["form"] == form and r.get("cpu_cores")]
        names = {n for r in mine for n in r["cpu_cores"]}
        medians[form] = {"cpu_cores": {n: median([r["cpu_cores"][n] for r in mine if n in r["cpu_cores"]]) for n in names},
                         "bridge_threads_cores": {k: median([r["bridge_threads_cores"].get(k, 0.0) for r in mine])
                                                  for k in ("main", "ZeroMQ I/O", "SDK")},
                         "client_messages_per_s": median([r["client_received"].get("messages", 0) / args.seconds for r in mine])}
    result = {"seconds": args.seconds, "client": not args.no_client, "repeat": args.repeat, "medians": medians, "runs": runs}
    if args.json:
        print(json.dumps(result, indent=1))
    else:
        names = sorted({n for m in medians.values() for n in m["cpu_cores"]},
                       key=lambda n: -max(m["cpu_cores"].get(n, 0) for m in medians.values()))
        print(f"% of a core, median of {args.repeat} run(s) of {args.seconds:g} s per form"
              f"{'' if args.no_client else ', a viewer on every channel'}")
        print(f"{'':<26}" + "".join(f"{f:>10}" for f in forms))
        for n in names:
            print(f"{n:<26}" + "".join(f"{100 * medians[f]['cpu_cores'].get(n, float('nan')):10.1f}" for f in forms))
        for k in ("main", "ZeroMQ I/O", "SDK"):
            print(f"{'  bridge ' + k + ' thread':<26}" + "".join(f"{100 * medians[f]['bridge_threads_cores'][k]:10.1f}" for f in forms))
        loop = ("sim_device", "planner", "brake")
        print(f"{'loop nodes (sum)':<26}" + "".join(
            f"{100 * sum(medians[f]['cpu_cores'].get(n, 0) for n in loop):10.1f}" for f in forms))
        if not args.no_client:
            print(f"{'client messages/s':<26}" + "".join(f"{medians[f]['client_messages_per_s']:10.0f}" for f in forms))
        for f in forms:
            bridge = medians[f]["cpu_cores"].get("foxglove_bridge")
            if bridge is not None:
                print(f"{f}: target bridge ≤ 10 % of a core: {'met' if bridge <= 0.10 else 'NOT met'} ({100 * bridge:.1f} %)")
        for r in runs:
            if "bridge_split_ms_per_s" in r:
                print(f"bridge CPU split ({r['form']}), ms per second of the run (cProfile on the main thread; other threads from /proc):")
                for name, ms in r["bridge_split_ms_per_s"].items():
                    print(f"  {name:<20} {ms:6.1f}")
    return 0 if all(r["exit_code"] == 0 for r in runs) else 1


if __name__ == "__main__":
    raise SystemExit(main())
