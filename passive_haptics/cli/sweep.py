"""``phd sweep``: a launch file over the cartesian product of argument values (see ``records.sweep``)."""

from __future__ import annotations

import argparse
import json
import os
import re
from concurrent.futures import ProcessPoolExecutor, as_completed

from passive_haptics.cli.args import add_json, int_at_least, plot_path
from passive_haptics.errors import CliError
from passive_haptics.records import sweep as sw

_RANGE = re.compile(r"^[^,:]+:[^,:]+:[^,:]+$")


def split_assignments(items: list[str]) -> tuple[dict[str, str], dict[str, str]]:
    """name=v1,v2 or name=a:b:step are swept; name=v is passed to every run."""
    from passive_haptics.graph.launch import LaunchError, parse_overrides

    try:
        given = parse_overrides(items)
    except LaunchError as exc:
        raise CliError(f"{exc.key!r}: {exc.expected}, name=v1,v2,... or name=start:stop:step") from None
    swept, fixed = {}, {}
    for name, value in given.items():
        (swept if ("," in value or _RANGE.match(value)) else fixed)[name] = value
    return swept, fixed


def cmd_sweep(args) -> int:
    from passive_haptics.graph.launch import LaunchError, load_launch

    if not os.path.isfile(args.file):
        raise CliError(f"{args.file}: no such launch file")
    swept, fixed = split_assignments(args.assignments)
    if not swept and args.seeds is None:
        raise CliError("nothing to sweep: give name=v1,v2,..., name=start:stop:step or --seeds")
    try:
        points = sw.expand(swept, args.seeds, fixed)
    except sw.SweepError as exc:
        raise CliError(str(exc)) from None
    plot = plot_path(args.plot, "--plot") if args.plot else None
    try:  # every point's arguments against the file, before any run
        for p in points:
            load_launch(args.file, {**fixed, **p.as_dict(), "clock": "lockstep"})
    except LaunchError as exc:
        raise CliError(str(exc)) from None
    os.makedirs(args.out, exist_ok=True)
    names = [k for k, _ in points[0].args]
    rows: dict[str, dict] = {}
    todo = []
    for p in points:
        done = sw.finished_row(os.path.join(args.out, "points", p.name))
        if done is not None:
            rows[p.name] = done
        else:
            todo.append(p)
    skipped = len(rows)
    progress = _progress(len(points), initial=skipped, quiet=args.json)
    if args.scheduler:
        results = _run_dask(args, todo, fixed)
    else:
        results = _run_local(args, todo, fixed)
    for row in results:
        rows[row["point"]] = row
        progress.update(1)
    progress.close()
    ordered = [rows[p.name] for p in points]
    jpath, cpath = sw.write_results(args.out, ordered, names)
    if plot:
        from passive_haptics.plots import sweep_figure

        sweep_figure(ordered, [n for n in names if n != "seed"] or names, plot)
    failed = [r for r in ordered if r["status"] != "ok"]
    if args.json:
        print(json.dumps({"results_json": jpath, "results_csv": cpath, "points": len(points), "skipped": skipped,
                          "failed": len(failed), "rows": ordered}, indent=1))
    else:
        print_table(ordered, names)
        print(f"{len(points)} points ({skipped} already done, {len(failed)} failed): {cpath}, {jpath}")
    return 1 if failed else 0


def _progress(total: int, initial: int, quiet: bool):
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, desc="sweep", unit="run", disable=quiet or None, leave=False)


def _run_local(args, todo: list, fixed: dict):
    """Each point by ``api.run``: here, one after the other (``--jobs 1``), or in a pool of ``--jobs`` worker
    processes, each running points one after the other (an in-process graph takes its process's working
    directory, environment and signals): no command line started per point."""
    jobs = [(os.path.abspath(args.file), p, os.path.join(args.out, "points", p.name), fixed, not args.processes,
             not args.no_plots) for p in todo]
    if args.jobs == 1 or len(jobs) <= 1:
        for job in jobs:
            yield _point(*job)
        return
    import multiprocessing

    # spawn: a worker starts clean (no copy of this process's sockets, threads or locks)
    with ProcessPoolExecutor(max_workers=min(args.jobs, len(jobs)), mp_context=multiprocessing.get_context("spawn")) as pool:
        for fut in as_completed([pool.submit(_point, *job) for job in jobs]):
            yield fut.result()


def _point(launch_file: str, point, run_dir: str, fixed: dict, inproc: bool, plots: bool) -> dict:
    sw.clean_point_dir(run_dir)
    return sw.run_point(launch_file, point, run_dir, fixed, inproc=inproc, plots=plots)


def _run_dask(args, todo: list, fixed: dict):
    try:
        from dask.distributed import Client, as_completed as dask_completed
    except ImportError:
        raise CliError("--scheduler needs Dask distributed: pip install 'passive-haptics[cluster]'") from None
    text, name = sw.launch_tree(args.file)
    try:
        client = Client(args.scheduler, timeout=30)
    except OSError as exc:
        raise CliError(f"--scheduler {args.scheduler}: cannot connect ({exc})") from None
    try:
        futures = {client.submit(sw.run_on_worker, text, name, p, fixed, not args.processes, not args.no_plots, pure=False): p for p in todo}
        for fut in dask_completed(futures):
            p = futures[fut]
            run_dir = os.path.join(args.out, "points", p.name)
            try:
                row, files = fut.result()
            except Exception as exc:  # a worker lost or a task error: recorded, the sweep goes on
                row, files = {"point": p.name, **p.as_dict(), "status": "failed",
                              "error": f"{type(exc).__name__}: {exc}"}, {}
            sw.clean_point_dir(run_dir)
            os.makedirs(run_dir, exist_ok=True)
            sw.write_files(run_dir, files)
            with open(os.path.join(run_dir, sw.POINT_FILE), "w") as fh:
                json.dump(row, fh, indent=1)
            yield row
    finally:
        client.close()


def print_table(rows: list[dict], names: list[str]) -> None:
    cols = [("penetration_max_m", "pen mm", 1e3, ".2f"), ("displayable_fraction_in_contact", "displ", 1, ".3f"),
            ("angle_error_mean_deg", "err °", 1, ".2f"), ("longest_lock_s", "lock s", 1, ".3f"),
            ("slide_m", "slide mm", 1e3, ".1f"), ("watchdog_releases", "wd", 1, "d")]
    widths = [max(len(n), *(len(str(r.get(n, ""))) for r in rows)) for n in names]
    print("  ".join(f"{n:<{w}}" for n, w in zip(names, widths)) + "  " + "  ".join(f"{h:>8}" for _, h, _, _ in cols) + "  status")
    for r in rows:
        vals = []
        for key, _, scale, fmt in cols:
            v = r.get(key)
            vals.append(f"{'-':>8}" if v is None else f"{(v * scale if fmt != 'd' else int(v)):>8{fmt}}")
        print("  ".join(f"{str(r.get(n, '')):<{w}}" for n, w in zip(names, widths)) + "  " + "  ".join(vals)
              + "  " + (r["status"] if r["status"] == "ok" else f"FAILED: {r['error']}"))


def register_sweep(subparsers) -> None:
    p = subparsers.add_parser(
        "sweep", help="run a launch file over a grid of argument values (lockstep), one row of figures per run",
        description="Run FILE on the lockstep clock for every combination of the swept arguments "
                    "(name=v1,v2,... or name=start:stop:step; name=v is passed to every run), each in its own "
                    "run directory under --out/points/, each in one process (phd launch --inproc; --processes: one "
                    "process per node). Writes results.csv and results.json (the report's figures "
                    "of merit per point). Points already done are skipped; a failing point is recorded and the sweep "
                    "goes on (exit code 1 at the end). Local runs by default (--jobs at a time); --scheduler hands the "
                    "points to a Dask cluster (pip install 'passive-haptics[cluster]'). See docs/sweeps.md.")
    p.add_argument("file", metavar="FILE", help="launch file (an experiment that writes its report: [launch] report = true)")
    p.add_argument("assignments", nargs="*", metavar="name=values", help="swept or fixed launch arguments")
    p.add_argument("--seeds", metavar="N-M", help="run every point with these seeds (0-9, 3, 1,4,7): a 'seed' column")
    p.add_argument("--jobs", type=int_at_least(1), default=max(1, (os.cpu_count() or 2) // 2),
                   help="runs at a time on this machine (default: half the cores)")
    p.add_argument("--processes", action="store_true",
                   help="run each point with one process per node (the graph as on the device) instead of in one process")
    p.add_argument("--scheduler", metavar="ADDRESS", help="a Dask scheduler (tcp://HOST:8786): run the points on its workers")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory (results and one run directory per point)")
    p.add_argument("--plot", metavar="FILE.png", help="each figure of merit against each swept argument")
    p.add_argument("--no-plots", action="store_true",
                   help="each point's report without its plots (report.json only: most of a short point's time)")
    add_json(p, "the results as JSON")
    p.set_defaults(func=cmd_sweep)


def register(subparsers: argparse._SubParsersAction) -> None:
    register_sweep(subparsers)
