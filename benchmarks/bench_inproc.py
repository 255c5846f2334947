"""One launch file on both executors in one run: one process per node (lockstep) versus ``--inproc``.

    python benchmarks/bench_inproc.py [--launch launch/virtual_wall.toml] [--repeat 1] [--profile] [--instructions] [--json] [name=value ...]

Each executor runs the launch file on the lockstep clock (seed 3 unless given)
with the logger and without it (the logger's node left out of the resolved
description, its subscriptions with it), in a fresh run directory, the
post-run report left out: the wall time is the graph's, from the launcher's
start (processes spawned, or nodes constructed) to its last node stopped.
Simulated seconds are the device's (``sim_duration``). Printed per
configuration: wall time, simulated seconds per wall second, CPU time (this
process and the node processes it reaped, user and system: less sensitive to
the other load of a shared machine than the wall time), and the ratios of the
multi-process to the in-process figures; the target (issue 11) is ≥ 10× with
the logger on. Runs are interleaved (processes, inproc, processes, ...) and
the medians are reported.

``--profile``: one more in-process run with the logger under cProfile (timed in
this process's CPU time, so other load on the machine counts less); prints the
functions with the most own time and the cost per device tick (µs), which is
where the cProfile shares of ``benchmarks/results/history.md`` ("where it goes") come from.

``--instructions``: the in-process run with the logger, twice under
``valgrind --tool=callgrind`` (``sim_duration=0.5`` and the file's), and twice
under cProfile: instructions and Python calls per device tick between the two
(start-up, set-up and teardown cancel out). Instruction counts hardly move with
the machine's load, so they compare two versions of the code on a shared
machine, where the wall and CPU times do not.

``--split RAW``: the same shares from a sampling profile instead, which does not inflate every call as cProfile
does: the main thread's samples inside the scheduler loop of a ``py-spy record -f raw`` file of an in-process run
(``py-spy record -r 1000 -f raw -o RAW -- python benchmarks/bench_inproc.py --one-run DIR``, from the
repository), each counted to its innermost frame a share names; ``--us-per-tick`` turns the shares into µs.

Every process it starts it stops (the launcher does, by pid); the temp dir is
removed unless ``--keep``.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import json
import os
import pstats
import re
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)

from passive_haptics.graph.inproc import InprocLauncher  # noqa: E402
from passive_haptics.graph.launch import load_launch, parse_overrides  # noqa: E402
from passive_haptics.graph.launcher import Launcher  # noqa: E402

EXECUTORS = {"processes": Launcher, "inproc": InprocLauncher}
# where the profiled time goes, by the project file (and function) a function is in (numpy and builtins: their
# nearest project caller's): the first matching (path prefix, function name prefix) of the path relative to the
# repository names the share; the split per device tick of docs/performance.md
SHARES = (
    ("messages/schema.py", "encode", "encode (msgpack)"),
    ("messages/schema.py", "decode", "decode and validate on receipt"),
    ("messages/schema.py", "validate", "validate (generated check)"),
    ("<string>", "fast", "validate (generated check)"),
    ("messages/", "", "make (message bodies)"),
    ("passive_haptics/graph/bus.py", "", "publish: header, stamp, size"),
    ("passive_haptics/device/brakes.py", "", "brake node, watchdog, calibration"),
    ("nodes/brake.py", "", "brake node, watchdog, calibration"),
    ("passive_haptics/device/", "", "device physics, sensors, hand"),
    ("nodes/sim_device.py", "", "device node: samples, truth, events"),
    ("passive_haptics/parameters.py", "", "device node: samples, truth, events"),
    ("passive_haptics/environment/", "", "contact (scene, Eq. 1)"),
    ("nodes/planner.py", "", "planner: plan, guard, diagnostics"),
    ("passive_haptics/mechanism/", "", "planner: plan, guard, diagnostics"),
    ("nodes/wall.py", "", "wall node (scene)"),
    ("nodes/logger.py", "", "logger: framing check, MCAP write"),
    ("passive_haptics/records/", "", "logger: framing check, MCAP write"),
    ("passive_haptics/graph/clock.py", "", "timers and pacing (simulated time)"),
    ("passive_haptics/graph/node.py", "run_timers", "timers and pacing (simulated time)"),
    ("passive_haptics/graph/timer.py", "due", "timers and pacing (simulated time)"),
    ("passive_haptics/graph/inproc.py", "_loop", "timers and pacing (simulated time)"),
    ("passive_haptics/graph/inproc.py", "_timers", "timers and pacing (simulated time)"),
    ("passive_haptics/graph/", "", "runtime: delivery, dispatch, handover"),
)


def description(launch: str, overrides: dict, run_dir: str, logger: bool):
    desc = load_launch(launch, overrides, run_dir=run_dir)
    desc.post_run = []
    if not logger:
        gone = {n.name for n in desc.nodes if n.module.endswith(".logger")}
        desc.nodes = [n for n in desc.nodes if n.name not in gone]
        for t in desc.topics.values():
            t["subscribers"] = [s for s in t["subscribers"] if s not in gone]
    return desc


def _cpu_s() -> float:
    """CPU time of this process and of its reaped children (the node processes), user and system."""
    return sum(r.ru_utime + r.ru_stime for r in (resource.getrusage(resource.RUSAGE_SELF),
                                                 resource.getrusage(resource.RUSAGE_CHILDREN)))


def one_run(executor: str, launch: str, overrides: dict, tmp: str, logger: bool, tag: str) -> tuple[float, float]:
    """(wall s, CPU s) of one run."""
    run_dir = os.path.join(tmp, tag)
    desc = description(launch, overrides, run_dir, logger)
    t0, c0 = time.perf_counter(), _cpu_s()
    code = EXECUTORS[executor](desc, run_dir, quiet=True, console=False).run()
    wall, cpu = time.perf_counter() - t0, _cpu_s() - c0
    if code != 0:
        sys.exit(f"{tag}: the run failed (exit code {code}); see {run_dir}")
    return wall, cpu


def profile_run(launch: str, overrides: dict, tmp: str, sim_s: float, rate_hz: float, top: int) -> dict:
    run_dir = os.path.join(tmp, "profile")
    desc = description(launch, overrides, run_dir, True)
    prof = cProfile.Profile(time.process_time)  # CPU time: other load on a shared machine does not count
    prof.enable()
    InprocLauncher(desc, run_dir, quiet=True, console=False).run()
    prof.disable()
    out = io.StringIO()
    stats = pstats.Stats(prof, stream=out).sort_stats("tottime")
    stats.print_stats(top)
    ticks = sim_s * rate_hz
    total = sum(v[2] for v in stats.stats.values())
    shares: dict[str, float] = {}
    for func, (_, _, tottime, _, callers) in stats.stats.items():
        share = _share_of(func, callers, stats.stats)
        shares[share] = shares.get(share, 0.0) + tottime
    per_tick = {k: v / ticks * 1e6 for k, v in sorted(shares.items(), key=lambda kv: -kv[1])}
    return {"ticks": ticks, "us_per_tick": total / ticks * 1e6, "shares_us_per_tick": per_tick, "table": out.getvalue()}


def one_inproc_run(launch: str, overrides: dict, run_dir: str, calls: bool = False) -> int:
    """One in-process run with the logger, no report (what ``--instructions`` measures); Python calls when asked."""
    desc = description(launch, overrides, run_dir, True)
    prof = cProfile.Profile() if calls else None
    if prof is not None:
        prof.enable()
    code = InprocLauncher(desc, run_dir, quiet=True, console=False).run()
    if prof is None:
        return code
    prof.disable()
    return sum(v[1] for v in pstats.Stats(prof).stats.values())  # primitive and recursive calls alike


def instructions(launch: str, overrides: dict, arguments: list[str], tmp: str, sim_s: float, rate_hz: float) -> dict:
    """Instructions (callgrind) and Python calls (cProfile) per device tick between sim_duration=0.5 and sim_s."""
    short_s = 0.5
    if not sim_s > short_s:
        sys.exit(f"--instructions needs sim_duration > {short_s} s")
    counts: dict[float, dict] = {}
    for s in (short_s, sim_s):
        out = os.path.join(tmp, f"callgrind.{s:g}.out")
        cmd = ["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}", sys.executable, os.path.abspath(__file__),
               "--launch", launch, "--one-run", os.path.join(tmp, f"callgrind-{s:g}"), *arguments, f"sim_duration={s:g}"]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            sys.exit(f"valgrind run failed ({proc.returncode}):\n{proc.stderr[-2000:]}")
        with open(out) as fh:
            total = next(int(line.split()[1]) for line in fh if line.startswith(("summary:", "totals:")))
        calls = one_inproc_run(launch, {**overrides, "sim_duration": f"{s:g}"}, os.path.join(tmp, f"calls-{s:g}"), calls=True)
        counts[s] = {"instructions": total, "python_calls": calls}
    ticks = (sim_s - short_s) * rate_hz
    return {"ticks": ticks, "from_s": short_s, "to_s": sim_s,
            "instructions_per_tick": (counts[sim_s]["instructions"] - counts[short_s]["instructions"]) / ticks,
            "python_calls_per_tick": (counts[sim_s]["python_calls"] - counts[short_s]["python_calls"]) / ticks}


def _share_named(path: str, name: str) -> str | None:
    """The share of a function ``name`` (unqualified) in ``path`` (relative to the repository), None outside them."""
    for prefix, start, share in SHARES:
        if path.startswith(prefix) and name.startswith(start):
            return share
    return None


def _share_of(func, callers, table, depth: int = 0) -> str:
    """The share a function's own time counts in: its file's, or (outside the project) its main caller's."""
    path = (os.path.relpath(func[0], REPO) if func[0].startswith(REPO)
            else "<string>" if func[0] == "<string>" and func[2] == "fast" else "")  # the generated check
    share = _share_named(path, func[2])
    if share is not None:
        return share
    if path or not callers or depth > 8:
        return "other (start-up, imports, threads)"
    caller = max(callers, key=lambda c: callers[c][3])  # the caller that spent the most time in it
    return _share_of(caller, table.get(caller, (0, 0, 0, 0, {}))[4], table, depth + 1)


_FRAME = re.compile(r"^(?P<name>.*) \((?P<path>.*):\d+\)$")


def split_of_samples(raw: str) -> tuple[dict[str, float], int]:
    """(share -> fraction, samples) of a py-spy raw file's samples in the in-process scheduler's loop."""
    counts: dict[str, int] = {}
    total = 0
    with open(raw) as fh:
        for line in fh:
            stack, _, n = line.rstrip("\n").rpartition(" ")
            if "InprocLauncher._loop" not in stack:
                continue  # start-up, teardown, the log writer's thread
            total += int(n)
            share = "other"
            for frame in reversed(stack.split(";")):
                m = _FRAME.match(frame)
                if m is None:
                    continue
                path = m["path"]
                path = os.path.relpath(path, REPO) if path.startswith(REPO) else path
                found = _share_named(path, m["name"].rsplit(".", 1)[-1]) if not path.startswith("/") else None
                if found is not None:
                    share = found
                    break
            counts[share] = counts.get(share, 0) + int(n)
    if not total:
        sys.exit(f"{raw}: no samples inside InprocLauncher._loop (record an in-process run: --one-run)")
    return {k: v / total for k, v in sorted(counts.items(), key=lambda kv: -kv[1])}, total


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("arguments", nargs="*", metavar="name=value", help="launch-file arguments")
    ap.add_argument("--launch", default=os.path.join(REPO, "launch", "virtual_wall.toml"))
    ap.add_argument("--repeat", type=int, default=1, help="runs per configuration (medians reported)")
    ap.add_argument("--profile", action="store_true", help="profile one in-process run (logger on)")
    ap.add_argument("--top", type=int, default=25, help="functions shown by --profile")
    ap.add_argument("--instructions", action="store_true",
                    help="instructions (callgrind) and Python calls per device tick of the in-process run, logger on")
    ap.add_argument("--one-run", metavar="RUN_DIR", help="one in-process run with the logger into RUN_DIR, nothing "
                    "printed (what --instructions runs under valgrind; what to record for --split)")
    ap.add_argument("--split", metavar="RAW", help="the shares of a py-spy raw profile of an in-process run")
    ap.add_argument("--us-per-tick", type=float, help="with --split: CPU µs per device tick, to print the shares in µs")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--keep", action="store_true", help="keep the run directories")
    a = ap.parse_args(argv)
    overrides = {"seed": "3", **parse_overrides(a.arguments), "clock": "lockstep"}
    if a.one_run:
        return one_inproc_run(a.launch, overrides, a.one_run)
    if a.split:
        shares, samples = split_of_samples(a.split)
        if a.json:
            print(json.dumps({"samples": samples, "shares": shares, "us_per_tick": a.us_per_tick}, indent=1))
            return 0
        print(f"{samples} samples in the scheduler's loop, by share" + (f" (of {a.us_per_tick:g} µs per tick)" if a.us_per_tick else ""))
        for share, f in shares.items():
            print(f"  {share:<48} {100 * f:5.1f} %" + (f" {f * a.us_per_tick:6.1f} µs" if a.us_per_tick else ""))
        return 0
    probe = load_launch(a.launch, overrides)
    sim_s, rate_hz = float(probe.args.get("sim_duration", 0.0)), probe.rate_hz
    if not sim_s > 0:
        sys.exit("the launch file must stop itself: give sim_duration=SECONDS")
    tmp = tempfile.mkdtemp(prefix="phd-bench-inproc-")
    if a.instructions:
        try:
            counted = instructions(a.launch, overrides, a.arguments, tmp, sim_s, rate_hz)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
        if a.json:
            print(json.dumps(counted, indent=1))
        else:
            print(f"in-process, logger on, between {counted['from_s']:g} s and {counted['to_s']:g} s simulated "
                  f"({counted['ticks']:.0f} ticks): {counted['instructions_per_tick']:,.0f} instructions and "
                  f"{counted['python_calls_per_tick']:.0f} Python calls per device tick")
        return 0
    walls: dict[tuple, list[float]] = {}
    cpus: dict[tuple, list[float]] = {}
    try:
        for i in range(a.repeat):
            for logger in (True, False):
                for executor in EXECUTORS:
                    tag = f"{executor}-{'logger' if logger else 'nologger'}-{i}"
                    wall, cpu = one_run(executor, a.launch, overrides, tmp, logger, tag)
                    walls.setdefault((executor, logger), []).append(wall)
                    cpus.setdefault((executor, logger), []).append(cpu)
        rows = []
        for logger in (True, False):
            row = {"logger": logger}
            for executor in EXECUTORS:
                wall = statistics.median(walls[(executor, logger)])
                row[executor] = {"wall_s": wall, "sim_s_per_wall_s": sim_s / wall,
                                 "cpu_s": statistics.median(cpus[(executor, logger)])}
            row["ratio"] = row["processes"]["wall_s"] / row["inproc"]["wall_s"]
            row["cpu_ratio"] = row["processes"]["cpu_s"] / row["inproc"]["cpu_s"]
            rows.append(row)
        prof = profile_run(a.launch, overrides, tmp, sim_s, rate_hz, a.top) if a.profile else None
    finally:
        if a.keep:
            print(f"run directories kept in {tmp}", file=sys.stderr)
        else:
            shutil.rmtree(tmp, ignore_errors=True)
    result = {"launch": os.path.relpath(a.launch, REPO), "arguments": overrides, "sim_s": sim_s, "repeat": a.repeat,
              "rows": rows, "profile_us_per_tick": prof and prof["us_per_tick"],
              "profile_shares_us_per_tick": prof and prof["shares_us_per_tick"]}
    if a.json:
        print(json.dumps(result, indent=1))
        return 0
    print(f"{result['launch']} {' '.join(f'{k}={v}' for k, v in overrides.items())}: {sim_s:g} s simulated, "
          f"median of {a.repeat} run(s)")
    print(f"  {'logger':<7} {'processes wall':>15} {'sim s/wall s':>13} {'CPU':>7} {'inproc wall':>12} {'sim s/wall s':>13} "
          f"{'CPU':>7} {'ratio':>7} {'CPU ratio':>10}")
    for r in rows:
        p, q = r["processes"], r["inproc"]
        print(f"  {'on' if r['logger'] else 'off':<7} {p['wall_s']:>13.2f} s {p['sim_s_per_wall_s']:>13.2f} {p['cpu_s']:>5.2f} s "
              f"{q['wall_s']:>10.2f} s {q['sim_s_per_wall_s']:>13.2f} {q['cpu_s']:>5.2f} s {r['ratio']:>6.1f}× {r['cpu_ratio']:>9.1f}×")
    met = rows[0]["ratio"] >= 10
    print(f"  target ≥ 10× with the logger: {'met' if met else 'NOT met'} ({rows[0]['ratio']:.1f}×)")
    if prof:
        print(f"\nprofile (in-process, logger on): {prof['us_per_tick']:.0f} µs of profiled time per device tick "
              f"({prof['ticks']:.0f} ticks; cProfile roughly doubles it), own time by share:")
        for share, us in prof["shares_us_per_tick"].items():
            print(f"  {share:<48} {us:7.1f} µs/tick {100 * us / prof['us_per_tick']:5.1f} %")
        print(f"\n{prof['table']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
