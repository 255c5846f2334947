"""Process entry point of a node: ``python -m passive_haptics.graph.runner CONFIG.json``.

The launcher writes the config; this module loads the node class, ties the
process's life to the launcher's and runs the loop.
"""

from __future__ import annotations

import ctypes
import importlib
import os
import signal
import sys

import zmq

from passive_haptics.graph.bus import gate_peers
from passive_haptics.graph.executors import ProcessExecutor
from passive_haptics.graph.node import NodeConfig, find_node_class
from passive_haptics.graph.runsecret import given_secret


def die_with_parent(sig: int = signal.SIGTERM) -> None:
    """Ask the kernel to signal us when the launcher dies, so no node outlives it."""
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, int(sig), 0, 0, 0)  # PR_SET_PDEATHSIG
    except OSError:
        pass


def set_realtime_priority(priority: int) -> str:
    """SCHED_FIFO at ``priority`` for a control-loop node, so the 1 kHz chain preempts logging and
    other work on a busy machine. Needs CAP_SYS_NICE (root); otherwise the node runs on the normal
    scheduler and says so. Nodes block in poll, but FIFO nodes together can exceed the kernel's realtime
    budget: the launcher watches their share (``passive_haptics.graph.rtbudget``)."""
    if priority <= 0:
        return ""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        return ""
    except (OSError, AttributeError) as exc:
        return f"realtime_priority {priority} not applied ({exc}); running on the normal scheduler"


def set_cpus(cpus) -> str:
    """Pin this process to ``cpus`` (a launch file's ``realtime_cpus``), before the node creates its threads
    (ZeroMQ's I/O thread inherits it). A 1 kHz chain on one CPU hands each message to the next process
    without waking another CPU: on the 2-core machine that took the sim graph from 0.84 to 0.58 cores
    (docs/performance.md)."""
    if not cpus:
        return ""
    try:
        os.sched_setaffinity(0, set(cpus))
        for tid in os.listdir("/proc/self/task"):  # the threads already there (numpy's BLAS pool, started at import)
            os.sched_setaffinity(int(tid), set(cpus))
        return ""
    except (OSError, AttributeError) as exc:
        return f"realtime_cpus {','.join(map(str, cpus))} not applied ({exc}); running on any CPU"


def resolve_module(name: str) -> str:
    """A bare node name refers to ``passive_haptics.nodes.<name>``; a dotted path is used as is."""
    return name if "." in name else f"passive_haptics.nodes.{name}"


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1:
        print("usage: python -m passive_haptics.graph.runner CONFIG.json", file=sys.stderr)
        return 2
    config = NodeConfig.load(argv[0])
    given_secret()  # the run's secret out of its pipe at once: a pipe left open is readable through /proc/PID/fd
    parent = os.getppid()
    die_with_parent()
    if os.getppid() != parent:  # the launcher died before prctl took effect
        return 1
    cpus = [int(c) for c in os.environ.get("PHD_CPUS", "").split(",") if c]
    warning = " ".join(w for w in (set_cpus(cpus), set_realtime_priority(int(os.environ.get("PHD_REALTIME_PRIORITY", "0") or 0))) if w)
    gate_peers()  # this process's ipc publishers admit each connection in its handshake (graph/bus.py PeerGate)
    module = importlib.import_module(resolve_module(config.module))
    node = find_node_class(module)(config)
    if warning:
        node.warn(warning)
    try:
        return ProcessExecutor(node).run()
    finally:
        # the node has stopped: the launcher's SIGINT to a node that ended on its own (a lost CAN bus) must
        # not cut the delivery below short with a KeyboardInterrupt; SIGTERM, its escalation, still ends it
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        # what the node's publishers still hold goes out within their LINGER: pyzmq does not terminate the
        # context at interpreter exit, and a process that exits with messages queued loses them (248 of a
        # 388-message replay at rate 0, with two CPU burners beside it)
        zmq.Context.instance().destroy()


if __name__ == "__main__":
    sys.exit(main())
