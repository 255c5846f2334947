"""The kernel's realtime budget, and the graph's SCHED_FIFO share of it.

Linux gives SCHED_FIFO tasks ``sched_rt_runtime_us`` of every
``sched_rt_period_us`` on each CPU (950 ms of 1 s by default); past that it
throttles every realtime task until the next period. Since 6.12 a second limit
holds whatever those say (:func:`fair_server_share`): the fair server runs the
normal scheduler's tasks for 50 ms of every second on a CPU where FIFO work
left them none, and that CPU's FIFO tasks stop meanwhile. A graph whose FIFO nodes
use more than that freezes all of them at once: on the 2-core machine the CAN
graph's seven FIFO processes used 182 % of the two cores, and every one of them
stopped for 37–50 ms about once a second (the brake watchdog released, the
drivers timed out).

How many FIFO processes a graph may have is no count: the 1 kHz chain is a
pipeline whose nodes wait for each other in poll, so four of them use well
under one core, while one busy helper (the emulated bus's server: 50 % of a
core) can use half the budget alone. So the launcher measures:
:class:`RealtimeBudget` takes the FIFO nodes' CPU time once per window and, when
their share passes ``limit_fraction`` of the budget, names the node to move to
the normal scheduler: the lowest priority first (the logger before the chain),
the busiest among equals, but never one at the graph's highest FIFO priority
(the control chain and the emulated bus it needs: on a loaded machine a bus
server on the normal scheduler delayed frames by over 200 ms). The launcher
demotes it (``demote``), says so, and records it in ``graph.json``; a graph over
the limit with only top-priority nodes left is reported (``over``), not changed.
"""

from __future__ import annotations

import math
import os
import re
from typing import Hashable, NamedTuple

LIMIT_FRACTION = 0.75  # leave a quarter of the budget: the kernel throttles per period, our window is longer
WINDOW_S = 1.0
FAIR_SERVER_DIR = "/sys/kernel/debug/sched/fair_server"  # cpuN/runtime, cpuN/period (ns), when debugfs is mounted
FAIR_SERVER_SINCE = (6, 12)
FAIR_SERVER_DEFAULT_SHARE = 0.05  # the kernel's default: 50 ms of every 1 s


def fair_server_share(debug_dir: str = FAIR_SERVER_DIR, release: str | None = None) -> float:
    """The share of each CPU the kernel keeps for the normal scheduler's tasks however busy its FIFO tasks are:
    Linux 6.12's fair server, a deadline server that runs them for ``runtime`` of every ``period`` when they got
    less (and stops the CPU's FIFO tasks meanwhile). Read from debugfs (the largest over the CPUs) when it is
    mounted; else the default share on a kernel ``release`` (``os.uname().release``) of 6.12 or later, 0 before."""
    shares = []
    try:
        for cpu in os.listdir(debug_dir):
            with open(os.path.join(debug_dir, cpu, "runtime")) as f:
                runtime_ns = int(f.read())
            with open(os.path.join(debug_dir, cpu, "period")) as f:
                period_ns = int(f.read())
            if period_ns > 0:
                shares.append(min(max(runtime_ns / period_ns, 0.0), 1.0))
    except (OSError, ValueError):
        shares = []
    if shares:
        return max(shares)
    m = re.match(r"(\d+)\.(\d+)", os.uname().release if release is None else release)
    return FAIR_SERVER_DEFAULT_SHARE if m and (int(m[1]), int(m[2])) >= FAIR_SERVER_SINCE else 0.0


def kernel_budget_cores(proc_dir: str = "/proc/sys/kernel", cpus: int | None = None,
                        fair_share: float | None = None) -> float:
    """CPUs' worth of SCHED_FIFO time the kernel allows: cores × the smaller of runtime / period and what the fair
    server leaves (``fair_share``: :func:`fair_server_share` when None); inf when neither limits it."""
    share = 1.0
    try:
        with open(os.path.join(proc_dir, "sched_rt_runtime_us")) as f:
            runtime_us = int(f.read())
        with open(os.path.join(proc_dir, "sched_rt_period_us")) as f:
            period_us = int(f.read())
        if runtime_us >= 0 and period_us > 0:  # -1: no throttling
            share = runtime_us / period_us
    except (OSError, ValueError):
        pass
    share = min(share, 1.0 - (fair_server_share() if fair_share is None else fair_share))
    if share >= 1.0:
        return math.inf
    if cpus is None:
        cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return cpus * share


def process_cpu_s(pid: int) -> float | None:
    """User + system CPU seconds of a process (its threads included), None when it is gone."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def is_fifo(pid: int) -> bool:
    try:
        return os.sched_getscheduler(pid) == os.SCHED_FIFO
    except (OSError, AttributeError):
        return False


def demote(pid: int) -> bool:
    """Move a process to the normal scheduler; False when that failed."""
    try:
        os.sched_setscheduler(pid, os.SCHED_OTHER, os.sched_param(0))
        return True
    except (OSError, AttributeError):
        return False


class Share(NamedTuple):
    """The FIFO nodes' CPU use over one window, in cores, and the node to demote (None: within the limit)."""

    cores: float
    demote: Hashable | None
    over: bool = False  # over the limit with nobody left to demote


class RealtimeBudget:
    """Watches the FIFO nodes' share of the kernel's realtime budget (``budget_cores``, from
    :func:`kernel_budget_cores`). Pure: the caller passes time and CPU seconds."""

    def __init__(self, budget_cores: float, limit_fraction: float = LIMIT_FRACTION, window_s: float = WINDOW_S):
        self.budget_cores = float(budget_cores)
        self.limit_cores = self.budget_cores * limit_fraction
        self.window_s = float(window_s)
        self.start_s: float | None = None
        self.start_cpu: dict = {}
        self.peak_cores = 0.0

    def sample(self, now_s: float, fifo: dict) -> Share | None:
        """``fifo``: key → (priority, cumulative CPU s) of every FIFO node now. Once per window: the share
        since the last one and whom to demote; None between windows."""
        if self.start_s is None:
            self.start_s, self.start_cpu = now_s, {k: cpu for k, (_, cpu) in fifo.items()}
            return None
        span = now_s - self.start_s
        if span < self.window_s:
            return None
        used = {k: (cpu - self.start_cpu[k]) / span for k, (_, cpu) in fifo.items() if k in self.start_cpu}
        cores = sum(used.values())
        self.peak_cores = max(self.peak_cores, cores)
        self.start_s, self.start_cpu = now_s, {k: cpu for k, (_, cpu) in fifo.items()}
        if cores <= self.limit_cores or not used:
            return Share(cores, None)
        top = max(fifo[k][0] for k in used)
        helpers = [k for k in used if fifo[k][0] < top]
        if not helpers:
            return Share(cores, None, over=True)
        return Share(cores, min(helpers, key=lambda k: (fifo[k][0], -used[k])), over=True)
