"""The closed loop of the virtual-wall experiment versus a raw-pyzmq chain of the same hops, in one run.

    python benchmarks/bench_loop.py [--seconds 5] [--rates 1000,2000] [--repeat 1] [--loops planner,wall] [--designs 3link,cvt:2] [--json] [--keep]
    python benchmarks/bench_loop.py --loops composed,can-composed --rates 1000 --repeat 5 --designs ''   # issue 20

At 1 kHz the same experiment also runs on the other designs (``--designs``, docs/designs.md),
ours only, with the same targets as the 2-link (p99 sensing-to-brake, no lost messages).

"ours": the realtime virtual-wall experiment (``launch/virtual_wall.toml``,
``clock=realtime``, logger on) in its default loop, the planner rendering each
sample's contact against the wall node's scene (device → planner → brake, two
hops); "ours-3hop": the same with ``contact=wall``, the wall node computing
the contact per sample (device → wall → planner → brake, the earlier loop);
"ours-paper" (``--loops planner,paper``): the default loop with the planner as the paper writes it
(``rendering=paper``, Eqs. 3-4 on each sample; the default ``rendering=smooth`` is what "ours" runs), what
the smooth rendering's per-tick work costs the loop;
"ours-viz" (``--loops planner,viz``): the default loop with ``viz=foxglove``
and a Foxglove WebSocket client subscribed to every channel, reading all it
is sent (what a watched live view costs the loop); "ours-viz-every"
(``viz-every``) the same with the bridge reading every message of the 1 kHz
topics instead of the publishers' sampled feed (``viz_sampled=false``).
Each is started with ``phd launch`` in a fresh run
directory for ``--seconds`` of simulated time, then read back from its
``log.mcap``. Rates other than the default of its ``rate_hz`` argument (the
graph's rate, ``[launch] rate_hz``) run a copy of ``virtual_wall.toml`` written
into the temp directory at run time with that default changed (everything else
is read from the real file, so the two cannot drift apart).

"raw": what one would write without our runtime, with the same processes and
wiring: a source (the device) ticking at the same rate on absolute deadlines
(poll to 1 ms before the deadline, then sleep; late deadlines skipped on the
grid, like our precise timer) and publishing ``joint_state`` and
``device_truth``; three relays, each binding one XPUB and connecting one SUB
like our nodes, subscribed to what our node of the same name subscribes to
(wall: joint_state; planner: joint_state, wall_contact; brake: joint_state,
brake_command), ``msgpack.unpackb`` of every message, and for the newest
trigger message of a burst a fresh stamp and ``msgpack.packb`` of a payload of
the same size as ours (the median-sized message of that topic in our first
log) carrying the source stamp; the brake relay's ``brake_drive`` goes back to
the source (the 4th hop). A recorder process subscribed to every topic stands
in for the logger: it appends the raw frames to a file, written out every
100 ms, and the benchmark decodes that file after the run. Per-tick topics
only: our 50 Hz ``brake_status`` / ``planner_diagnostics`` and the 2 Hz
heartbeats have no raw counterpart, and the raw relays compute nothing (ours
compute contact, plan and calibration: that is part of the ratio).

Sensing-to-brake latency, the same span for both: ``brake_drive.stamp_ns −
brake_drive.source_stamp_ns`` for every brake_drive whose source stamp is the
stamp of a ``joint_state``, i.e. from the moment the device stamps a sample to
the moment the brake stamps the drive computed from it: 2 hops for ours (device
→ planner → brake), 3 for ours-3hop and raw (device → wall → planner → brake);
the hop of brake_drive back to the device is not in it.
Stamps are ``time.monotonic_ns()`` (CLOCK_MONOTONIC, shared by the processes),
taken right before encoding. Per hop: wall_contact − joint_state, brake_command
− wall_contact, brake_drive − brake_command, matched by source stamp.

Tick period: statistics of ``np.diff(joint_state.stamp_ns)``; "late" counts
periods longer than 1.5 nominal periods. Lost control messages: seq gaps on
joint_state, wall_contact, brake_command and brake_drive, plus joint_states
that never produced a brake_drive (dropped by a latest-value port somewhere
down the chain), not counting those after the last answered one (in flight
when the device stopped the run).

"ours-composed" (``--loops composed``): the default loop with ``compose=loop``, the device, wall, planner and
brake in one process (a component container, docs/launch.md), run beside "ours" and, in the same turn, the
lone sleeper of ``bench_wakeup.py`` (one SCHED_FIFO 50 process per CPU sleeping to 1 ms deadlines: the
machine's own wake-up lateness, the floor of any loop). ``--loops can-composed``: the same on ``device=can``
("ours-can-composed" beside "ours-can"; the raw chain and the sleeper as for the sim graph, and in each turn
``bench_wakeup.py --busy``'s busy FIFO process for 3 s: the CAN graph keeps both CPUs busy, and on Linux ≥ 6.12
the kernel's fair server stops FIFO work on a CPU whose normal tasks it starves for up to 50 ms a second).
Per run and pooled beside the releases: their reasons, the run's freezes (≥ 20 ms in which no node, the
device included, published a per-tick message: ``stalls.graph_freezes``) and how many of the watchdog's
turns to a release came in one or within 20 ms of its end, and for each turn the first publisher of the chain
silent for 5 ms before it (``stalls.silent_before``: device, sensing, planner, else the brake). Issue 20's
targets, each a ratio within the invocation: composed p99 ≤ 1.5× the sleeper's p99; the composed loop's CPU
(the container) ≤ 0.6× that of the chain's processes in the process graph (printed for the whole graph too);
the process loop's p99 and CPU ≤ 1.0× the raw chain's. Per run and pooled: releases without a fault
(``bench_can.releases_without_fault``) and superseded states beside the latencies and CPU.

Runs are interleaved (per rate: ours, ours-3hop, raw, ours, ...) and pooled.
Targets (issue 14; ours): 1 kHz p99 sensing-to-brake ≤ 1 ms in every run, p50 ≤
400 µs, zero seq gaps, superseded states ≤ 0.1 %, graph CPU ≤ 0.9 cores and ≤
the raw three-hop chain's; 2 kHz p99 ≤ 700 µs with ≤ 0.5 % unanswered. Nothing asserts a time: the script prints whether each target
was met. Every process it starts it stops (by pid); the temp dir is removed
unless ``--keep``.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import select
import shutil
import signal
import struct
import subprocess
import sys
import tempfile
import threading
import time
import tomllib

import msgpack
import numpy as np
import zmq

from passive_haptics.device.designs import launch_args
from passive_haptics.graph.bus import ipc_endpoint, topic_frame
from passive_haptics.records.mcaplog import LogReader
from passive_haptics.graph.launch import cpu_set
from passive_haptics.graph.runner import set_cpus, set_realtime_priority

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EXPERIMENT = os.path.join(ROOT, "launch", "virtual_wall.toml")
CONTROL = ("joint_state", "wall_contact", "brake_command", "brake_drive")
TOPICS = ("joint_state", "device_truth", "wall_contact", "brake_command", "brake_drive")
HOPS = (("device→wall", "joint_state", "wall_contact"), ("wall→planner", "wall_contact", "brake_command"),
        ("planner→brake", "brake_command", "brake_drive"))
HOPS_2 = (("device→planner", "joint_state", "brake_command"), ("planner→brake", "brake_command", "brake_drive"))
# our kinds: name -> (launch arguments, hops on the critical path)
OURS = {"ours": (["contact=planner"], HOPS_2), "ours-3hop": (["contact=wall"], HOPS),
        "ours-viz": (["contact=planner", "viz=foxglove"], HOPS_2),
        "ours-viz-every": (["contact=planner", "viz=foxglove", "viz_sampled=false"], HOPS_2),
        "ours-pinned": (["contact=planner", "loop_cpus=last"], HOPS_2),
        "ours-paper": (["contact=planner", "rendering=paper"], HOPS_2),
        "ours-composed": (["contact=planner", "compose=loop"], HOPS_2),
        "ours-can": (["contact=planner", "device=can"], HOPS_2),
        "ours-can-composed": (["contact=planner", "device=can", "compose=loop"], HOPS_2)}
LOOPS = {"planner": "ours", "wall": "ours-3hop", "viz": "ours-viz", "viz-every": "ours-viz-every", "pinned": "ours-pinned",
         "paper": "ours-paper",
         "composed": "ours-composed", "can-composed": "ours-can-composed"}
# a composed loop is run beside its graph in processes (the comparison its targets make)
COMPOSED_BESIDE = {"ours-composed": "ours", "ours-can-composed": "ours-can"}
# the processes of the chain a container holds (compose=loop): what "the loop's CPU" sums in the process graph
LOOP_NODES = {"ours": ("sim_device", "wall", "planner", "brake"), "ours-can": ("can_sensing", "wall", "planner", "brake")}
BUSY_SECONDS = 3.0  # bench_wakeup.off_cpu per turn: a CPU left to one FIFO process that never sleeps, so kept short
SLEEPER = "lone sleeper"  # bench_wakeup.py's: one SCHED_FIFO 50 process per CPU that only sleeps to 1 ms deadlines
# where the raw chain's processes run: any CPU, as our loop by default, or all on the last CPU (loop_cpus=last)
RAW_PLACEMENTS = {"any": "raw", "last": "raw-pinned"}
# The raw chain: our graph's per-tick wiring. name -> (published topic(s), subscribed topics, trigger topic)
RAW_RELAYS = {
    "wall": ("wall_contact", ("joint_state",), "joint_state"),
    "planner": ("brake_command", ("joint_state", "wall_contact"), "wall_contact"),
    "brake": ("brake_drive", ("joint_state", "brake_command"), "brake_command"),
}
RAW_PUBLISHERS = {"source": ("joint_state", "device_truth"), **{n: (r[0],) for n, r in RAW_RELAYS.items()}}
RAW_SUBSCRIBES = {"source": ("brake_drive",), **{n: r[1] for n, r in RAW_RELAYS.items()}, "recorder": TOPICS}
RECORD = struct.Struct("<BqI")  # topic index, receipt time, payload length


class CpuSampler:
    """CPU time of a set of processes (utime + stime from /proc), sampled while they run; their resident
    memory (RSS, bytes) at each sample in ``rss``."""

    def __init__(self):
        self.samples: list[tuple[int, dict]] = []
        self.rss: list[tuple[int, dict]] = []
        self.tick = os.sysconf("SC_CLK_TCK")
        self.page_bytes = os.sysconf("SC_PAGE_SIZE")

    def sample(self, pids: dict[str, int]) -> None:
        vals, rss = {}, {}
        for name, pid in pids.items():
            try:
                with open(f"/proc/{pid}/stat") as fh:
                    f = fh.read().rsplit(")", 1)[1].split()
                vals[name] = (int(f[11]) + int(f[12])) / self.tick
                rss[name] = int(f[21]) * self.page_bytes
            except (OSError, IndexError, ValueError):
                pass
        now = time.monotonic_ns()
        self.samples.append((now, vals))
        self.rss.append((now, rss))

    def watch(self, proc: subprocess.Popen, pids, timeout_s: float, period_s: float = 0.25) -> None:
        """Sample ``pids()`` until ``proc`` exits; TimeoutExpired after ``timeout_s``."""
        end = time.monotonic() + timeout_s
        while proc.poll() is None:
            if time.monotonic() > end:
                raise subprocess.TimeoutExpired(proc.args, timeout_s)
            self.sample(pids())
            time.sleep(period_s)

    def cores(self, t0_ns: int, t1_ns: int) -> dict[str, float]:
        """Per process, the fraction of one core it used between the samples inside [t0, t1]."""
        inside = [s for s in self.samples if t0_ns <= s[0] <= t1_ns]
        out = {}
        for name in {n for _, v in inside for n in v}:
            have = [(t, v[name]) for t, v in inside if name in v]
            if len(have) > 1 and have[-1][0] > have[0][0]:
                out[name] = (have[-1][1] - have[0][1]) / ((have[-1][0] - have[0][0]) / 1e9)
        return out


def cpu_window(cols: dict) -> tuple[int, int]:
    """The steady part of a run: from 0.5 s after the first joint_state to the last."""
    st = cols["joint_state"]["stamp_ns"]
    return (int(st.min()) + 500_000_000, int(st.max())) if len(st) else (0, 0)


# -- ours: the experiment through phd launch ------------------------------------------------------
def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)  # JSON string escapes are TOML basic-string escapes
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{_toml_key(k)} = {_toml_value(x)}" for k, x in v.items()) + " }" if v else "{}"
    raise TypeError(f"no TOML for {type(v).__name__}")


def _toml_key(k: str) -> str:
    return k if re.fullmatch(r"[A-Za-z0-9_-]+", k) else json.dumps(k)


def _toml_dump(data: dict) -> str:
    """Tables as [name] / [[name]] with inline values: enough for a launch file read by tomllib."""
    lines = []
    for name, table in data.items():
        for t in table if isinstance(table, list) else [table]:
            lines.append(f"[[{name}]]" if isinstance(table, list) else f"[{name}]")
            lines += [f"{_toml_key(k)} = {_toml_value(v)}" for k, v in t.items()]
            lines.append("")
    return "\n".join(lines)


def default_rate_hz() -> float:
    with open(EXPERIMENT, "rb") as fh:
        return float(tomllib.load(fh)["args"]["rate_hz"]["default"])


def experiment_file(rate_hz: float, tmp: str) -> str:
    """virtual_wall.toml itself at the device's default rate, else a copy whose rate_hz argument defaults to it."""
    if rate_hz == default_rate_hz():
        return EXPERIMENT
    with open(EXPERIMENT, "rb") as fh:
        data = tomllib.load(fh)
    for inc in data["include"]:
        inc["file"] = os.path.join(os.path.dirname(EXPERIMENT), inc["file"])
    data["args"]["rate_hz"]["default"] = float(rate_hz)  # the graph's rate ([launch] rate_hz)
    path = os.path.join(tmp, f"virtual_wall_{int(rate_hz)}Hz.toml")
    with open(path, "w") as fh:
        fh.write(f"# written by {os.path.basename(__file__)}: {EXPERIMENT} with rate_hz = {rate_hz} for the device\n\n")
        fh.write(_toml_dump(data))
    return path


def phd_command() -> list[str]:
    exe = os.path.join(os.path.dirname(sys.executable), "phd")
    return [exe] if os.path.exists(exe) else [sys.executable, "-c", "from passive_haptics.cli import main; main()"]


def run_ours(rate_hz: float, seconds: float, tmp: str, tag: str, extra: list[str] = (),
             cpu: CpuSampler | None = None) -> tuple[dict, dict, str]:
    """One experiment run (``extra``: more launch arguments); (columns of the control topics, CPU per node, log path).
    ``cpu``: the sampler to fill (its RSS samples too), else a fresh one."""
    run_dir = os.path.join(tmp, f"ours-{tag}")
    viewer = None
    if "viz=foxglove" in extra:  # the live view with a viewer watching every channel (benchmarks/bench_foxglove.py)
        from bench_foxglove import client, free_port
        port = free_port()
        extra = [*extra, f"viz_port={port}"]
        viewer_stop, viewer_counts = threading.Event(), {}
        viewer = threading.Thread(target=client, args=(port, viewer_stop, viewer_counts), daemon=True)
    cmd = phd_command() + ["launch", experiment_file(rate_hz, tmp), "clock=realtime", f"sim_duration={seconds}",
                           *extra, "--run-dir", run_dir, "--no-console", "--quiet",
                           "--no-report"]  # the post-run plots are not measured (minutes on a loaded machine)
    proc = subprocess.Popen(cmd, start_new_session=True)
    if viewer is not None:
        viewer.start()
    cpu, pids = cpu or CpuSampler(), {}

    def node_pids() -> dict:
        if not pids:
            try:
                with open(os.path.join(run_dir, "graph.json")) as fh:
                    nodes = json.load(fh)["nodes"]
                if all(n.get("pid") for n in nodes):  # a container's nodes: one process, sampled once by its name
                    pids.update({n.get("container") or n["name"]: n["pid"] for n in nodes})
            except (OSError, ValueError, KeyError):
                pass
        return pids

    try:
        cpu.watch(proc, node_pids, seconds * 4 + 60)
        rc = proc.wait()
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGINT)  # the launcher stops its nodes (and they die with it)
        rc = proc.wait(timeout=30)
        raise RuntimeError(f"phd launch did not end within {seconds * 4 + 60:.0f} s (stopped; see {run_dir}/logs)") from None
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        if viewer is not None:
            viewer_stop.set()
            viewer.join(timeout=5)
    if rc != 0:
        raise RuntimeError(f"phd launch exited with code {rc} (see {run_dir}/logs)")
    path = os.path.join(run_dir, "log.mcap")
    reader = LogReader(path)
    cols = {}
    for t in CONTROL:
        a = reader.arrays(t)
        cols[t] = {k: a[k] for k in ("stamp_ns", "seq", "source_stamp_ns")}
    return cols, cpu.cores(*cpu_window(cols)), path


def templates_from_log(path: str) -> dict:
    """Per topic, the median-sized message of our log: the raw chain sends payloads of the same size."""
    sizes: dict[str, list] = {t: [] for t in TOPICS}
    for topic, _, msg in LogReader(path).messages(TOPICS):
        sizes[topic].append((len(msgpack.packb(msg)), msg))
    out = {}
    for t, rows in sizes.items():
        rows.sort(key=lambda r: r[0])
        out[t] = dict(rows[len(rows) // 2][1])
    return out


# -- raw: the same hops with hand-driven pyzmq ---------------------------------------------------
class _Stop:
    flag = False

    @classmethod
    def install(cls) -> None:
        def on_signal(signum, frame):
            cls.flag = True
        for s in (signal.SIGINT, signal.SIGTERM):
            signal.signal(s, on_signal)


def _raw_sockets(cfg: dict, name: str):
    ctx = zmq.Context()
    pub = None
    if name in RAW_PUBLISHERS:
        pub = ctx.socket(zmq.XPUB)
        pub.setsockopt(zmq.XPUB_VERBOSE, 1)
        pub.setsockopt(zmq.SNDHWM, 10000)
        pub.setsockopt(zmq.LINGER, 200)
        pub.bind(cfg["endpoints"][name])
    sub = ctx.socket(zmq.SUB)
    sub.setsockopt(zmq.RCVHWM, 10000)
    sub.setsockopt(zmq.LINGER, 0)
    for p, topics in RAW_PUBLISHERS.items():
        if any(t in RAW_SUBSCRIBES[name] for t in topics):
            sub.connect(cfg["endpoints"][p])
    for t in RAW_SUBSCRIBES[name]:
        sub.setsockopt(zmq.SUBSCRIBE, topic_frame(t))
    if pub is not None:  # wait for every subscriber of our topics, then say so to the benchmark
        need = {t: sum(t in subs for subs in RAW_SUBSCRIBES.values()) for t in RAW_PUBLISHERS[name]}
        while any(n > 0 for n in need.values()) and not _Stop.flag:
            if pub.poll(50):
                note = pub.recv()
                topic = note[1:-1].decode()
                if note[:1] == b"\x01" and topic in need:
                    need[topic] -= 1
        sys.stdout.write("ready\n")
        sys.stdout.flush()
    return ctx, pub, sub


def _drain(sub) -> list[tuple[bytes, bytes]]:
    out = []
    while True:
        try:
            frames = sub.recv_multipart(zmq.NOBLOCK)
        except zmq.Again:
            return out
        if len(frames) == 2:
            out.append((frames[0], frames[1]))


def raw_source(cfg: dict) -> None:
    ctx, pub, sub = _raw_sockets(cfg, "source")
    sys.stdin.readline()  # "start", once every publisher has its subscribers
    js_tpl, truth_tpl = cfg["templates"]["joint_state"], cfg["templates"]["device_truth"]
    f_js, f_truth = topic_frame("joint_state"), topic_frame("device_truth")
    poller = zmq.Poller()
    poller.register(sub, zmq.POLLIN)
    period = int(round(1e9 / cfg["rate_hz"]))
    next_ns = time.monotonic_ns()
    for seq in range(cfg["ticks"]):
        while not _Stop.flag:
            rem = next_ns - time.monotonic_ns()
            if rem <= 0:
                break
            if poller.poll(max(0, rem // 1_000_000 - 1)):  # wake up to 1 ms early ...
                for _, payload in _drain(sub):
                    msgpack.unpackb(payload)  # brake_drive: the device would hold the newest until its tick
            else:
                rem = next_ns - time.monotonic_ns()
                if 0 < rem < 2_000_000:
                    time.sleep(rem / 1e9)  # ... then sleep the rest
        if _Stop.flag:
            break
        now = time.monotonic_ns()
        next_ns += ((now - next_ns) // period + 1) * period  # late deadlines skipped, never bursts
        js = dict(js_tpl, seq=seq, stamp_ns=now, source_stamp_ns=now)
        pub.send(f_js, zmq.SNDMORE)
        pub.send(msgpack.packb(js))
        truth = dict(truth_tpl, seq=seq, source_stamp_ns=now, stamp_ns=time.monotonic_ns())
        pub.send(f_truth, zmq.SNDMORE)
        pub.send(msgpack.packb(truth))
    time.sleep(0.05)
    pub.close()
    sub.close()
    ctx.term()


def raw_relay(cfg: dict, name: str) -> None:
    out_topic, _, trigger = RAW_RELAYS[name]
    tpl, frame, trig = cfg["templates"][out_topic], topic_frame(out_topic), topic_frame(trigger)
    ctx, pub, sub = _raw_sockets(cfg, name)
    poller = zmq.Poller()
    poller.register(sub, zmq.POLLIN)
    seq = 0
    while not _Stop.flag:
        if not poller.poll(50):
            continue
        newest = None
        for head, payload in _drain(sub):
            msg = msgpack.unpackb(payload)
            if head == trig:
                newest = msg  # latest value: only the newest of a burst is acted on
        if newest is not None:
            out = dict(tpl, seq=seq, source_stamp_ns=newest["source_stamp_ns"], stamp_ns=time.monotonic_ns())
            pub.send(frame, zmq.SNDMORE)
            pub.send(msgpack.packb(out))
            seq += 1
    pub.close()
    sub.close()
    ctx.term()


def raw_recorder(cfg: dict) -> None:
    ctx, _, sub = _raw_sockets(cfg, "recorder")
    index = {topic_frame(t): i for i, t in enumerate(TOPICS)}
    buf = bytearray()
    next_flush = time.monotonic_ns() + 100_000_000
    with open(cfg["record"], "wb") as fh:
        while not _Stop.flag:
            timeout = max(0, (next_flush - time.monotonic_ns()) // 1_000_000)
            if sub.poll(min(timeout, 50)):
                for head, payload in _drain(sub):
                    buf += RECORD.pack(index[head], time.monotonic_ns(), len(payload))
                    buf += payload
            if time.monotonic_ns() >= next_flush:
                fh.write(buf)
                fh.flush()
                buf.clear()
                next_flush += 100_000_000
        fh.write(buf)
    sub.close()
    ctx.term()


def read_record(path: str) -> dict:
    rows: dict[str, list] = {t: [] for t in TOPICS}
    with open(path, "rb") as fh:
        data = fh.read()
    off = 0
    while off + RECORD.size <= len(data):
        i, _, n = RECORD.unpack_from(data, off)
        off += RECORD.size
        m = msgpack.unpackb(data[off:off + n])
        off += n
        rows[TOPICS[i]].append((m["stamp_ns"], m["seq"], m["source_stamp_ns"]))
    return {t: {k: np.array([r[j] for r in rows[t]], dtype=np.int64) for j, k in enumerate(("stamp_ns", "seq", "source_stamp_ns"))}
            for t in CONTROL}


def run_raw(rate_hz: float, seconds: float, templates: dict, tmp: str, tag: str, placement: str = "any") -> tuple[dict, dict]:
    """One run of the raw chain (``placement``: "any" CPU, or "last": every process on the last CPU, as loop_cpus=last);
    (columns of the control topics, CPU per process)."""
    d = os.path.join(tmp, f"raw-{placement}-{tag}")
    os.makedirs(d)
    cpus = list(cpu_set("last" if placement == "last" else "", "bench_loop", "--raw"))
    cfg = {"endpoints": {n: ipc_endpoint(d, n) for n in RAW_PUBLISHERS}, "templates": templates, "rate_hz": rate_hz,
           "ticks": int(round(seconds * rate_hz)) + 1, "record": os.path.join(d, "record.bin"), "cpus": cpus}
    cfg_path = os.path.join(d, "config.msgpack")
    with open(cfg_path, "wb") as fh:
        fh.write(msgpack.packb(cfg))
    procs: dict[str, subprocess.Popen] = {}
    try:
        for name in ("recorder", *RAW_RELAYS, "source"):
            procs[name] = subprocess.Popen([sys.executable, os.path.abspath(__file__), "--role", name, "--config", cfg_path],
                                           stdin=subprocess.PIPE if name == "source" else subprocess.DEVNULL,
                                           stdout=subprocess.PIPE if name in RAW_PUBLISHERS else subprocess.DEVNULL)
        deadline = time.monotonic() + 30
        for name in RAW_PUBLISHERS:
            out = procs[name].stdout
            if not select.select([out], [], [], max(0.0, deadline - time.monotonic()))[0] or out.readline() != b"ready\n":
                raise RuntimeError(f"raw chain: {name} never had its subscribers")
        procs["source"].stdin.write(b"start\n")
        procs["source"].stdin.flush()
        cpu = CpuSampler()
        cpu.watch(procs["source"], lambda: {n: p.pid for n, p in procs.items()}, seconds * 4 + 30)
        time.sleep(0.2)  # the last samples through the chain and into the recorder
    finally:
        for p in procs.values():  # every process we started, stopped by its pid
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for p in procs.values():
            try:
                p.wait(timeout=5)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
    cols = read_record(cfg["record"])
    return cols, cpu.cores(*cpu_window(cols))


# -- figures -------------------------------------------------------------------------------------
def _pct(x_us: np.ndarray) -> dict:
    if not len(x_us):
        return {"n": 0, "p50_us": float("nan"), "p99_us": float("nan"), "max_us": float("nan")}
    p50, p99 = np.percentile(x_us, [50, 99])
    return {"n": int(len(x_us)), "p50_us": float(p50), "p99_us": float(p99), "max_us": float(x_us.max())}


def analyse(cols: dict, cpu: dict, rate_hz: float, hops: tuple = HOPS) -> dict:
    """Latency, per-hop times, tick period and losses of one run, from the stamps of the control topics."""
    js, bd = cols["joint_state"], cols["brake_drive"]
    states = np.sort(js["stamp_ns"])
    answered = np.isin(bd["source_stamp_ns"], states)
    lat_ns = bd["stamp_ns"][answered] - bd["source_stamp_ns"][answered]
    hop_ns = {}
    for label, a, b in hops:
        sa = dict(zip(cols[a]["source_stamp_ns"].tolist(), cols[a]["stamp_ns"].tolist()))
        diffs = [s - sa[src] for src, s in zip(cols[b]["source_stamp_ns"].tolist(), cols[b]["stamp_ns"].tolist()) if src in sa]
        hop_ns[label] = np.array(diffs, dtype=np.int64)
    period_ns = np.diff(js["stamp_ns"])
    gaps = {}
    for t in CONTROL:
        seq = np.unique(cols[t]["seq"])
        gaps[t] = int(seq[-1] - seq[0] + 1 - len(seq)) if len(seq) else 0
    done = np.isin(states, bd["source_stamp_ns"])
    last = int(np.flatnonzero(done)[-1]) if done.any() else -1
    unanswered = int(np.count_nonzero(~done[: last + 1]))
    # where the unanswered ones stopped: no wall_contact, no brake_command, or no brake_drive
    stopped = {}
    have = states[: last + 1]
    for t in [b for _, _, b in hops]:
        reached = np.isin(have, cols[t]["source_stamp_ns"])
        stopped[t] = int(np.count_nonzero(~reached))
        have = have[reached]
    lat_p = _pct(lat_ns / 1e3)
    return {"cpu": cpu, "lat_ns": lat_ns, "lat_p99_us": lat_p["p99_us"], "lat_p50_us": lat_p["p50_us"], "hops_ns": hop_ns, "period_ns": period_ns, "rate_hz": rate_hz, "ticks": int(len(states)),
            "seq_gaps": gaps, "unanswered": unanswered, "unanswered_at": stopped, "in_flight_at_stop": int(len(states) - 1 - last)}


def releases_of(log: str) -> dict:
    """Releases without a fault in a run's log (bench_can.releases_without_fault: the watchdog turning released
    while the device samples, no brake fault behind it, and the drivers' own command timeouts): their total, by
    reason, and beside them the run's freezes (stalls.graph_freezes: ≥ 20 ms without any per-tick message, the
    device's included) and how many of the watchdog's turns came in one or within 20 ms of its end."""
    from bench_can import release_events, releases_without_fault  # bench_can imports this module
    from stalls import graph_freezes, releases_in_freezes, silent_before
    reader = LogReader(log)
    by_reason = releases_without_fault(log)
    events = release_events(reader)
    stamps = {t: np.sort(reader.arrays(t)["stamp_ns"]) for t in (*CONTROL, "device_truth")}
    freezes = graph_freezes(np.concatenate(list(stamps.values())))
    return {"total": int(sum(by_reason.values())), "by_reason": by_reason, "watchdog_turns": len(events),
            "silent_before": silent_before(events, stamps), "freezes_ns": freezes,
            "in_freeze": releases_in_freezes(events, freezes)}


def loop_cores(kind: str, cpu: dict) -> float:
    """The CPU of the control chain: the container (compose=loop), or the chain's node processes."""
    if "loop" in cpu:
        return float(cpu["loop"])
    base = COMPOSED_BESIDE.get(kind, kind)
    return float(sum(cpu.get(n, 0.0) for n in LOOP_NODES.get(base, ())))


def pool(runs: list[dict]) -> dict:
    """The runs of one kind at one rate, pooled: every sample of every run."""
    rate = runs[0]["rate_hz"]
    period = np.concatenate([r["period_ns"] for r in runs]) / 1e3
    nominal_us = 1e6 / rate
    gaps = {t: sum(r["seq_gaps"][t] for r in runs) for t in CONTROL}
    return {
        "runs": len(runs), "ticks": sum(r["ticks"] for r in runs),
        "sensing_to_brake": _pct(np.concatenate([r["lat_ns"] for r in runs]) / 1e3),
        "hops": {h: _pct(np.concatenate([r["hops_ns"][h] for r in runs]) / 1e3) for h in runs[0]["hops_ns"]},
        "per_run_p99_us": [r["lat_p99_us"] for r in runs], "per_run_p50_us": [r["lat_p50_us"] for r in runs],
        "tick_period": {"nominal_us": nominal_us, "mean_us": float(period.mean()), "std_us": float(period.std()),
                        "p99_us": float(np.percentile(period, 99)), "max_us": float(period.max()),
                        "late_gt_1.5T": int(np.count_nonzero(period > 1.5 * nominal_us))},
        "seq_gaps": gaps, "unanswered_joint_states": sum(r["unanswered"] for r in runs),
        "unanswered_stopped_before": {t: sum(r["unanswered_at"][t] for r in runs) for t in runs[0]["unanswered_at"]},
        "in_flight_at_stop": sum(r["in_flight_at_stop"] for r in runs),
        "lost_control_messages": sum(gaps.values()) + sum(r["unanswered"] for r in runs),
        "cpu_cores": {n: float(np.mean([r["cpu"].get(n, np.nan) for r in runs])) for n in runs[0]["cpu"]},
        "per_run_cpu_total": [float(sum(r["cpu"].values())) for r in runs],
        "per_run_superseded": [r["unanswered"] for r in runs],
        "per_run_releases": [r.get("releases") for r in runs],
        "releases_without_fault": sum(r.get("releases") or 0 for r in runs),
        **pool_releases(runs),
        "loop_cores": float(np.mean([r.get("loop_cores", np.nan) for r in runs])),
    }


def pool_releases(runs: list[dict]) -> dict:
    """The releases' reasons and the freezes behind them, pooled over runs (``releases_of``); {} for the raw chain."""
    rel = [r["release_detail"] for r in runs if "release_detail" in r]
    if not rel:
        return {}
    freezes = [r["freezes_ns"] for r in rel]
    lengths = np.concatenate([f[:, 1] for f in freezes]) / 1e6
    spacing = np.concatenate([np.diff(f[:, 0]) for f in freezes]) / 1e9
    reasons = sorted({k for r in rel for k in r["by_reason"]})
    silent = sorted({k for r in rel for k in r["silent_before"]})
    return {"releases_by_reason": {k: sum(r["by_reason"].get(k, 0) for r in rel) for k in reasons},
            "watchdog_turns_by_silent_node": {k: sum(r["silent_before"].get(k, 0) for r in rel) for k in silent},
            "watchdog_turns": sum(r["watchdog_turns"] for r in rel),
            "watchdog_turns_in_freeze": sum(r["in_freeze"] for r in rel),
            "freezes": {"n": int(len(lengths)), "per_run": [int(len(f)) for f in freezes],
                        **stretches(lengths, spacing)}}


def stretches(lengths_ms: np.ndarray, spacing_s: np.ndarray) -> dict:
    """Median and longest of some stretches (ms) and the median time between them (s); NaN where there are none."""
    nan = float("nan")
    return {"median_ms": float(np.median(lengths_ms)) if len(lengths_ms) else nan,
            "max_ms": float(np.max(lengths_ms)) if len(lengths_ms) else nan,
            "median_spacing_s": float(np.median(spacing_s)) if len(spacing_s) else nan}


def pool_busy(runs: list[dict]) -> dict:
    """bench_wakeup.off_cpu's runs pooled: the busy FIFO process's stretches off its CPU, those as long as a
    freeze (stalls.FREEZE_NS) apart."""
    from stalls import FREEZE_NS  # stalls imports this module
    gaps = [g for r in runs for g in r["gaps"]]
    long = np.array([b for _, b in gaps if b * 1e6 >= FREEZE_NS])
    spacing = np.concatenate([np.diff([a for a, b in r["gaps"] if b * 1e6 >= FREEZE_NS]) for r in runs])
    seconds = sum(r["seconds"] for r in runs)
    return {"runs": len(runs), "seconds": seconds, "cpu": runs[0]["cpu"], "policy": runs[0]["policy"],
            "lost_share": sum(b for _, b in gaps) / (seconds * 1e3), "long_ms": FREEZE_NS / 1e6, "long_gaps": int(len(long)),
            "long_gaps_per_s": len(long) / seconds, **stretches(long, spacing)}


def pool_sleeper(runs: list[np.ndarray]) -> dict:
    """The lone sleeper's runs pooled: how late each wake-up was, every CPU (µs), p50 / p99 per run and pooled."""
    per = [_pct(r) for r in runs]
    return {"runs": len(runs), "wake_up_late": _pct(np.concatenate(runs)),
            "per_run_p50_us": [p["p50_us"] for p in per], "per_run_p99_us": [p["p99_us"] for p in per]}


def composed_targets(table: dict, sleeper: dict | None) -> list[dict]:
    """Issue 20's: the composed loop against the lone sleeper and its own graph in processes, the process loop
    against the raw chain; each a ratio of figures of the same invocation."""
    out = []
    row = table.get("1000")
    if row is None or sleeper is None:
        return out
    wake = sleeper["wake_up_late"]["p99_us"]
    for composed, beside in COMPOSED_BESIDE.items():
        if composed not in row or beside not in row:
            continue
        c, p = row[composed], row[beside]
        p99 = c["sensing_to_brake"]["p99_us"]
        out.append({"target": f"1 kHz {composed}: p99 ≤ 1.5× the lone sleeper's", "value": f"{p99 / wake:.2f}×",
                    "met": p99 <= 1.5 * wake, "note": f"{p99:.0f} µs against {wake:.0f} µs"})
        cc, pc = c["loop_cores"], p["loop_cores"]
        out.append({"target": f"1 kHz {composed}: loop CPU ≤ 0.6× {beside}'s", "value": f"{cc / pc:.2f}×",
                    "met": cc <= 0.6 * pc, "note": f"{cc:.2f} against {pc:.2f} cores (the chain's processes)"})
        gc, gp = sum(c["cpu_cores"].values()), sum(p["cpu_cores"].values())
        out.append({"target": f"1 kHz {composed}: graph CPU ≤ 0.6× {beside}'s", "value": f"{gc / gp:.2f}×",
                    "met": gc <= 0.6 * gp, "note": f"{gc:.2f} against {gp:.2f} cores (every process of the run)"})
    if "ours" in row and "raw" in row:
        o, w = row["ours"], row["raw"]
        r99 = o["sensing_to_brake"]["p99_us"] / w["sensing_to_brake"]["p99_us"]
        rcpu = sum(o["cpu_cores"].values()) / sum(w["cpu_cores"].values())
        out += [{"target": "1 kHz ours: p99 ≤ 1.0× the raw chain's", "value": f"{r99:.2f}×", "met": r99 <= 1.0},
                {"target": "1 kHz ours: CPU ≤ 1.0× the raw chain's", "value": f"{rcpu:.2f}×", "met": rcpu <= 1.0}]
    return out


def targets(table: dict) -> list[dict]:
    """Issue 14's targets, for our default loop ("ours"), and issue 12's for the live view beside it."""
    out = []
    row = table.get("1000")
    if row is not None and "ours" in row:
        ours = row["ours"]
        worst = max(ours["per_run_p99_us"])
        p50 = ours["sensing_to_brake"]["p50_us"]
        # Lost = gone in transport (a seq gap). A joint_state left unanswered because a node took the
        # newer sample of a burst (the latest-value rule of the node base) is superseded, by design.
        gaps, superseded = sum(ours["seq_gaps"].values()), ours["unanswered_joint_states"]
        frac = superseded / max(1, ours["ticks"])
        cpu = sum(ours["cpu_cores"].values())
        raw_cpu = sum(row["raw"]["cpu_cores"].values()) if "raw" in row else float("nan")
        out += [
            {"target": "1 kHz: p99 ≤ 1000 µs in every run", "value": f"{worst:.0f} µs", "met": worst <= 1000.0,
             "note": "per run: " + ", ".join(f"{v:.0f}" for v in ours["per_run_p99_us"])},
            {"target": "1 kHz: p50 ≤ 400 µs", "value": f"{p50:.0f} µs", "met": p50 <= 400.0},
            {"target": "1 kHz: zero seq gaps", "value": str(gaps), "met": gaps == 0},
            {"target": "1 kHz: superseded ≤ 0.1 %", "value": f"{100 * frac:.3f} %", "met": frac <= 0.001,
             "note": f"{superseded} of {ours['ticks']} states"},
            {"target": "1 kHz: graph CPU ≤ 0.9 cores", "value": f"{cpu:.2f}", "met": cpu <= 0.9},
            {"target": "1 kHz: graph CPU ≤ raw three-hop chain's", "value": f"{cpu / raw_cpu:.2f}×", "met": cpu <= raw_cpu,
             "note": f"raw {raw_cpu:.2f} cores"},
        ]
        for viz in ("ours-viz", "ours-viz-every"):
            if viz not in row:
                continue
            # issue 12: a watched live view leaves the loop's latency within the run-to-run spread of the loop
            # without it (pooled p50 and p99 between the lowest and highest single run's), the bridge ≤ 10 % of a core
            view = row[viz]
            for q in ("p50", "p99"):
                lo, hi = min(ours[f"per_run_{q}_us"]), max(ours[f"per_run_{q}_us"])
                v = view["sensing_to_brake"][f"{q}_us"]
                out.append({"target": f"1 kHz {viz}: {q} within ours' run-to-run spread", "value": f"{v:.0f} µs",
                            "met": v <= hi, "note": f"ours per run {lo:.0f}–{hi:.0f}"})
            bridge = view["cpu_cores"].get("foxglove_bridge", float("nan"))
            out.append({"target": f"1 kHz {viz}: bridge ≤ 10 % of a core", "value": f"{100 * bridge:.1f} %",
                        "met": bridge <= 0.10})
    row = table.get("2000")
    if row is not None and "ours" in row:
        ours = row["ours"]
        p99 = ours["sensing_to_brake"]["p99_us"]
        frac = ours["unanswered_joint_states"] / max(1, ours["ticks"])
        out += [
            {"target": "2 kHz: p99 ≤ 700 µs", "value": f"{p99:.0f} µs", "met": p99 <= 700.0},
            {"target": "2 kHz: unanswered ≤ 0.5 %", "value": f"{100 * frac:.2f} %", "met": frac <= 0.005,
             "note": f"{ours['unanswered_joint_states']} of {ours['ticks']} states"},
        ]
    return out


def design_targets(spec: str, ours: dict) -> list[dict]:
    """The 2-link's 1 kHz targets for another design (there is no raw chain to compare it with)."""
    p99 = ours["sensing_to_brake"].get("p99_us", float("inf"))
    gaps = sum(ours["seq_gaps"].values())
    return [{"target": f"1 kHz {spec}: p99 sensing-to-brake ≤ 1000 µs", "value": f"{p99:.0f} µs", "met": p99 <= 1000.0},
            {"target": f"1 kHz {spec}: zero lost control messages", "value": str(gaps), "met": gaps == 0}]


def print_table(table: dict, seconds: float, repeat: int, tgts: list[dict], sleeper: dict | None = None,
                busy: dict | None = None) -> None:
    print(f"virtual wall, realtime clock, logger on: {seconds:g} s simulated per run, {repeat} run(s) per rate and kind, "
          "ours and raw interleaved")
    print("sensing-to-brake = brake_drive stamp − its joint_state's stamp: ours device → planner → brake (2 hops); "
          "ours-3hop and raw device → wall → planner → brake (3 hops)")
    for rate, row in table.items():
        print(f"\n{rate} Hz")
        print(f"  {'':<12} {'sensing-to-brake µs':^30} | {'tick period µs':^40} | lost")
        print(f"  {'':<16} {'n':>6} {'p50':>7} {'p99':>7} {'max':>8} | {'mean':>7} {'std':>7} {'p99':>7} {'max':>8} {'>1.5T':>7} |"
              f" {'total':>5}  (seq gaps, unanswered; in flight at stop)")
        kinds = [k for k in (*OURS, *RAW_PLACEMENTS.values()) if k in row]
        for kind in kinds:
            s, p = row[kind]["sensing_to_brake"], row[kind]["tick_period"]
            r = row[kind]
            print(f"  {kind:<18} {s['n']:>6} {s['p50_us']:7.0f} {s['p99_us']:7.0f} {s['max_us']:8.0f} | {p['mean_us']:7.1f} "
                  f"{p['std_us']:7.1f} {p['p99_us']:7.0f} {p['max_us']:8.0f} {p['late_gt_1.5T']:>7} | "
                  f"{r['lost_control_messages']:>5}  ({sum(r['seq_gaps'].values())}, {r['unanswered_joint_states']}; "
                  f"{r['in_flight_at_stop']})")
        if "ratio_p50" in row:
            print(f"  ours/raw: p50 {row['ratio_p50']:.2f}×, p99 {row['ratio_p99']:.2f}×")
        if sleeper is not None and rate == "1000":
            w = sleeper["wake_up_late"]
            print(f"  {SLEEPER}: wake-up lateness p50 {w['p50_us']:.0f} µs, p99 {w['p99_us']:.0f} µs, max {w['max_us']:.0f} µs "
                  f"(n = {w['n']}); per run p50 / p99 µs: " + ", ".join(
                      f"{a:.0f} / {b:.0f}" for a, b in zip(sleeper["per_run_p50_us"], sleeper["per_run_p99_us"])))
        if busy is not None and rate == "1000":
            print(f"  busy FIFO process ({busy['policy']} on cpu{busy['cpu']} that never sleeps, a nice-19 task waiting "
                  f"beside it, {busy['seconds']:g} s): off its CPU {100 * busy['lost_share']:.2f} % of the time; "
                  f"{busy['long_gaps']} stretches ≥ {busy['long_ms']:g} ms ({busy['long_gaps_per_s']:.2f} a second), "
                  f"median {busy['median_ms']:.1f} ms, max {busy['max_ms']:.1f} ms, {busy['median_spacing_s']:.2f} s apart")
        print("  per run: p50 / p99 µs, superseded states, releases without a fault, CPU cores (graph; loop):")
        for kind in kinds:
            r = row[kind]
            if "per_run_superseded" in r and kind in OURS:
                print(f"    {kind:<18} " + "; ".join(
                    f"{a:.0f} / {b:.0f}, {s}, {rel}, {c:.2f}" for a, b, s, rel, c in zip(
                        r["per_run_p50_us"], r["per_run_p99_us"], r["per_run_superseded"], r["per_run_releases"],
                        r["per_run_cpu_total"])) + f"  (loop {r['loop_cores']:.2f}; releases pooled {r['releases_without_fault']})")
        print("  releases without a fault by reason; freezes (≥ 20 ms without any per-tick message, the device's own "
              "included: stalls.graph_freezes); the watchdog's turns during a freeze or ≤ 20 ms after it:")
        for kind in kinds:
            r = row[kind]
            if "freezes" in r:
                f = r["freezes"]
                print(f"    {kind:<18} " + (", ".join(f"{k} {n}" for k, n in r["releases_by_reason"].items()) or "none")
                      + f"; freezes {f['n']} (per run {', '.join(map(str, f['per_run']))}; median {f['median_ms']:.1f} ms, "
                      f"max {f['max_ms']:.1f} ms, {f['median_spacing_s']:.2f} s apart); watchdog turns in a freeze "
                      f"{r['watchdog_turns_in_freeze']} of {r['watchdog_turns']}")
                print(f"    {'':<18} the watchdog's turns by reason and the first node of the chain silent ≥ 5 ms before "
                      "it: " + (", ".join(f"{k} {n}" for k, n in r["watchdog_turns_by_silent_node"].items()) or "none"))
        for viz in ("ours-viz", "ours-viz-every"):
            if "ours" in row and viz in row:
                a, b = row["ours"], row[viz]
                print(f"  the live view's cost ({viz} − ours): p50 {b['sensing_to_brake']['p50_us'] - a['sensing_to_brake']['p50_us']:+.0f} µs, "
                      f"p99 {b['sensing_to_brake']['p99_us'] - a['sensing_to_brake']['p99_us']:+.0f} µs; the bridge itself "
                      f"{100 * b['cpu_cores'].get('foxglove_bridge', 0):.1f} % of a core, the graph "
                      f"{sum(b['cpu_cores'].values()) - sum(a['cpu_cores'].values()):+.2f} cores")
        for kind in kinds:
            if kind in OURS and "per_run_p99_us" in row[kind]:
                print(f"  {kind}, p99 per run µs: " + ", ".join(f"{v:.0f}" for v in row[kind]["per_run_p99_us"]))
        print("  per hop, p50 / p99 µs (stamp of a hop's output − stamp of its input, same source):")
        for kind in kinds:
            print(f"    {kind:<18} " + "   ".join(f"{h} {v['p50_us']:5.0f} / {v['p99_us']:5.0f}" for h, v in row[kind]["hops"].items()))
        print("  CPU, % of one core, steady state:")
        for kind in kinds:
            c = row[kind]["cpu_cores"]
            print(f"    {kind:<18} " + ", ".join(f"{n} {v * 100:.0f}" for n, v in sorted(c.items())) + f"  (total {sum(c.values()) * 100:.0f})")
        un = row["ours"]["unanswered_stopped_before"] if "ours" in row else {}
        if un and row["ours"]["unanswered_joint_states"]:
            print("  ours, unanswered joint_states got no " + ", ".join(f"{t} {n}" for t, n in un.items()))
    if tgts:
        print("\ntargets")
        for t in tgts:
            print(f"  {t['target']:<46} {t['value']:>10}   {'met' if t['met'] else 'NOT MET'}"
                  + (f"   ({t['note']})" if t.get("note") else ""))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--role", default="main", help=argparse.SUPPRESS)
    ap.add_argument("--config", help=argparse.SUPPRESS)
    ap.add_argument("--seconds", type=float, default=5.0, help="simulated seconds per run (default 5)")
    ap.add_argument("--rates", default="1000,2000", help="loop rates in Hz, comma-separated (default 1000,2000)")
    ap.add_argument("--repeat", type=int, default=1, help="runs of each kind per rate, interleaved ours, raw, ours, ...")
    ap.add_argument("--loops", default="planner,wall", help="our loops to run: planner (two hops, the default loop), "
                    "wall (the three-hop loop, contact=wall), viz (the default loop with the Foxglove bridge and a "
                    "viewer subscribed to every channel), viz-every (the same, the bridge reading every 1 kHz message rather than the sampled feed), pinned (the default loop on the last CPU, loop_cpus=last); "
                    "paper (the default loop with rendering=paper: the planner's Eqs. 3-4 on each sample); "
                    "composed (compose=loop: the chain in one container, run beside the default loop in processes and "
                    "bench_wakeup's lone sleeper), can-composed (the same on device=can, beside device=can in processes); "
                    "comma-separated (default planner,wall)")
    ap.add_argument("--raw", default="any", help="where the raw chain runs: any (any CPU, as our loop by default: the "
                    "chain compared with ours), last (every process on the last CPU, as loop_cpus=last puts ours: "
                    "raw-pinned); comma-separated for both (default any)")
    ap.add_argument("--json", action="store_true", help="print the figures as JSON")
    ap.add_argument("--keep", action="store_true", help="keep the temp dir (run dirs, logs, raw records)")
    ap.add_argument("--designs", default="3link,cvt:2", help="designs run beside the 2-link at 1 kHz, ours only, in the same "
                    "run (cvt:K for the tendon arm at ratio K; docs/designs.md); '' for none")
    args = ap.parse_args()
    bad = [p for p in args.raw.split(",") if p not in RAW_PLACEMENTS]
    if bad:
        ap.error(f"--raw: expected last and/or any, got {','.join(bad)}")
    if args.role != "main":
        with open(args.config, "rb") as fh:
            cfg = msgpack.unpackb(fh.read())
        _Stop.install()
        set_cpus(cfg.get("cpus", ()))  # like the launcher's realtime_cpus: before zmq starts its threads
        if args.role != "recorder":
            # the same scheduling as our control nodes (launch files: realtime_priority = 50), like for like
            set_realtime_priority(50)
        if args.role == "source":
            return raw_source(cfg)
        if args.role == "recorder":
            return raw_recorder(cfg)
        return raw_relay(cfg, args.role)
    rates = [float(r) for r in args.rates.split(",") if r.strip()]
    kinds = [LOOPS[x.strip()] for x in args.loops.split(",") if x.strip()]
    for composed, beside in COMPOSED_BESIDE.items():  # each composed loop beside its graph in processes
        if composed in kinds and beside not in kinds:
            kinds.insert(kinds.index(composed), beside)
    sleeper_runs: list[np.ndarray] = []
    busy_runs: list[dict] = []
    tmp = tempfile.mkdtemp(prefix="phd-bench-loop-")
    runs: dict[tuple, list] = {}
    templates = None
    t0 = time.monotonic()
    try:
        for rate in rates:
            for r in range(args.repeat):
                tag = f"{int(rate)}-{r}"
                for kind in kinds:
                    extra, hops = OURS[kind]
                    cols, cpu, log = run_ours(rate, args.seconds, tmp, f"{kind}-{tag}", extra)
                    one = analyse(cols, cpu, rate, hops)
                    one["release_detail"] = releases_of(log)
                    one["releases"], one["loop_cores"] = one["release_detail"]["total"], loop_cores(kind, cpu)
                    runs.setdefault((rate, kind), []).append(one)
                    if kind in ("ours", "ours-3hop"):  # the raw chain's payloads: a sim graph's messages
                        templates = templates or templates_from_log(log)
                for placement in args.raw.split(",") if templates is not None else ():
                    try:
                        cols, cpu = run_raw(rate, args.seconds, templates, tmp, tag, placement)
                    except RuntimeError as exc:  # a loaded machine: said, and the turn goes on without it
                        print(f"bench_loop: raw chain, turn {tag}: {exc}", file=sys.stderr)
                        continue
                    runs.setdefault((rate, RAW_PLACEMENTS[placement]), []).append(analyse(cols, cpu, rate))
                if rate == 1000.0 and any(k in COMPOSED_BESIDE for k in kinds):  # bench_wakeup.py's, in the same turn
                    from bench_wakeup import lateness  # it imports stalls, which imports this module
                    sleeper_runs.append(np.concatenate([late for _, _, late in lateness(args.seconds)]))
                    if "ours-can-composed" in kinds:  # the CAN graph keeps the CPUs busy: the floor of busy FIFO work
                        from bench_wakeup import off_cpu
                        busy_runs.append(off_cpu(min(args.seconds, BUSY_SECONDS)))
                for spec in [s for s in args.designs.split(",") if s.strip()] if rate == 1000.0 else []:
                    cols, cpu, _ = run_ours(rate, args.seconds, tmp, f"{tag}-{spec.replace(':', '_k')}", launch_args(spec))
                    runs.setdefault((rate, spec), []).append(analyse(cols, cpu, rate))
    finally:
        if args.keep:
            print(f"kept {tmp}", file=sys.stderr)
        else:
            shutil.rmtree(tmp, ignore_errors=True)
    table: dict[str, dict] = {}
    designs: dict[str, dict] = {}  # the other designs at 1 kHz, ours only
    for (rate, kind), rs in runs.items():
        if kind in OURS or kind in RAW_PLACEMENTS.values():
            table.setdefault(f"{rate:g}", {})[kind] = pool(rs)
        else:
            designs[kind] = pool(rs)
    for row in table.values():
        raw = row.get("raw") or row.get("raw-pinned")
        if raw is None:
            continue
        o, w = row[kinds[0]]["sensing_to_brake"], raw["sensing_to_brake"]
        row["ratio_p50"] = o["p50_us"] / w["p50_us"]
        row["ratio_p99"] = o["p99_us"] / w["p99_us"]
    sleeper = pool_sleeper(sleeper_runs) if sleeper_runs else None
    busy = pool_busy(busy_runs) if busy_runs else None
    tgts = targets(table) + composed_targets(table, sleeper)
    for spec, d in designs.items():
        tgts += design_targets(spec, d)
    if args.json:
        sizes = {t: len(msgpack.packb(m)) for t, m in (templates or {}).items()}
        print(json.dumps({"seconds": args.seconds, "repeat": args.repeat, "payload_bytes": sizes, "rates": table,
                          "lone_sleeper_1000Hz": sleeper, "busy_fifo_1000Hz": busy,
                          "designs_1000Hz": designs, "targets": tgts, "wall_time_s": time.monotonic() - t0}, indent=1))
        return
    if designs:
        print("designs at 1000 Hz (ours; the 2-link is 'ours' above):")
        for spec, d in designs.items():
            s, p = d["sensing_to_brake"], d["tick_period"]
            print(f"  {spec:<7} sensing-to-brake p50 {s['p50_us']:.0f} µs, p99 {s['p99_us']:.0f} µs; tick period mean "
                  f"{p['mean_us']:.1f} µs, p99 {p['p99_us']:.0f} µs; lost {d['lost_control_messages']}")
        print()
    print_table(table, args.seconds, args.repeat, tgts, sleeper, busy)
    print(f"\n(wall time {time.monotonic() - t0:.0f} s)")


if __name__ == "__main__":
    main()
