"""A node flooded with short foreign subscriptions: its memory and what its loop and the brake's report
(docs/safety.md, "Messages on the bus").

    python benchmarks/bench_flood.py [--connections 900] [--subscriptions 50000] [--seconds 8] [--json]

The virtual-wall graph on the simulated device (realtime clock, 1 kHz) runs; another process opens
``--connections`` SUB sockets to ``sim_device``'s publisher and subscribes ``--subscriptions`` topics of ~115 bytes
among them (the issue's flood: sim_device 43 -> 309 MB, 39 command timeouts). Printed: sim_device's RSS growth
(peak over ``--seconds`` of flood, sampled every 0.1 s, and at the end), ``peers_cut`` and
``foreign_subscriptions`` from its node_status, and the release counters of the run (sim_device's
``driver_timeouts``, the brake's ``watchdog_*``) beside the same run without a flood.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests"))
from graphutil import REPO, Graph, node_status  # noqa: E402
from test_faults_bounds import flooding, rss_bytes  # noqa: E402

VIRTUAL_WALL = os.path.join(REPO, "launch", "virtual_wall.toml")


def releases(endpoint: str, node: str) -> dict:
    counters = node_status(endpoint, node, timeout=30)["counters"]
    return {k: v for k, v in counters.items() if k.startswith("watchdog_") or k == "driver_timeouts"}


def one_run(base: str, connections: int, subscriptions: int, seconds: float) -> dict:
    with Graph(VIRTUAL_WALL, os.path.join(base, "run"), "device=sim", "sim_duration=600") as g:
        nodes = {n["name"]: n for n in g.wait_running()["nodes"]}
        device, brake = nodes["sim_device"], nodes["brake"]
        time.sleep(1.0)  # warm
        before = rss_bytes(device["pid"])
        peak = before
        out = {}
        if connections:
            with flooding(device["endpoint"], connections, subscriptions):
                end = time.monotonic() + seconds
                while time.monotonic() < end:
                    peak = max(peak, rss_bytes(device["pid"]))
                    time.sleep(0.1)
                st = node_status(device["endpoint"], "sim_device", timeout=30)["counters"]
                out.update(peers_cut=st.get("peers_cut", 0), foreign_subscriptions=st.get("foreign_subscriptions", 0))
        else:
            time.sleep(seconds)
        out.update(rss_growth_peak_MB=(peak - before) / 2**20,
                   rss_growth_end_MB=(rss_bytes(device["pid"]) - before) / 2**20,
                   sim_device=releases(device["endpoint"], "sim_device"), brake=releases(brake["endpoint"], "brake"))
        g.interrupt()
        return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--connections", type=int, default=900)
    ap.add_argument("--subscriptions", type=int, default=50000)
    ap.add_argument("--seconds", type=float, default=8.0)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    runs = {}
    for label, conns in (("no flood", 0), ("flood", args.connections)):
        with tempfile.TemporaryDirectory(prefix="phd-flood-") as base:
            runs[label] = one_run(base, conns, args.subscriptions, args.seconds)
    runs["load_1min"] = os.getloadavg()[0]
    if args.json:
        print(json.dumps(runs))
        return
    for label in ("no flood", "flood"):
        r = runs[label]
        print(f"{label:9s}: sim_device RSS +{r['rss_growth_peak_MB']:.1f} MB peak, +{r['rss_growth_end_MB']:.1f} MB at "
              f"the end; peers_cut {r.get('peers_cut', 0)}, foreign_subscriptions {r.get('foreign_subscriptions', 0)}; "
              f"releases: sim_device {r['sim_device']}, brake {r['brake']}")
    print(f"load {runs['load_1min']:.1f}")


if __name__ == "__main__":
    main()
