"""The planner node's tick per rendering preset, on the same recorded states, in one invocation.

    python benchmarks/bench_planner_tick.py [--repeat 5] [--json]

Records one lockstep virtual_wall run (``phd launch launch/virtual_wall.toml clock=lockstep seed=3 --inproc``,
into a temporary directory), then feeds its 5,501 joint states, one after the other, to a planner node in this
process (its publish a no-op, the run's walls as its scene) with the parameters of ``launch/rendering/paper.toml``
(the baseline: Eqs. 3-4 on each sample) and of ``smooth.toml`` (the default: the window's decision, the angles
between counts from the arm's dynamics, the rest capacity), and prints the wall time of ``on_joint_state`` per
state: p50, p99, mean, and smooth / paper. What it measures is the planner's own Python work per tick (the
contact law, Eqs. 3-5, 8, the decision and the angles between counts, the command's message), not the bus.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
import tomllib

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PRESETS = ("paper", "smooth")


def preset_params(name: str) -> dict:
    """The planner parameters ``launch/rendering/<name>.toml`` gives, with its arguments' defaults."""
    with open(os.path.join(ROOT, "launch", "rendering", f"{name}.toml"), "rb") as f:
        data = tomllib.load(f)
    args = {k: v["default"] for k, v in data["args"].items()}
    return {k: args[v[2:-1]] for k, v in data["params"].items()}


def record(run_dir: str) -> dict:
    from passive_haptics import api
    from passive_haptics.records.report import load_run

    desc = api.LaunchDescription.load(os.path.join(ROOT, "launch", "virtual_wall.toml"), run_dir=run_dir,
                                      clock="lockstep", seed="3", rendering="paper")
    result = api.run(desc, "inproc", run_dir)
    if result.exit_code != 0:
        raise SystemExit(f"the recorded run failed: exit {result.exit_code}")
    return load_run(run_dir)


def tick_times_us(run: dict, params: dict, work_dir: str, repeat: int) -> np.ndarray:
    from passive_haptics.environment import scene_fields
    from passive_haptics.graph.bus import ipc_endpoint
    from passive_haptics.graph.node import NodeConfig
    from passive_haptics.nodes.planner import Planner

    recorded = next(n["params"] for n in run["manifest"]["nodes"] if n["name"] == "planner")
    walls = next(n["params"] for n in run["manifest"]["nodes"] if n["name"] == "wall")["walls"]
    # states and scene are stamped now: nothing goes stale while they are replayed at this process's pace
    p = {**recorded, **params, "max_state_age_s": 1e9, "max_scene_age_s": 1e9}
    node = Planner(NodeConfig(name="planner", module="planner", run_dir=work_dir, clock="realtime", params=p,
                              pub_endpoint=ipc_endpoint(work_dir, f"tick-{len(os.listdir(work_dir))}"), connect={}))
    node.setup()
    node.publish = lambda *a, **k: None
    node.on_scene({"scene_version": 1, **scene_fields({"walls": walls}), "stamp_ns": time.monotonic_ns(),
                   "moving": False, "update_period_s": 0.0, "heartbeat_period_s": 0.5})
    js = run["data"]["joint_state"]
    states = [{"q_rad": [float(x) for x in q], "qdot_rad_s": [float(x) for x in v], "tau_h_N_m": [float(x) for x in t],
               "valid": [True] * len(q)} for q, v, t in zip(js["q_rad"], js["qdot_rad_s"], js["tau_h_N_m"])]
    out = []
    for _ in range(repeat):
        for s in states:
            s = dict(s, stamp_ns=time.monotonic_ns())
            t0 = time.perf_counter_ns()
            node.on_joint_state(s)
            out.append(time.perf_counter_ns() - t0)
    return np.array(out) / 1e3


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5, help="passes over the recorded states per preset (default 5)")
    ap.add_argument("--json", action="store_true", help="print the figures as JSON")
    args = ap.parse_args(argv)
    if args.repeat < 1:
        ap.error("--repeat: expected at least 1")
    with tempfile.TemporaryDirectory(prefix="phd-bench-tick-") as tmp:
        run = record(os.path.join(tmp, "run"))
        work = os.path.join(tmp, "nodes")
        os.makedirs(work)
        figures = {}
        for name in PRESETS:
            t = tick_times_us(run, preset_params(name), work, args.repeat)
            figures[name] = {"ticks": int(len(t)), "p50_us": float(np.percentile(t, 50)),
                             "p99_us": float(np.percentile(t, 99)), "mean_us": float(t.mean())}
    ratio = {k: figures["smooth"][k] / figures["paper"][k] for k in ("p50_us", "p99_us", "mean_us")}
    if args.json:
        print(json.dumps({"presets": figures, "smooth_over_paper": ratio}, indent=1))
        return 0
    print(f"{'planner tick':<22}{'p50 µs':>10}{'p99 µs':>10}{'mean µs':>10}{'ticks':>8}")
    for name, f in figures.items():
        label = f"{name}{' (baseline)' if name == 'paper' else ' (default)'}"
        print(f"{label:<22}{f['p50_us']:>10.1f}{f['p99_us']:>10.1f}{f['mean_us']:>10.1f}{f['ticks']:>8}")
    print(f"{'smooth / paper':<22}{ratio['p50_us']:>9.2f}×{ratio['p99_us']:>9.2f}×{ratio['mean_us']:>9.2f}×")
    return 0


if __name__ == "__main__":
    sys.exit(main())
