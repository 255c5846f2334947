"""How long an ``[[external]]`` peer stays unheard after one message beyond the bound (docs/safety.md, "Messages
on the bus").

    python benchmarks/bench_oversize.py [--runs 3] [--size-bytes 13000000] [--json]

Per run: a relay node (the test's graph) subscribes to ``joint_state`` from an XPUB this script binds (an ``[[external]]``); the
script sends one message of ``--size-bytes`` (beyond JointState's bound: the relay's SUB drops the connection
before reading it, and ZeroMQ does not retry after that protocol error), then a valid JointState every few ms,
and times the first ``node_status`` of the relay that counts one received. Bound (baseline): RETRY_GRACE_NS
(100 ms) + one status period (0.5 s) until the reconnection, + one status period until a status reports it.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time

import zmq

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests"))
from graphutil import Graph, write  # noqa: E402
from test_faults_bounds import RELAY  # noqa: E402  the relay (and a tap) under an [[external]]

from passive_haptics.graph.auth import RETRY_GRACE_NS  # noqa: E402
from passive_haptics.graph.bus import Subscriber  # noqa: E402
from passive_haptics.messages import REGISTRY, JointState, decode, encode  # noqa: E402

STATUS_PERIOD_S = 0.5  # NodeConfig.status_period_s


def one_run(size: int, base: str) -> float:
    ctx = zmq.Context.instance()
    ext = ctx.socket(zmq.XPUB)
    port = ext.bind_to_random_port("tcp://127.0.0.1")
    status = Subscriber(ctx)
    try:
        with Graph(write(os.path.join(base, "relay.toml"), RELAY.format(port=port)), os.path.join(base, "run")) as g:
            manifest = g.wait_running()
            if not ext.poll(20000):
                raise RuntimeError("the relay never subscribed")
            ext.recv()
            relay = next(n for n in manifest["nodes"] if n["name"] == "relay")
            status.connect(relay["endpoint"])
            status.subscribe("node_status")
            valid = JointState.make(q_rad=[0.1], qdot_rad_s=[0.0], tau_h_N_m=[0.0], valid=[True])
            t0 = time.monotonic()
            ext.send_multipart([b"joint_state\0", b"\0" * size])
            seq = 0
            while time.monotonic() - t0 < 60:
                while ext.poll(0):
                    ext.recv()
                now = time.monotonic_ns()
                ext.send_multipart([b"joint_state\0", encode(dict(valid, seq=seq, stamp_ns=now, source_stamp_ns=now))])
                seq += 1
                if status.sock.poll(2):
                    for _, payload in status.recv_pending():
                        st = decode(payload, REGISTRY["NodeStatus"])
                        if st["node"] == "relay" and st["counters"].get("received", 0) > 0:
                            g.interrupt()
                            return time.monotonic() - t0
            g.interrupt()
            return float("inf")
    finally:
        status.close()
        ext.close(linger=0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--size-bytes", type=int, default=13_000_000)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    heard = []
    for _ in range(args.runs):
        with tempfile.TemporaryDirectory(prefix="phd-oversize-") as base:
            heard.append(one_run(args.size_bytes, base))
    bound = RETRY_GRACE_NS / 1e9 + 2 * STATUS_PERIOD_S
    out = {"size_bytes": args.size_bytes, "heard_again_s": heard, "bound_s": bound, "load_1min": os.getloadavg()[0]}
    if args.json:
        print(json.dumps(out))
    else:
        print(f"{args.size_bytes} B beyond the bound: heard again after "
              f"{', '.join(f'{h:.3f}' for h in heard)} s (bound {bound:.1f} s; load {out['load_1min']:.1f})")


if __name__ == "__main__":
    main()
