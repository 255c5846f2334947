"""The front door in Python: a launch description as an object, a run as a call, a live graph as a handle.

::

    from passive_haptics.api import LaunchDescription, run

    desc = LaunchDescription.load("virtual_wall", clock="lockstep", stiffness=4000)
    result = run(desc, executor="inproc")
    result.frame("joint_state")          # a pandas DataFrame of the run's log

``phd launch``, ``phd replay`` and ``phd sweep`` go through :func:`run`; see docs/api.md. A description is
checked by the launch file's rules (``graph.launch.load_launch``), whether it comes from a file, a packaged
experiment or code (:meth:`LaunchDescription.build`): every mistake is a ``LaunchError(file, key, expected)``.
"""

from __future__ import annotations

import atexit
import contextlib
import copy
import dataclasses
import json
import os
import signal
import sys
import threading
import time
from typing import Any, Iterable

from passive_haptics.errors import PassiveHapticsError
from passive_haptics.graph import launch as _launch
from passive_haptics.graph.launch import LaunchError

__all__ = ["LaunchDescription", "LaunchError", "LiveGraph", "RunDirError", "RunResult", "container", "node", "run",
           "start"]

BUILT = "<{}>"  # the name a description built in code goes by in errors and graph.json (it has no file)


class RunDirError(PassiveHapticsError, ValueError):
    """A run directory that cannot take this run (it holds one already, or cannot be made): ``run_dir``
    (also ``key``), ``reason``."""

    def __init__(self, run_dir: str, reason: str):
        self.run_dir, self.reason, self.key = run_dir, reason, run_dir
        super().__init__(f"run directory {run_dir}: {reason}")


def _arg_text(value: Any) -> str:
    """A Python value as the command-line text ``name=value`` would give (the argument's type is its default's)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    return repr(value) if isinstance(value, float) else str(value)


def node(module: Any, name: str | None = None, *, params: dict | None = None, remap: dict | None = None,
         namespace: str = "", priority: int = 0, **options: Any) -> dict:
    """One ``[[node]]`` of a description built in code: ``module`` a node module's name (``"wall"``,
    ``"passive_haptics.nodes.wall"``), a module, or its node class (its module's ``NODE``); ``name`` defaults to
    the module's last part; ``priority`` is ``realtime_priority``; ``options`` are the table's other keys
    (``required``, ``respawn``, ``optional``, ``env``...), checked as in a launch file."""
    if isinstance(module, type):
        cls = module
        module = sys.modules[cls.__module__]
        if getattr(module, "NODE", None) is not cls:  # a node process imports the module and runs its NODE
            raise TypeError(f"{cls.__qualname__} is not the NODE of its module {cls.__module__}")
    if not isinstance(module, str):
        module = module.__name__
    table: dict[str, Any] = {"name": name or module.rsplit(".", 1)[-1], "module": module}
    if params:
        table["params"] = dict(params)
    if remap:
        table["remap"] = dict(remap)
    if namespace:
        table["namespace"] = namespace
    if priority:
        table["realtime_priority"] = priority
    table.update(options)
    return table


def container(name: str, nodes: Iterable[str | dict], *, priority: int = 0, **options: Any) -> dict:
    """One ``[[container]]`` of a description built in code: the nodes ``nodes`` (their full names, or their
    :func:`node` tables) composed into one process; ``priority`` is ``realtime_priority`` (0: the highest of its
    nodes'); ``options`` are the table's other keys (``realtime_cpus``, ``stall_timeout_s``, ``if``, ``unless``),
    checked as in a launch file (``container[i] (name)...`` keys)."""
    table: dict[str, Any] = {"name": name, "nodes": [_full_name(n) for n in nodes]}
    if priority:
        table["realtime_priority"] = priority
    table.update(options)
    return table


def _full_name(entry: Any) -> Any:
    """A container's entry: a node's name as written, or the full name of a :func:`node` table (other values are
    left for the launch's check to name)."""
    if isinstance(entry, dict) and isinstance(entry.get("name"), str):
        return _launch._join_ns(entry.get("namespace", ""), entry["name"])
    return entry


@dataclasses.dataclass
class LaunchDescription(_launch.LaunchDescription):
    """A checked, wired graph (``graph.launch.LaunchDescription``), made from a file, a packaged experiment or code."""

    @classmethod
    def of(cls, desc: _launch.LaunchDescription) -> "LaunchDescription":
        if isinstance(desc, cls):
            return desc
        return cls(**{f.name: getattr(desc, f.name) for f in dataclasses.fields(_launch.LaunchDescription)})

    @classmethod
    def load(cls, file_or_name: str, run_dir: str = "", **args: Any) -> "LaunchDescription":
        """A launch file, or the packaged experiment of that name (``phd launch --list``), with ``args`` given
        as on the command line (``stiffness=4000``: the type is the argument's default's)."""
        path = _resolve(file_or_name)
        return cls.of(_launch.load_launch(path, {k: _arg_text(v) for k, v in args.items()},
                                          run_dir=os.path.abspath(run_dir) if run_dir else ""))

    @classmethod
    def build(cls, name: str, nodes: Iterable[dict], *, params: dict | None = None, external: Iterable[dict] = (),
              include: Iterable[dict] = (), containers: Iterable[dict] = (), run_dir: str = "",
              **launch: Any) -> "LaunchDescription":
        """A description built in code: ``nodes`` (:func:`node` tables), global ``params``, ``[[external]]``,
        ``[[include]]`` and ``[[container]]`` (:func:`container`) tables, and the ``[launch]`` keys (``duration_s``,
        ``clock``, ``rate_hz``, ``description``, ``report``...). Checked as a file would be; errors name the file
        ``<name>``."""
        document: dict[str, Any] = {"launch": {"name": name, **launch}, "node": [dict(n) for n in nodes]}
        if params:
            document["params"] = dict(params)
        for key, tables in (("external", external), ("include", include), ("container", containers)):
            if tables:
                document[key] = [dict(t) for t in tables]
        return cls.of(_launch.load_launch(BUILT.format(name), run_dir=os.path.abspath(run_dir) if run_dir else "",
                                          document=document))

    @property
    def built(self) -> bool:
        """Built in code (no file)."""
        return self.source.get("document") is not None

    def with_run_dir(self, run_dir: str) -> "LaunchDescription":
        """The same description loaded again for ``run_dir`` (``${run_dir}`` in its values); its executor and
        post-run step as set on this one."""
        src = self.source
        again = self.of(_launch.load_launch(src["path"], src["overrides"], run_dir=os.path.abspath(run_dir),
                                            document=src["document"]))
        again.executor, again.post_run = self.executor, list(self.post_run)
        return again


def _resolve(file_or_name: str) -> str:
    from passive_haptics.cli import experiments
    from passive_haptics.errors import CliError

    try:
        return experiments.resolve(file_or_name)
    except CliError as exc:
        raise LaunchError(file_or_name, "", str(exc).split(": ", 1)[-1]) from None


def _prepared(desc: _launch.LaunchDescription, executor: str | None, run_dir: str | None, runs: str,
              report: bool) -> tuple[LaunchDescription, str]:
    from passive_haptics.graph.launcher import default_run_dir

    desc = LaunchDescription.of(desc)
    run_dir = os.path.abspath(run_dir or default_run_dir(desc.name, runs))
    if desc.source and desc.source.get("run_dir") != run_dir:  # loaded for it already: kept as it is (edits too)
        desc = desc.with_run_dir(run_dir)
    else:
        desc = copy.copy(desc)  # the caller's keeps its executor and post-run step
    if executor is not None:
        desc.executor = executor
    if not report:
        desc.post_run = []
    return desc, run_dir


def _check_run_dir(run_dir: str) -> None:
    if os.path.exists(os.path.join(run_dir, "graph.json")):
        raise RunDirError(run_dir, "already holds a run (graph.json); choose a new directory")
    try:
        os.makedirs(run_dir, exist_ok=True)
        if not os.access(run_dir, os.W_OK):
            raise PermissionError(f"not writable: {run_dir}")
    except OSError as exc:
        raise RunDirError(run_dir, f"cannot create a run directory there ({exc})") from None


def launcher(desc: _launch.LaunchDescription, executor: str | None = None, run_dir: str | None = None, *,
             runs: str = "runs", report: bool = False, transport: str = "ipc", quiet: bool = True,
             console: bool | None = False, bind: str = "127.0.0.1"):
    """The launcher of ``desc`` on ``executor`` (``"processes"``, ``"inproc"``; None: the description's), its run
    directory checked and made: what :func:`run` and :func:`start` run. LaunchError, RunDirError."""
    from passive_haptics.graph.inproc import check_inproc, launcher_for

    desc, run_dir = _prepared(desc, executor, run_dir, runs, report)
    if desc.executor == "inproc":
        check_inproc(desc)
    chosen = launcher_for(desc.executor)(desc, run_dir, transport=transport, quiet=quiet, console=console, bind=bind)
    _check_run_dir(run_dir)
    return chosen


# one in-process graph at a time in a process: the executor takes the working directory, the environment and stderr
_INPROC = threading.Lock()


def run(desc: _launch.LaunchDescription, executor: str | None = None, run_dir: str | None = None, *,
        report: bool = False, plots: bool | str = True, runs: str = "runs", transport: str = "ipc", quiet: bool = True,
        console: bool | None = False, bind: str = "127.0.0.1", timeout_s: float | None = None) -> "RunResult":
    """Run ``desc`` to its end (its duration, a required node's exit, Ctrl-C) and return its :class:`RunResult`.

    ``executor``: ``"inproc"`` (every node in this process, simulated time: a lockstep graph) or ``"processes"``
    (one process per node); None: the description's (``[launch] executor``). ``run_dir``: a new directory
    (None: ``runs/<time>-<name>``). ``report``: the launch file's post-run step after the run: its report
    (``report = true``) computed in this process (``plots``: with its figures; ``"background"``: they are drawn
    by a process of their own once report.json is written, and ``run`` does not wait for them), or its
    ``post_run`` command.
    ``quiet`` False: the launcher's lines as ``phd launch`` prints them. ``timeout_s``: stopped (as by SIGTERM)
    after this many seconds of wall-clock time (``RunResult.timed_out``)."""
    chosen = launcher(desc, executor, run_dir, runs=runs, report=report, transport=transport, quiet=quiet,
                      console=console, bind=bind)
    own_report = _is_report_command(chosen.desc.post_run)
    if own_report:
        chosen.desc.post_run = []  # the report in this process, below: no `phd report` child
    fired = threading.Event()

    def time_out() -> None:
        fired.set()
        chosen.request_stop()

    timer = threading.Timer(timeout_s, time_out) if timeout_s is not None else None
    with _INPROC if chosen.executor == "inproc" else contextlib.nullcontext():
        if timer is not None:
            timer.daemon = True
            timer.start()
        try:
            code = chosen.run()
        finally:
            if timer is not None:
                timer.cancel()
    result = RunResult(chosen.run_dir, code, timed_out=fired.is_set())
    started = not any(127 in n.get("exit_codes", []) for n in result.graph.get("nodes", []))
    if own_report and started:
        try:  # as the post-run step's: a failed report does not change the run's exit code
            done = result.write_reports(plots=plots)
        except Exception as exc:
            print(f"[launch] post-run step failed (the report: {type(exc).__name__}: {exc})", file=sys.stderr)
        except KeyboardInterrupt:  # Ctrl-C ends the report; the run itself is complete and logged
            print("[launch] post-run step failed (interrupted): the report", file=sys.stderr)
        else:
            if not quiet:  # what `phd report` prints
                from passive_haptics.records.report import PLOTS_LOG, format_summary

                for summary, files in done:
                    print(format_summary(summary) + "".join(f"\n  plot               {f}" for f in files)
                          + (f"\n  plots              being drawn in the background (their output: "
                             f"{os.path.join(result.run_dir, PLOTS_LOG)})" if plots == "background" and files else ""),
                          flush=True)
    return result


def _is_report_command(post_run: list) -> bool:
    """The post-run step of ``report = true`` (``graph.launch.REPORT_COMMAND``): ``phd report`` on the run."""
    return list(post_run[1:4]) == list(_launch.REPORT_COMMAND[1:4]) and len(post_run) == len(_launch.REPORT_COMMAND)


class RunResult:
    """A finished run: its exit code, lost nodes, run directory, graph.json, log and report."""

    def __init__(self, run_dir: str, exit_code: int, timed_out: bool = False):
        self.run_dir = run_dir
        self.exit_code = exit_code
        self.timed_out = timed_out  # stopped by run(..., timeout_s)
        with open(os.path.join(run_dir, "graph.json")) as fh:
            self.graph: dict = json.load(fh)
        self._log = None

    def __repr__(self) -> str:
        return f"RunResult({self.graph.get('name')!r}, exit_code={self.exit_code}, run_dir={self.run_dir!r})"

    @property
    def ok(self) -> bool:
        return self.exit_code == 0

    @property
    def lost_nodes(self) -> list[dict]:
        """The nodes that exited while the graph ran (name, exit_code, at_s, info)."""
        return self.graph.get("lost_nodes", [])

    @property
    def stop_reason(self) -> str:
        return self.graph.get("stop_reason", "")

    @property
    def log_path(self) -> str:
        return os.path.join(self.run_dir, "log.mcap")

    @property
    def log(self):
        """The run's log (``records.mcaplog.LogReader``); FileNotFoundError for a graph without a logger."""
        if self._log is None:
            from passive_haptics.records.mcaplog import LogReader

            if not os.path.exists(self.log_path):
                raise FileNotFoundError(f"{self.log_path}: this run has no log (no logger node in its graph)")
            self._log = LogReader(self.log_path)
        return self._log

    def topics(self) -> list[str]:
        return sorted(self.log.topics())

    def frame(self, topic: str):
        """One logged topic as a pandas DataFrame (``records.frames.to_dataframe``: ``t_s``, header, fields)."""
        from passive_haptics.records.frames import to_dataframe

        return to_dataframe(self.log, topic)

    def frames(self, topics: Iterable[str] | None = None) -> dict:
        """Every logged topic (or ``topics``) as {topic: DataFrame}, on one ``t_s`` origin."""
        from passive_haptics.records.frames import to_dataframes

        return to_dataframes(self.log, list(topics) if topics is not None else None)

    def report(self, plots: bool = False) -> dict:
        """The experiment report (``records.report``: ``phd report``), written to report.json (and its plots)."""
        return self.write_report(plots)[0]

    def write_report(self, plots: bool | str = False) -> tuple[dict, list[str]]:
        """(the report, its plot files), written into the run directory (the log's one experiment:
        ``records.report.ReportError`` when it holds several, under namespaces; :meth:`write_reports`;
        ``plots``: ``records.report.report``'s)."""
        from passive_haptics.records.report import report

        self._check_log()
        return report(self.run_dir, plots=plots)

    def write_reports(self, plots: bool | str = False) -> list[tuple[dict, list[str]]]:
        """(the report, its plot files) of every experiment of the log, one per namespace (``records.report.reports``)."""
        from passive_haptics.records.report import reports

        self._check_log()
        return reports(self.run_dir, plots=plots)

    def _check_log(self) -> None:
        if not os.path.exists(self.log_path):
            raise FileNotFoundError(f"{self.log_path}: no log to report on (was a logger node in the graph?)")


# -- a live graph ---------------------------------------------------------------
_LIVE: set = set()


class LiveGraph:
    """A graph started by :func:`start`, running in processes while this one goes on; a context manager.

    ``client`` is its ``graph.client.GraphClient``; :meth:`echo`, :meth:`hz` and :meth:`pub` are ``phd topic``'s.
    :meth:`wait` returns its :class:`RunResult` at its end; Ctrl-C during ``wait`` stops it (nothing is left
    running), and so does :meth:`stop`, leaving the ``with`` block, or the interpreter's exit."""

    def __init__(self, chosen, start_timeout_s: float):
        self._launcher = chosen
        self.run_dir = chosen.run_dir
        self._code: int | None = None
        self._error: BaseException | None = None
        # its end, as an event: a Thread.join interrupted by Ctrl-C may leave is_alive() False too early (CPython 3.11)
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._main, name=f"phd-{chosen.desc.name}", daemon=True)
        self._thread.start()
        _LIVE.add(self)
        deadline = time.monotonic() + start_timeout_s
        manifest = None
        try:
            while time.monotonic() < deadline and not self._done.is_set():
                manifest = self._manifest()
                if manifest is not None and manifest.get("state") == "running":
                    break
                time.sleep(0.02)
            else:
                if not self._done.is_set():
                    self.stop()
                    raise TimeoutError(f"{chosen.desc.name} did not start within {start_timeout_s:g} s ({self.run_dir})")
        except KeyboardInterrupt:  # Ctrl-C while it starts: the caller has no handle yet, so stop it here
            self.stop()
            raise
        from passive_haptics.graph.client import GraphClient

        self.client = GraphClient(manifest or self._manifest() or {})

    def _main(self) -> None:
        try:
            self._code = self._launcher.run()
        except BaseException as exc:  # the launcher stopped its nodes in its own finally
            self._error = exc
            self._code = 1
        finally:
            self._done.set()

    def _manifest(self) -> dict | None:
        try:
            with open(os.path.join(self.run_dir, "graph.json")) as fh:
                return json.load(fh)
        except (OSError, ValueError):
            return None

    @property
    def running(self) -> bool:
        return not self._done.is_set()

    def echo(self, topic: str, count: int = 1, timeout_s: float = 10.0) -> list[dict]:
        """The next ``count`` messages of ``topic`` (fewer if ``timeout_s`` passes first)."""
        out: list[dict] = []
        with self.client.subscribe([topic], duration_s=timeout_s) as sub:
            for _, msg in sub:
                out.append(msg)
                if len(out) >= count:
                    break
        return out

    def hz(self, topic: str, duration_s: float = 1.0) -> float:
        """The rate of ``topic`` over ``duration_s``, from its header stamps (0.0 with fewer than two)."""
        stamps = [m["stamp_ns"] for _, m in self.client.subscribe([topic], duration_s=duration_s)]
        return (len(stamps) - 1) / ((stamps[-1] - stamps[0]) / 1e9) if len(stamps) > 1 and stamps[-1] > stamps[0] else 0.0

    def pub(self, topic: str, msg: dict, wait_s: float = 5.0) -> dict:
        """Publish one message on a topic the description declares ``[[external]]`` (``phd topic pub``): its
        endpoint bound, its subscribers waited for (up to ``wait_s``). The message as sent."""
        import zmq

        from passive_haptics.graph.bus import Publisher
        from passive_haptics.messages import lookup

        info = self.client.manifest["topics"][topic]
        if info.get("publisher") is not None:
            raise ValueError(f"{topic}: published by node {info['publisher']}; only [[external]] topics take pub")
        ctx = zmq.Context()
        try:
            pub = Publisher(ctx, info["endpoint"], validate=True)
        except BaseException:  # the endpoint taken or bad: no I/O thread left behind
            ctx.destroy(linger=0)
            raise
        try:
            end = time.monotonic() + wait_s
            while pub.subscriptions[topic] < len(info["subscribers"]) and time.monotonic() < end:
                if pub.sock.poll(50):
                    pub.drain_subscriptions()
            return pub.publish(topic, lookup(info["type"]), dict(msg))
        finally:
            pub.close()
            ctx.term()

    def stop(self) -> "RunResult | None":
        """Stop the graph (as SIGTERM would) and wait for its end: its result."""
        self._launcher.request_stop(signal.SIGTERM)
        return self.wait()

    def wait(self, timeout_s: float | None = None) -> "RunResult | None":
        """Wait for the graph's end (None if ``timeout_s`` passes first); Ctrl-C stops it, then raises."""
        try:
            self._done.wait(timeout_s)
        except KeyboardInterrupt:
            self._launcher.request_stop(signal.SIGINT)
            while True:  # a second Ctrl-C must not leave the nodes running
                try:
                    if self._done.wait(0.1):
                        break
                except KeyboardInterrupt:
                    pass
            _LIVE.discard(self)
            raise
        if not self._done.is_set():
            return None
        self._thread.join()
        _LIVE.discard(self)
        if self._error is not None:
            raise self._error
        return RunResult(self.run_dir, self._code if self._code is not None else 1)

    def __enter__(self) -> "LiveGraph":
        return self

    def __exit__(self, *exc) -> None:
        if self.running:
            self.stop()


def start(desc: _launch.LaunchDescription, run_dir: str | None = None, *, runs: str = "runs", transport: str = "ipc",
          start_timeout_s: float = 60.0, report: bool = False) -> LiveGraph:
    """Start ``desc`` with one process per node and return at once, once it runs: a :class:`LiveGraph`. (The
    in-process executor runs on simulated time, as fast as it can: :func:`run` it.)"""
    chosen = launcher(desc, "processes", run_dir, runs=runs, report=report, transport=transport)
    return LiveGraph(chosen, start_timeout_s)


@atexit.register
def _stop_live() -> None:
    for g in list(_LIVE):
        with contextlib.suppress(Exception):
            g.stop()
