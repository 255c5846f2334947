"""Helpers for process-level tests: start a real graph with `phd launch`, read its manifest, stop it.

Every graph runs in its own run directory; the tests kill only the processes
they started, by pid (the launcher, then any node pid its manifest names).
"""

from __future__ import annotations

import contextlib
import json
import os
import secrets
import signal
import subprocess
import sys
import textwrap
import time

import zmq

from passive_haptics.graph.bus import Subscriber
from passive_haptics.messages import NodeStatus, decode

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def phd(*args: str, timeout: float = 60, cwd: str | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "passive_haptics.cli", *args], capture_output=True, text=True,
                          timeout=timeout, cwd=cwd or REPO)


def phd_together(commands: list[list[str]], timeout: float = 60) -> list[subprocess.CompletedProcess]:
    """`phd ARGS` for each of ``commands``, all started at once (independent runs side by side), each
    waited for within ``timeout``: their results in the same order."""
    procs = [subprocess.Popen([sys.executable, "-m", "passive_haptics.cli", *args], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True, cwd=REPO) for args in commands]
    results = []
    try:
        for _args, p in zip(commands, procs):
            out, err = p.communicate(timeout=timeout)
            results.append(subprocess.CompletedProcess(p.args, p.returncode, out, err))
    finally:
        for p in procs:  # only if one timed out: the others are killed, not left running
            if p.poll() is None:
                p.kill()
                p.communicate()
    return results


def phd_here(*args: str) -> subprocess.CompletedProcess:
    """`phd ARGS` by the CLI's main() in this process, as a subprocess would show it: the exit code (argparse's
    SystemExit too), stdout, and stderr with every Python warning raised written to it (as the interpreter
    would print it; another package's DeprecationWarning is not, as by the interpreter's default filters), on an 80-column help. For the commands that start no graph: no interpreter start-up per call."""
    import contextlib
    import io
    import warnings

    from passive_haptics.cli.main import main

    out, err = io.StringIO(), io.StringIO()
    columns = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = "80"  # what a subprocess with a captured stdout formats for
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err), \
                warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            # as the interpreter: another package's DeprecationWarning is not shown (matplotlib 3.7 under
            # pyparsing 3.3, make check-min); the project's own always is
            warnings.filterwarnings("ignore", category=DeprecationWarning)
            warnings.filterwarnings("always", category=DeprecationWarning, module=r"(passive_haptics|nodes|messages)(\.|$)")
            try:
                code = main(list(args))
            except SystemExit as exc:
                code = 0 if exc.code is None else exc.code if isinstance(exc.code, int) else 1
    finally:
        if columns is None:
            del os.environ["COLUMNS"]
        else:
            os.environ["COLUMNS"] = columns
    for w in caught:
        err.write(warnings.formatwarning(w.message, w.category, w.filename, w.lineno))
    return subprocess.CompletedProcess(["phd", *args], code, out.getvalue(), err.getvalue())


def run_inproc(launch_file: str, run_dir: str, *arguments: str) -> tuple[int, str]:
    """A graph run in this process (the in-process executor) without its post-run report: (exit code, stdout)."""
    return run_here(launch_file, run_dir, *arguments, inproc=True)


def run_processes(launch_file: str, run_dir: str, *arguments: str) -> tuple[int, str]:
    """A graph run to its end with one process per node, launched from this process (the launcher `phd launch`
    builds) without its post-run report (a `phd report` child the tests that read the log do not need):
    (exit code, stdout)."""
    return run_here(launch_file, run_dir, *arguments, inproc=False)


def run_here(launch_file: str, run_dir: str, *arguments: str, inproc: bool) -> tuple[int, str]:
    """A graph run to its end by ``api.run`` from this process: (exit code, what the launcher printed)."""
    import contextlib
    import io

    from passive_haptics import api
    from passive_haptics.graph.launch import parse_overrides

    desc = api.LaunchDescription.load(launch_file, run_dir=run_dir, **parse_overrides(list(arguments)))
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        result = api.run(desc, "inproc" if inproc else "processes", run_dir, quiet=False, console=None)
    return result.exit_code, out.getvalue()


def write(path: str, text: str) -> str:
    os.makedirs(os.path.dirname(path), exist_ok=True)
    with open(path, "w") as fh:
        fh.write(textwrap.dedent(text))
    return path


def pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # a zombie still answers kill(0): look at its state
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().split(")")[-1].split()[0] != "Z"
    except OSError:
        return False


def wait_for(predicate, timeout: float, interval: float = 0.05, what: str = "condition"):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = predicate()
        if value:
            return value
        time.sleep(interval)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


class Graph:
    """A `phd launch` subprocess; use as a context manager. Without its post-run step (`--no-report`: the
    report's plots take seconds) unless ``report``."""

    def __init__(self, launch_file: str, run_dir: str, *arguments: str, transport: str = "ipc", report: bool = False):
        self.launch_file, self.run_dir, self.transport = launch_file, run_dir, transport
        self.arguments = arguments if report else (*arguments, "--no-report")
        self.proc: subprocess.Popen | None = None
        self.seen_pids: set[int] = set()
        # the run's secret, given to the launcher as it gives it to its children (graph/runsecret.py): what a
        # test that plays a member of the run (member_bus) needs
        self.secret = secrets.token_urlsafe(24)

    def __enter__(self) -> "Graph":
        from passive_haptics.graph.runsecret import child_env, secret_pipe

        fd = secret_pipe(self.secret)
        try:
            self.proc = subprocess.Popen(
                [sys.executable, "-m", "passive_haptics.cli", "launch", self.launch_file, *self.arguments,
                 "--run-dir", self.run_dir, "--no-console", "--transport", self.transport],
                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO, start_new_session=True,
                env=child_env(dict(os.environ), fd), pass_fds=(fd,))
        finally:
            os.close(fd)
        return self

    def manifest(self) -> dict | None:
        try:
            with open(os.path.join(self.run_dir, "graph.json")) as fh:
                m = json.load(fh)
        except (OSError, json.JSONDecodeError):
            return None
        self.seen_pids.update(n["pid"] for n in m["nodes"] if n["pid"])
        return m

    def wait_running(self, timeout: float = 30) -> dict:
        def running():
            if self.proc.poll() is not None:
                out, err = self.proc.communicate()
                raise AssertionError(f"launcher exited early with {self.proc.returncode}:\n{out}\n{err}")
            m = self.manifest()
            return m if m and m["state"] == "running" else None

        return wait_for(running, timeout, what="graph running")

    def node_pid(self, name: str) -> int:
        return next(n["pid"] for n in self.manifest()["nodes"] if n["name"] == name)

    def interrupt(self, timeout: float = 30) -> tuple[int, str, str]:
        self.proc.send_signal(signal.SIGINT)
        out, err = self.proc.communicate(timeout=timeout)
        self.manifest()
        return self.proc.returncode, out, err

    def wait(self, timeout: float = 60) -> tuple[int, str, str]:
        out, err = self.proc.communicate(timeout=timeout)
        self.manifest()
        return self.proc.returncode, out, err

    def __exit__(self, *exc) -> None:
        if self.proc and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.communicate(timeout=20)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.communicate()
        self.manifest()
        for pid in self.seen_pids:  # only what this graph started
            if pid_alive(pid):
                os.kill(pid, signal.SIGKILL)


def member_bus(manifest: dict, secret: str):
    """A python-can bus on the run's emulated CAN bus, as a member of the run (its secret, ``Graph.secret``):
    what a test that injects frames, or plays a foreign board, opens."""
    import can

    member = next(n for n in manifest["nodes"] if n["params"].get("can_channel"))  # any node on the bus
    channel = member["params"]["can_channel"].rstrip("/")
    return can.Bus(interface="remote", channel=f"{channel}/{secret}", bitrate=1_000_000)


@contextlib.contextmanager
def above_the_graph(priority: int = 60):
    """This thread on SCHED_FIFO above the graph's control nodes (50) while the block runs, where permitted (root,
    as in CI): a test that must act on what the graph does *now* (a fresh message) keeps up with a 1 kHz graph that
    would otherwise starve it on a loaded 2-core machine; elsewhere the normal scheduler, as before."""
    try:
        before = os.sched_getscheduler(0), os.sched_getparam(0)
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (AttributeError, OSError):
        yield
        return
    try:
        yield
    finally:
        os.sched_setscheduler(0, before[0], before[1])


def shutdown_bus(bus) -> None:
    """Shut down a member bus, also once the run's bus server has gone: the socket is closed already and only the
    bus's own state is left (else python-can's ``__del__`` tries again and warns)."""
    import can

    try:
        bus.shutdown()
    except OSError:
        can.BusABC.shutdown(bus)


def first_message(endpoint: str, topic: str, mtype, timeout: float = 10, predicate=lambda m: True,
                  what: str = "") -> dict:
    """The first message on ``topic`` read from ``endpoint`` (decoded as ``mtype``) that satisfies ``predicate``:
    what a test waits on instead of sleeping for a guessed time."""
    ctx = zmq.Context.instance()
    sub = Subscriber(ctx)
    sub.connect(endpoint)
    sub.subscribe(topic)
    try:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if sub.sock.poll(100):
                for _, payload in sub.recv_pending():
                    msg = decode(payload, mtype)
                    if predicate(msg):
                        return msg
        raise AssertionError(f"no matching {what or topic} within {timeout} s")
    finally:
        sub.close()


def node_status(endpoint: str, node: str, timeout: float = 10, predicate=lambda s: True) -> dict:
    """The first NodeStatus of ``node`` read from its endpoint that satisfies ``predicate``."""
    return first_message(endpoint, "node_status", NodeStatus, timeout, lambda s: s["node"] == node and predicate(s),
                         what=f"node_status from {node}")


def curve_node_status(manifest: dict, node: str, timeout: float = 30, predicate=lambda s: True) -> dict:
    """``node_status`` of a CURVE graph: read as the run's own tools read it, with the graph's key pair."""
    from passive_haptics.graph.auth import stop_authenticator
    from passive_haptics.graph.client import Subscription

    ctx = zmq.Context()  # a context admits one graph's keys: one of its own per look
    sub = Subscription(manifest, ["node_status"], duration_s=timeout, context=ctx)
    try:
        for item in sub:
            if item is not None and item[1]["node"] == node and predicate(item[1]):
                return item[1]
    finally:
        sub.close()
        stop_authenticator(ctx)
        ctx.term()
    raise AssertionError(f"no matching node_status from {node} within {timeout} s")


class TopicListener:
    """Every message on ``topic`` from ``endpoint``, collected in a thread from now until ``stop()``: what a
    test reads a node's last words from when the graph's logger stops at the same time as the node."""

    def __init__(self, endpoint: str, topic: str, mtype):
        import threading

        self.messages: list[dict] = []
        self._stop = threading.Event()
        self._sub = Subscriber(zmq.Context.instance())
        self._sub.connect(endpoint)
        self._sub.subscribe(topic)
        self._mtype = mtype
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            if self._sub.sock.poll(50):
                self.messages.extend(decode(p, self._mtype) for _, p in self._sub.recv_pending())

    def stop(self) -> list[dict]:
        """Stop, once everything the socket holds is read (a loaded test falls behind its publisher), and the
        messages heard."""
        self._stop.set()
        self._thread.join(timeout=10)
        while self._sub.sock.poll(100):
            self.messages.extend(decode(p, self._mtype) for _, p in self._sub.recv_pending(100000))
        self._sub.close()
        return self.messages


class BusListener:
    """Every frame of the run's emulated CAN bus, read by a member of the run (``member_bus``) in a thread from
    now until ``stop()``, each with the test's monotonic time of receipt: what a test reads the brake's last
    frames from when every node of the run, the logger and the CAN recorder included, stops at once."""

    def __init__(self, manifest: dict, secret: str):
        import threading

        self.frames: list[tuple[int, object]] = []
        self._stop = threading.Event()
        self._bus = member_bus(manifest, secret)
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                msg = self._bus.recv(timeout=0.05)
            except Exception:  # the bus server ended (it outlives the run's nodes only)
                return
            if msg is not None:
                self.frames.append((time.monotonic_ns(), msg))

    def stop(self, until_closed_s: float = 0.0) -> list[tuple[int, object]]:
        """The frames heard; with ``until_closed_s``, once the server has closed the connection (it relays
        what its clients sent to the end first), at most that long."""
        if until_closed_s:
            self._thread.join(timeout=until_closed_s)
        self._stop.set()
        self._thread.join(timeout=10)
        shutdown_bus(self._bus)
        return self.frames
