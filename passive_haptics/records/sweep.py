"""Parameter sweeps: one launch file run over the cartesian product of argument values, one row per run.

A *point* is one assignment of the swept launch arguments (and a seed); each
point is one lockstep run of the launch file by ``passive_haptics.api.run`` (in the
sweeping process or its worker, on the in-process executor, unless ``inproc`` is False: one process per node) in a run directory of its own
under the sweep's output directory, named by the point (``stiffness=4000,seed=1``).
A finished point leaves ``point.json`` (its arguments, status and figures of
merit) in that directory, so running the same sweep again skips it: a sweep
that was stopped resumes where it was. A point that fails is recorded with its
error and the sweep goes on.

The figures of merit are the run report's (``passive_haptics.records.report``,
computed in the process that ran the point, as ``report = true`` in the launch file asks): peak
penetration, displayable fraction, angle error, longest lock, slide along the
wall, sensing-to-brake latency, releases and faults.

Executors: the sweeping process itself (``jobs`` 1), a pool of ``jobs`` worker processes, each running
one point after the other, or a Dask distributed cluster
(``run_on_worker`` runs a point in a temporary directory on the worker and
returns its row and files, which the client writes under the output
directory: no shared file system is needed).
"""

from __future__ import annotations

import base64
import contextlib
import itertools
import json
import math
import os
import shutil
import tempfile
from typing import Any, Iterable, NamedTuple

from passive_haptics.errors import KeyedError

# The report's figures a sweep tabulates (name in the row -> key path in report.json).
FIGURES = {
    "penetration_max_m": ("penetration_max_m",),
    "displayable_fraction_in_contact": ("displayable_fraction_in_contact",),
    "angle_error_mean_deg": ("angle_error_mean_deg",),
    "longest_lock_s": ("longest_lock_s",),
    "slide_m": ("slide_m",),
    "guard_activations": ("guard_activations",),
    "mode_switches_max_hz": ("mode_switches_max_hz",),
    "torque_ripple_max_N_m": ("torque_ripple_max_N_m",),
    "penetration_ripple_p2p_max_m": ("penetration_ripple_p2p_max_m",),
    "sensing_to_brake_p50_us": ("sensing_to_brake", "p50_us"),
    "sensing_to_brake_p99_us": ("sensing_to_brake", "p99_us"),
    "lockstep_timeouts": ("lockstep_timeouts",),
    "lost_control_messages": ("lost_control_messages",),
    "brake_power_max_W": ("brake_power_max_W",),
}
POINT_FILE = "point.json"


class SweepError(KeyedError):
    """A bad sweep specification; ``key`` names the argument (``stiffness``, ``seeds``)."""


class Point(NamedTuple):
    """One run of the sweep: the launch arguments it sets (name -> text, as on the command line)."""

    args: tuple[tuple[str, str], ...]

    @property
    def name(self) -> str:
        """The point's directory name: its arguments, in the order given (``stiffness=4000,seed=1``)."""
        return ",".join(f"{k}={v}" for k, v in self.args)

    def as_dict(self) -> dict[str, str]:
        return dict(self.args)


def _number_text(x: float) -> str:
    return str(int(x)) if float(x).is_integer() and abs(x) < 1e15 else repr(float(x))


def values_of(name: str, spec: str) -> list[str]:
    """The values of one swept argument: ``a,b,c`` (any text) or ``start:stop:step`` (numbers, stop included).

    >>> values_of("stiffness", "1000:3000:1000")
    ['1000', '2000', '3000']
    >>> values_of("strategy", "nearest_reference,projection")
    ['nearest_reference', 'projection']
    """
    if spec.count(":") == 2 and "," not in spec:
        try:
            start, stop, step = (float(x) for x in spec.split(":"))
        except ValueError:
            raise SweepError(name, f"expected start:stop:step numbers, got {spec!r}") from None
        if not all(math.isfinite(x) for x in (start, stop, step)) or step <= 0 or stop < start:
            raise SweepError(name, f"expected start ≤ stop and a step > 0, got {spec!r}")
        n = int(math.floor((stop - start) / step + 1e-9)) + 1
        if n > 10_000:
            raise SweepError(name, f"{n} values: more than 10,000")
        return [_number_text(round(start + i * step, 12)) for i in range(n)]
    values = [v.strip() for v in spec.split(",")]
    if not all(values):
        raise SweepError(name, f"expected comma-separated values, got {spec!r}")
    return values


def seeds_of(spec: str) -> list[str]:
    """``0-9`` (inclusive), ``3``, or ``1,4,7``: the seeds to run every point with."""
    out: list[int] = []
    for part in spec.split(","):
        lo, sep, hi = part.strip().partition("-")
        try:
            a, b = int(lo), int(hi) if sep else int(lo)
        except ValueError:
            raise SweepError("seeds", f"expected N, N-M or a comma list of them, got {spec!r}") from None
        if a < 0 or b < a:
            raise SweepError("seeds", f"expected 0 ≤ N ≤ M, got {part!r}")
        out.extend(range(a, b + 1))
    return [str(s) for s in dict.fromkeys(out)]


def expand(swept: dict[str, str], seeds: str | None = None, fixed: dict[str, str] | None = None) -> list[Point]:
    """Every point of the sweep: the cartesian product of the swept values (in the order given), times the seeds.

    ``fixed`` arguments go to every run but are not part of a point's name.
    """
    names = list(swept)
    columns = [values_of(n, swept[n]) for n in names]
    if seeds is not None:
        if "seed" in swept:
            raise SweepError("seed", "give the seeds either as seed=... or with --seeds, not both")
        names.append("seed")
        columns.append(seeds_of(seeds))
    points = [Point(tuple(zip(names, combo))) for combo in itertools.product(*columns)]
    clash = set(fixed or {}) & set(names)
    if clash:
        raise SweepError(sorted(clash)[0], "both swept and fixed")
    return points


def figures_of(report: dict) -> dict[str, Any]:
    """The sweep's figures of merit from a run report (None where the report has none)."""
    out = {}
    for name, path in FIGURES.items():
        v: Any = report
        for k in path:
            v = v.get(k) if isinstance(v, dict) else None
        out[name] = v
    out["watchdog_releases"] = sum((report.get("watchdog_releases") or {}).values())
    out["release_count"] = sum((report.get("release_reasons") or {}).values())
    return out


def run_point(launch_file: str, point: Point, run_dir: str, fixed: dict[str, str] | None = None,
              timeout_s: float = 600.0, inproc: bool = True, plots: bool = True) -> dict:
    """Run one point (lockstep clock; in this process unless ``inproc`` is False: one process per node) in
    ``run_dir`` by ``api.run``, its report computed here (``plots`` False: without its plots, which take most of
    a short point's time), and return its row; the row is also written to point.json."""
    from passive_haptics import api

    args = {"clock": "lockstep", **(fixed or {}), **point.as_dict()}
    row: dict[str, Any] = {"point": point.name, **point.as_dict(), "status": "ok", "error": ""}
    try:
        desc = api.LaunchDescription.load(launch_file, run_dir=run_dir, **args)
        result = api.run(desc, "inproc" if inproc else "processes", run_dir, report=True, plots=plots,
                         timeout_s=timeout_s)
    except (api.LaunchError, api.RunDirError) as exc:
        row.update(status="failed", error=str(exc))
    else:
        if result.timed_out:
            row.update(status="failed", error=f"did not finish within {timeout_s:g} s")
        elif result.exit_code != 0:
            row.update(status="failed", error=f"exit code {result.exit_code}: {result.stop_reason}")
    report_path = os.path.join(run_dir, "report.json")
    if row["status"] == "ok":
        try:
            with open(report_path) as fh:
                row.update(figures_of(json.load(fh)))
        except (OSError, ValueError) as exc:
            row.update(status="failed", error=f"no report: {exc}")
    os.makedirs(run_dir, exist_ok=True)
    with open(os.path.join(run_dir, POINT_FILE), "w") as fh:
        json.dump(row, fh, indent=1)
    return row


def finished_row(run_dir: str) -> dict | None:
    """The row of a point already run (its point.json), or None."""
    try:
        with open(os.path.join(run_dir, POINT_FILE)) as fh:
            row = json.load(fh)
        return row if row.get("status") == "ok" else None  # a failed point is tried again
    except (OSError, ValueError):
        return None


def run_on_worker(launch_text: dict[str, str], launch_name: str, point: Point, fixed: dict[str, str],
                  inproc: bool = True, plots: bool = True) -> tuple[dict, dict]:
    """A point on a Dask worker: the launch files travel with it (name -> text, relative paths kept), the run
    happens in a temporary directory, and the row comes back with the run directory's files (base64)."""
    with tempfile.TemporaryDirectory(prefix="phd-sweep-") as tmp, _worker_profiler_paused():
        for rel, text in launch_text.items():
            path = os.path.join(tmp, "launch", rel)
            os.makedirs(os.path.dirname(path), exist_ok=True)
            with open(path, "w") as fh:
                fh.write(text)
        run_dir = os.path.join(tmp, "run")
        row = run_point(os.path.join(tmp, "launch", launch_name), point, run_dir, fixed, inproc=inproc, plots=plots)
        files = {}
        for root, _, names in os.walk(run_dir):
            for n in names:
                full = os.path.join(root, n)
                if os.path.islink(full) or not os.path.isfile(full):
                    continue
                with open(full, "rb") as fh:
                    files[os.path.relpath(full, run_dir)] = base64.b64encode(fh.read()).decode()
        return row, files


@contextlib.contextmanager
def _worker_profiler_paused():
    """The Dask worker's sampling profiler (every 10 ms, ``distributed.worker.profile``) paused while a point runs in
    its process: it walks the running thread's stack each time (a virtual_wall point of 1.2 s simulated on a fresh
    one-thread worker: 25.4 s with it, 4.2 s paused; the next point 3.2 s against 2.2 s)."""
    try:
        from distributed import get_worker

        worker = get_worker()
        profile = worker.periodic_callbacks.get("profile")
    except (ImportError, ValueError, AttributeError):  # not on a worker
        profile = None
    if profile is None:
        yield
        return
    worker.loop.add_callback(profile.stop)  # the callback belongs to the worker's event loop
    try:
        yield
    finally:
        worker.loop.add_callback(profile.start)


def launch_tree(launch_file: str) -> tuple[dict[str, str], str]:
    """The launch file and every TOML file beside and below its directory (its includes), as name -> text."""
    base = os.path.dirname(os.path.abspath(launch_file))
    out = {}
    for root, _, names in os.walk(base):
        for n in names:
            if n.endswith(".toml"):
                full = os.path.join(root, n)
                with open(full) as fh:
                    out[os.path.relpath(full, base)] = fh.read()
    return out, os.path.relpath(os.path.abspath(launch_file), base)


def write_files(run_dir: str, files: dict[str, str]) -> None:
    for rel, data in files.items():
        path = os.path.join(run_dir, rel)
        if os.path.commonpath([os.path.abspath(path), os.path.abspath(run_dir)]) != os.path.abspath(run_dir):
            continue  # a worker's file outside the run directory is never written
        os.makedirs(os.path.dirname(path), exist_ok=True)
        with open(path, "wb") as fh:
            fh.write(base64.b64decode(data))


def write_results(out_dir: str, rows: Iterable[dict], swept: list[str]) -> tuple[str, str]:
    """``results.json`` and ``results.csv`` (one row per point: arguments, status, figures)."""
    import csv

    rows = list(rows)
    columns = ["point", *swept, "status", "error", *FIGURES, "watchdog_releases", "release_count"]
    jpath, cpath = os.path.join(out_dir, "results.json"), os.path.join(out_dir, "results.csv")
    with open(jpath, "w") as fh:
        json.dump(rows, fh, indent=1)
    with open(cpath, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=columns, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({c: ("" if r.get(c) is None else r.get(c)) for c in columns})
    return jpath, cpath


def clean_point_dir(run_dir: str) -> None:
    """A point run again starts from an empty run directory (a failed try's files are gone)."""
    if os.path.isdir(run_dir):
        shutil.rmtree(run_dir)
