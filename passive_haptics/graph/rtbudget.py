"""The kernel's realtime budget, and the graph's SCHED_FIFO share of it.

Linux gives SCHED_FIFO tasks ``sched_rt_runtime_us`` of every
``sched_rt_period_us`` on each CPU (950 ms of 1 s by default); past that it
throttles every realtime task until the next period. A graph whose FIFO nodes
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
from typing import Hashable, NamedTuple

LIMIT_FRACTION = 0.75  # leave a quarter of the budget: the kernel throttles per period, our window is longer
WINDOW_S = 1.0


def kernel_budget_cores(proc_dir: str = "/proc/sys/kernel", cpus: int | None = None) -> float:
    """CPUs' worth of SCHED_FIFO time the kernel allows: cores × runtime / period (inf when unlimited or unknown)."""
    try:
        with open(os.path.join(proc_dir, "sched_rt_runtime_us")) as f:
            runtime_us = int(f.read())
        with open(os.path.join(proc_dir, "sched_rt_period_us")) as f:
            period_us = int(f.read())
    except (OSError, ValueError):
        return math.inf
    if runtime_us < 0 or period_us <= 0:
        return math.inf  # -1: no throttling
    if cpus is None:
        cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return cpus * runtime_us / period_us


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
