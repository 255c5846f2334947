"""`phd launch` as a whole command, start-up and post-run report included: in one process (``--inproc``) against
one process per node, or this checkout against another.

    python benchmarks/bench_launch.py [--launch virtual_wall] [--repeat 3] [--against processes|DIR] [name=value ...]

Each command is ``python -m passive_haptics.cli launch FILE clock=lockstep ARGS --quiet --no-console`` in a fresh
run directory, run as a child process from its start to its exit (the interpreter's start-up, the imports, the
graph, its summary and report.json, and what the command waits for). A is the in-process command of this checkout;
B (``--against``) the same file one process per node (``processes``, the default) or the in-process command of
another checkout (a directory: its ``passive_haptics`` first on ``PYTHONPATH``). They run in turn, A B A B ...,
after one warm-up each; printed: the median and range of the wall time and of the CPU time (user and system, the
command and the node processes it reaped, from ``os.wait4``), and of the ratio B/A pair by pair (a ratio of a pair
holds when the machine's speed drifts between pairs). The report's figures, drawn in the background by default
(``phd launch --plots``), are not part of a command's time: give ``--plots wait`` to count them. Every run
directory is removed unless ``--keep``.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def command(launch: str, arguments: list[str], inproc: bool, plots: str, run_dir: str) -> list[str]:
    return [sys.executable, "-m", "passive_haptics.cli", "launch", launch, "clock=lockstep", *arguments,
            *(["--inproc"] if inproc else []), "--plots", plots, "--quiet", "--no-console", "--run-dir", run_dir]


def one_run(cmd: list[str], tree: str | None) -> tuple[float, float, int]:
    """(wall s, CPU s, exit code) of one command, its reaped children's CPU included."""
    env = dict(os.environ)
    if tree is not None:
        env["PYTHONPATH"] = os.pathsep.join([tree, *filter(None, [env.get("PYTHONPATH")])])
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, env=env, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    proc.returncode = os.waitstatus_to_exitcode(status)
    return wall, usage.ru_utime + usage.ru_stime, proc.returncode


def spread(values: list[float]) -> dict:
    return {"median": statistics.median(values), "min": min(values), "max": max(values)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("arguments", nargs="*", metavar="name=value", help="launch-file arguments (clock=lockstep given)")
    ap.add_argument("--launch", default="virtual_wall", help="a launch file or packaged experiment (virtual_wall)")
    ap.add_argument("--repeat", type=int, default=3, help="counted runs of each command (default 3)")
    ap.add_argument("--against", default="processes",
                    help="B: 'processes' (the same file, one process per node) or a checkout's directory (its "
                         "in-process command)")
    ap.add_argument("--plots", choices=("background", "wait", "none"), default="background",
                    help="phd launch --plots of both commands (default: background, the command's default)")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--keep", action="store_true", help="keep the run directories")
    a = ap.parse_args(argv)
    other = None if a.against == "processes" else os.path.abspath(a.against)
    if other is not None and not os.path.isdir(os.path.join(other, "passive_haptics")):
        sys.exit(f"--against {a.against}: neither 'processes' nor a checkout (no passive_haptics/ there)")
    tmp = tempfile.mkdtemp(prefix="phd-bench-launch-")
    runs: dict[str, list[tuple[float, float]]] = {"A": [], "B": []}
    try:
        for i in range(a.repeat + 1):  # the first pair warms the caches: not counted
            for side in ("A", "B"):
                run_dir = os.path.join(tmp, f"{side}-{i}")
                inproc = side == "A" or other is not None
                wall, cpu, code = one_run(command(a.launch, a.arguments, inproc, a.plots, run_dir),
                                          other if side == "B" else REPO)
                if code != 0:
                    sys.exit(f"{side} run {i} failed (exit code {code}); run it by hand: "
                             + " ".join(command(a.launch, a.arguments, inproc, a.plots, run_dir)))
                if i:
                    runs[side].append((wall, cpu))
    finally:
        if a.keep:
            print(f"run directories kept in {tmp}", file=sys.stderr)
        else:
            shutil.rmtree(tmp, ignore_errors=True)
    b_name = "processes" if other is None else f"inproc, {a.against}"
    result = {"launch": a.launch, "arguments": ["clock=lockstep", *a.arguments], "plots": a.plots, "repeat": a.repeat,
              "A": "inproc, this checkout", "B": b_name}
    for side in ("A", "B"):
        result[side + "_wall_s"] = spread([w for w, _ in runs[side]])
        result[side + "_cpu_s"] = spread([c for _, c in runs[side]])
    result["wall_ratio_B_over_A"] = spread([b[0] / a_[0] for a_, b in zip(runs["A"], runs["B"])])
    result["cpu_ratio_B_over_A"] = spread([b[1] / a_[1] for a_, b in zip(runs["A"], runs["B"])])
    if a.json:
        print(json.dumps(result, indent=1))
        return 0
    print(f"phd launch {a.launch} {' '.join(result['arguments'])} --plots {a.plots}: A {result['A']}, B {b_name}, "
          f"{a.repeat} pair(s) after a warm-up; median (min-max)")
    for key, label in (("wall_s", "wall s"), ("cpu_s", "CPU s")):
        for side in ("A", "B"):
            s = result[f"{side}_{key}"]
            print(f"  {side} {label:<7} {s['median']:8.2f} ({s['min']:.2f}-{s['max']:.2f})")
    for key in ("wall", "cpu"):
        s = result[f"{key}_ratio_B_over_A"]
        print(f"  B/A {key:<5} {s['median']:8.2f}× ({s['min']:.2f}-{s['max']:.2f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
