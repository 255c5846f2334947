"""``python -m passive_haptics.graph.outlive [--timeout-s S] MODULE [ARGS...]``: a Python module (its
``main(ARGS)``, or the module as ``__main__`` when it has none) run as the graph's infrastructure (a plain
executable of the launch file, like the emulated CAN bus's server), which outlives the graph's node processes
when the launcher is killed.

The launcher's own stop signals the node modules first and its plain executables after them, because a node's
teardown may still need them: the brake node sends zero current through the CAN bus server. A SIGKILLed
launcher orders nothing: the kernel sends every child its death signal at once (``PR_SET_PDEATHSIG``,
``runner.die_with_parent``), and a bus server that stopped at once would take the brake's zero-current frames
with it. Run through this module, the server takes the same SIGTERM but, when the launcher that started it is
gone, stays up until every node module of graph.json (``PHD_RUN_DIR``) has exited, at most ``--timeout-s`` (5
s), then ends by that SIGTERM as it would have. A SIGTERM from a live launcher's stop (after SIGINT, once the
node modules are stopped) ends it at once, as before. Nothing changes in the module it runs, and no process is
added: the pid the launcher knows is the server's.
"""

from __future__ import annotations

import importlib
import json
import os
import runpy
import signal
import sys
import threading
import time

from passive_haptics.graph.runsecret import given_secret

OUTLIVE_TIMEOUT_S = 5.0  # the longest a node's teardown is waited for (the launcher's stop waits that long by default)
DRAIN_S = 1.0  # after the node modules have exited: the longest the module's own drains are waited for

_drains: list = []


def before_end(drain) -> None:
    """``drain(timeout_s)`` runs after the node modules have exited and before this process ends, when the
    launcher is gone: what the module still owes them (a bus server relays the last frames a node sent before it
    exited: its clients' threads must read them to the end). At most ``DRAIN_S`` for all of them."""
    _drains.append(drain)


def node_module_pids(run_dir: str) -> list[int]:
    """The pids graph.json lists for the graph's node modules (not its plain executables)."""
    try:
        with open(os.path.join(run_dir, "graph.json")) as fh:
            nodes = json.load(fh).get("nodes", [])
    except (OSError, ValueError):
        return []
    return [n["pid"] for n in nodes if n.get("module") and n.get("pid") and n["pid"] != os.getpid()]


def _alive(pid: int) -> bool:
    """``pid`` runs (a zombie has exited: an orphaned one waits for init to reap it)."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):
        return False


def wait_for_exit(pids: list[int], timeout_s: float, interval_s: float = 0.005) -> list[int]:
    """Wait until none of ``pids`` runs, at most ``timeout_s``; the ones still running."""
    end = time.monotonic() + timeout_s
    alive = [p for p in pids if _alive(p)]
    while alive and time.monotonic() < end:
        time.sleep(interval_s)
        alive = [p for p in alive if _alive(p)]
    return alive


LAUNCHER_GONE_WAIT_S = 0.5  # a SIGKILLed launcher's threads end within milliseconds; a live one stays


class Outliver:
    """The SIGTERM handler: at once when no node module runs (the launcher's own stop has stopped them first)
    or when the launcher lives on (a SIGTERM from elsewhere); after the node modules when the launcher is gone.

    Whether the launcher is gone cannot be read from ``getppid()`` when the signal comes: the death signal
    fires when the launcher's thread that started us exits, and the kernel may first hand us to another of
    its threads (the same pid) while they die. So the launcher is watched for a moment instead."""

    def __init__(self, launcher_pid: int, run_dir: str, timeout_s: float):
        self.launcher_pid, self.run_dir, self.timeout_s = launcher_pid, run_dir, timeout_s
        self.waiter: threading.Thread | None = None
        self.done = False

    def on_term(self, signum, frame) -> None:
        if self.done:
            signal.signal(signum, signal.SIG_DFL)  # end by the signal, as without this module
            os.kill(os.getpid(), signum)
            return
        if self.waiter is None:
            self.waiter = threading.Thread(target=self._wait_then_end, args=(signum,), daemon=True)
            self.waiter.start()

    def _wait_then_end(self, signum: int) -> None:
        pids = [p for p in node_module_pids(self.run_dir) if _alive(p)]
        if pids and not wait_for_exit([self.launcher_pid], LAUNCHER_GONE_WAIT_S):  # the launcher is gone
            print(f"outlive: the launcher is gone; staying up until {len(pids)} node processes have exited "
                  f"(at most {self.timeout_s:g} s)", file=sys.stderr, flush=True)
            left = wait_for_exit(pids, self.timeout_s)
            if left:
                print(f"outlive: node pids {left} still run after {self.timeout_s:g} s: stopping anyway",
                      file=sys.stderr, flush=True)
            end = time.monotonic() + DRAIN_S
            for drain in _drains:
                drain(max(0.0, end - time.monotonic()))
        self.done = True
        os.kill(os.getpid(), signum)  # the handler, in the main thread, ends the process


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    usage = "usage: python -m passive_haptics.graph.outlive [--timeout-s S] MODULE [ARGS...]"
    timeout_s = OUTLIVE_TIMEOUT_S
    if argv[:1] == ["--timeout-s"]:
        try:
            timeout_s, argv = float(argv[1]), argv[2:]
        except (IndexError, ValueError):
            argv = []
    if not argv:
        print(f"{usage}\n(--timeout-s: seconds to wait for the node modules, default {OUTLIVE_TIMEOUT_S:g})",
              file=sys.stderr)
        sys.exit(2)
    # run as __main__ (python -m): the module it runs finds this copy under its own name (before_end)
    sys.modules.setdefault("passive_haptics.graph.outlive", sys.modules[__name__])
    given_secret()  # the run's secret out of its pipe at once (graph/runsecret.py), for the module run below
    outliver = Outliver(os.getppid(), os.environ.get("PHD_RUN_DIR", "."), timeout_s)
    signal.signal(signal.SIGTERM, outliver.on_term)
    package = argv[0].rpartition(".")[0]
    if package:
        importlib.import_module(package)
    module = sys.modules.get(argv[0])
    if module is not None and callable(getattr(module, "main", None)):  # its package imported it: no second copy
        sys.exit(module.main(argv[1:]))
    sys.argv = argv
    runpy.run_module(argv[0], run_name="__main__", alter_sys=True)


if __name__ == "__main__":
    main()
