"""One hop through our bus versus raw pyzmq, same sockets and payload size, in one run.

    python benchmarks/bench_bus.py [--n-paced 5000] [--n-burst 50000] [--transport ipc|tcp] [--json]

"ours": a Publisher (header stamping, schema check, msgpack) in this process,
a real Node (poll loop, decode, validation, dispatch to on_joint_state) in a
second process. "raw": the same XPUB/SUB sockets driven by hand with pyzmq,
sending the same msgpack JointState map (msgpack.packb with a fresh stamp),
the receiver doing poll + recv_multipart + msgpack.unpackb: what one would
write without our runtime; the target baseline. "bytes": as raw but pre-built
bytes of the same size with the stamp in the first 8 bytes, no msgpack: the
floor. One-way latency = receive time − send stamp (CLOCK_MONOTONIC is shared
by the processes of one host). Paced: 1 kHz on absolute deadlines. Burst:
back to back; throughput = messages / receive span.
"""

from __future__ import annotations

import argparse
import json
import os
import struct
import subprocess
import sys
import tempfile
import time

import msgpack
import numpy as np
import zmq

from passive_haptics.graph.bus import Publisher, topic_frame
from passive_haptics.graph.node import Node, NodeConfig, Sub
from passive_haptics.messages import JointState, encode

TOPIC = "joint_state"
KINDS = ("bytes", "raw", "ours")


def joint_state(seq: int = 0) -> dict:
    return JointState.make(q_rad=[0.7853981, 1.5707963], qdot_rad_s=[-0.0123, 0.0456], tau_h_N_m=[0.1, 0.2], valid=[True, True])


class LatencyProbe(Node):
    subscribes = {TOPIC: Sub(JointState, latest=False)}

    def setup(self):
        self.n = int(os.environ["BENCH_N"])
        self.out = os.environ["BENCH_OUT"]
        self.lat = np.empty(self.n, dtype=np.int64)
        self.recv = np.empty(self.n, dtype=np.int64)
        self.i = 0

    def on_joint_state(self, msg):
        now = time.monotonic_ns()
        if self.i < self.n:
            self.lat[self.i] = now - msg["stamp_ns"]
            self.recv[self.i] = now
            self.i += 1
            if self.i == self.n:
                self.request_stop()

    def teardown(self):
        np.save(self.out, np.stack([self.lat[: self.i], self.recv[: self.i]]))


def recv_ours(endpoint: str) -> None:
    cfg = NodeConfig(name="probe", module="bench", connect={TOPIC: [endpoint]}, status_period_s=3600.0)
    LatencyProbe(cfg).run()


def recv_raw(endpoint: str, unpack: bool) -> None:
    n, out = int(os.environ["BENCH_N"]), os.environ["BENCH_OUT"]
    ctx = zmq.Context()
    sub = ctx.socket(zmq.SUB)
    sub.setsockopt(zmq.RCVHWM, 100000)
    sub.connect(endpoint)
    sub.setsockopt(zmq.SUBSCRIBE, topic_frame(TOPIC))
    poller = zmq.Poller()
    poller.register(sub, zmq.POLLIN)
    lat = np.empty(n, dtype=np.int64)
    recv = np.empty(n, dtype=np.int64)
    i = 0
    while i < n:
        poller.poll(1000)
        while i < n:
            try:
                frames = sub.recv_multipart(zmq.NOBLOCK)
            except zmq.Again:
                break
            now = time.monotonic_ns()
            stamp = msgpack.unpackb(frames[1])["stamp_ns"] if unpack else struct.unpack_from("<q", frames[1])[0]
            lat[i] = now - stamp
            recv[i] = now
            i += 1
    np.save(out, np.stack([lat, recv]))


def send(kind: str, endpoint: str, n: int, rate_hz: float) -> np.ndarray:
    """Start the receiver, wait for its subscription, send n messages; the receiver's (latency, recv time)."""
    out = tempfile.mktemp(suffix=".npy")
    env = {**os.environ, "BENCH_N": str(n), "BENCH_OUT": out}
    proc = subprocess.Popen([sys.executable, __file__, "--role", f"recv-{kind}", "--endpoint", endpoint], env=env)
    ctx = zmq.Context()
    if kind == "ours":
        pub = Publisher(ctx, endpoint, hwm=100000)
        sock = pub.sock
    else:
        sock = ctx.socket(zmq.XPUB)
        sock.setsockopt(zmq.SNDHWM, 100000)
        sock.bind(endpoint)
    assert sock.poll(30000), "receiver never subscribed"
    sock.recv()
    time.sleep(0.2)
    frame = topic_frame(TOPIC)
    msg = joint_state()
    probe = dict(msg, stamp_ns=0, seq=0, source_stamp_ns=0, type="JointState", version=1)
    size = len(encode(probe))
    pad = b"\0" * (size - 8)
    period = int(1e9 / rate_hz) if rate_hz else 0
    t_next = time.monotonic_ns()
    for i in range(n):
        if period:
            t_next += period
            while True:
                rem = t_next - time.monotonic_ns()
                if rem <= 0:
                    break
                time.sleep(rem / 1e9 if rem > 200_000 else 0)
        if kind == "ours":
            pub.publish(TOPIC, JointState, dict(msg))
        elif kind == "raw":
            probe["stamp_ns"] = time.monotonic_ns()
            probe["seq"] = i
            sock.send(frame, zmq.SNDMORE)
            sock.send(msgpack.packb(probe))
        else:
            sock.send(frame, zmq.SNDMORE)
            sock.send(struct.pack("<q", time.monotonic_ns()) + pad)
    proc.wait(timeout=120)
    sock.close()
    ctx.term()
    if endpoint.startswith("ipc://") and os.path.exists(endpoint[6:]):
        os.unlink(endpoint[6:])  # leave no socket file behind
    data = np.load(out)
    os.unlink(out)
    return data, size


def summarise(data: np.ndarray) -> dict:
    lat_us = data[0] / 1e3
    span_s = (data[1][-1] - data[1][0]) / 1e9 if data.shape[1] > 1 else float("nan")
    return {"n": int(data.shape[1]), "p50_us": float(np.percentile(lat_us, 50)), "p99_us": float(np.percentile(lat_us, 99)),
            "max_us": float(lat_us.max()), "throughput_msg_s": float((data.shape[1] - 1) / span_s) if span_s > 0 else None}


def endpoint_for(transport: str, name: str) -> str:
    if transport == "tcp":
        import socket
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            return f"tcp://127.0.0.1:{s.getsockname()[1]}"
    return f"ipc://{tempfile.gettempdir()}/phd-bench-{os.getpid()}-{name}.sock"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--role", default="main", help=argparse.SUPPRESS)
    ap.add_argument("--endpoint", help=argparse.SUPPRESS)
    ap.add_argument("--n-paced", type=int, default=5000, help="messages at 1 kHz per run")
    ap.add_argument("--n-burst", type=int, default=50000, help="messages back to back per run")
    ap.add_argument("--repeat", type=int, default=2, help="alternating runs of each (raw, ours, raw, ours, ...)")
    ap.add_argument("--transport", choices=("ipc", "tcp"), default="ipc")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    if args.role == "recv-ours":
        return recv_ours(args.endpoint)
    if args.role in ("recv-raw", "recv-bytes"):
        return recv_raw(args.endpoint, unpack=args.role == "recv-raw")
    results = {}
    size = 0
    for mode, n, rate in (("paced_1kHz", args.n_paced, 1000.0), ("back_to_back", args.n_burst, 0.0)):
        for kind in KINDS:
            results[(mode, kind)] = []
        for r in range(args.repeat):
            for kind in KINDS:  # interleaved, so drift in machine load hits all
                data, size = send(kind, endpoint_for(args.transport, f"{kind}{r}"), n, rate)
                results[(mode, kind)].append(data)
    table = {}
    for (mode, kind), runs in results.items():
        row = summarise(np.concatenate(runs, axis=1))  # latency over every run
        row["throughput_msg_s"] = max(summarise(d)["throughput_msg_s"] or 0 for d in runs)  # best run
        table.setdefault(mode, {})[kind] = row
    for row in table.values():
        row["ratio_p50"] = row["ours"]["p50_us"] / row["raw"]["p50_us"]
        row["ratio_p99"] = row["ours"]["p99_us"] / row["raw"]["p99_us"]
    if args.json:
        print(json.dumps({"payload_bytes": size, "transport": args.transport, **table}, indent=1))
        return
    print(f"one hop, {args.transport}, JointState payload {size} bytes (2 joints), {args.repeat} interleaved runs each")
    print(f"{'mode':<14} {'bus':<5} {'n':>7} {'p50 µs':>8} {'p99 µs':>8} {'max µs':>9} {'msg/s':>10}")
    for mode, row in table.items():
        for kind in KINDS:
            s = row[kind]
            tp = f"{s['throughput_msg_s']:10.0f}" if s["throughput_msg_s"] else ""
            print(f"{mode:<14} {kind:<5} {s['n']:>7} {s['p50_us']:8.1f} {s['p99_us']:8.1f} {s['max_us']:9.1f} {tp}")
        print(f"{'':<14} ours/raw: p50 {row['ratio_p50']:.2f}x, p99 {row['ratio_p99']:.2f}x   "
              f"(ours/bytes: p50 {row['ours']['p50_us'] / row['bytes']['p50_us']:.2f}x)")


if __name__ == "__main__":
    main()
