"""A node flooded with short foreign subscriptions: its memory and what its loop and the brake's report
(docs/safety.md, "Messages on the bus").

    python benchmarks/bench_flood.py [--connections 900] [--subscriptions 50000] [--seconds 8]
                                     [--transport ipc|curve] [--json]

The virtual-wall graph on the simulated device (realtime clock, 1 kHz) runs; another process opens
``--connections`` SUB sockets to ``sim_device``'s publisher and subscribes ``--subscriptions`` topics of ~115 bytes
among them (the issue's flood: sim_device 43 -> 309 MB, 39 command timeouts). Printed: sim_device's RSS growth
(peak over ``--seconds`` of flood, sampled every 0.1 s, and at the end), ``peers_cut`` and
``foreign_subscriptions`` from its node_status, and the release counters of the run (sim_device's
``driver_timeouts``, the brake's ``watchdog_*``) beside the same run without a flood.

``--transport curve``: the same graph on tcp with a key pair (CURVE, as every graph off loopback is), flooded
twice: by plain SUB sockets and by CURVE clients with a key the graph does not admit. Neither completes a
handshake, so no subscription of theirs is read (``foreign_subscriptions`` 0, ``refused_peers`` counts them).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests"))
from graphutil import REPO, Graph, curve_node_status, node_status  # noqa: E402
from test_faults_bounds import flooding, rss_bytes  # noqa: E402

from passive_haptics.graph.auth import create_keypair  # noqa: E402

VIRTUAL_WALL = os.path.join(REPO, "launch", "virtual_wall.toml")
CURVE_WALL = """
[launch]
name = "flood_curve"
curve_key = "keys/g.key_secret"

[[include]]
file = "{wall}"
args = {{ device = "sim", sim_duration = 600 }}
"""


def releases(status: dict) -> dict:
    counters = status["counters"]
    return {k: v for k, v in counters.items() if k.startswith("watchdog_") or k == "driver_timeouts"}


def one_run(base: str, connections: int, subscriptions: int, seconds: float, curve: str = "") -> dict:
    """``curve``: '' (the ipc graph), 'plain' or 'stranger' (the CURVE graph on tcp, flooded by that kind of peer)."""
    if curve:
        create_keypair(os.path.join(base, "keys"), "g")
        launch = os.path.join(base, "flood_curve.toml")
        with open(launch, "w") as fh:
            fh.write(CURVE_WALL.format(wall=VIRTUAL_WALL))
        graph = Graph(launch, os.path.join(base, "run"), transport="tcp")
    else:
        graph = Graph(VIRTUAL_WALL, os.path.join(base, "run"), "device=sim", "sim_duration=600")
    with graph as g:
        manifest = g.wait_running()
        nodes = {n["name"]: n for n in manifest["nodes"]}
        device = nodes["sim_device"]
        status = (lambda node: curve_node_status(manifest, node)) if curve else (lambda node: node_status(
            nodes[node]["endpoint"], node, timeout=30))
        time.sleep(1.0)  # warm
        before = rss_bytes(device["pid"])
        peak = before
        out = {}
        if connections:
            server_key = manifest["curve"]["public_key"] if curve == "stranger" else ""
            with flooding(device["endpoint"], connections, subscriptions, server_key):
                end = time.monotonic() + seconds
                while time.monotonic() < end:
                    peak = max(peak, rss_bytes(device["pid"]))
                    time.sleep(0.1)
                st = status("sim_device")["counters"]
                out.update(peers_cut=st.get("peers_cut", 0), foreign_subscriptions=st.get("foreign_subscriptions", 0),
                           refused_peers=st.get("refused_peers", 0))
        else:
            time.sleep(seconds)
        out.update(rss_growth_peak_MB=(peak - before) / 2**20,
                   rss_growth_end_MB=(rss_bytes(device["pid"]) - before) / 2**20,
                   sim_device=releases(status("sim_device")), brake=releases(status("brake")))
        g.interrupt()
        return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--connections", type=int, default=900)
    ap.add_argument("--subscriptions", type=int, default=50000)
    ap.add_argument("--seconds", type=float, default=8.0)
    ap.add_argument("--transport", choices=("ipc", "curve"), default="ipc",
                    help="curve: the graph on tcp with a key pair, flooded by plain and by wrong-key peers")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    cases = ((("no flood", 0, ""), ("flood", args.connections, "")) if args.transport == "ipc" else
             (("no flood", 0, "plain"), ("plain flood", args.connections, "plain"),
              ("wrong-key flood", args.connections, "stranger")))
    runs = {}
    for label, conns, curve in cases:
        with tempfile.TemporaryDirectory(prefix="phd-flood-") as base:
            runs[label] = one_run(base, conns, args.subscriptions, args.seconds, curve)
    runs["load_1min"] = os.getloadavg()[0]
    if args.json:
        print(json.dumps(runs))
        return
    for label, _, _ in cases:
        r = runs[label]
        refused = f", refused_peers {r['refused_peers']}" if "refused_peers" in r else ""
        print(f"{label:15s}: sim_device RSS +{r['rss_growth_peak_MB']:.1f} MB peak, +{r['rss_growth_end_MB']:.1f} MB at "
              f"the end; peers_cut {r.get('peers_cut', 0)}, foreign_subscriptions {r.get('foreign_subscriptions', 0)}{refused}; "
              f"releases: sim_device {r['sim_device']}, brake {r['brake']}")
    print(f"load {runs['load_1min']:.1f}")


if __name__ == "__main__":
    main()
