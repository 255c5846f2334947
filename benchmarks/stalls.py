"""Why a realtime node fell silent: a probe of the scheduler's and the hypervisor's accounts, sampled every
millisecond beside a run, and the explanation of each release without a fault from them.

A brake release without a fault is the watchdog finding no command (or no state) for its timeout (10 ms) while
the device samples: one process of the loop did not publish for that long. Four things keep a process silent that
long; the kernel accounts three of them separately:

- **waited for a CPU**: it was runnable but another task had the CPU (``/proc/<pid>/schedstat``, second field:
  time spent waiting on a run queue, ns). On a 2-core machine, other SCHED_FIFO work of equal or higher
  priority, or the kernel's RT throttling of every FIFO task.
- **its vCPU was stolen**: the hypervisor ran something else on the physical CPU (``/proc/stat``, the 8th value of
  a ``cpuN`` line: steal, in USER_HZ ticks of 10 ms). The task counts as running in the guest, so neither of the
  other two shows it; it is accounted on the next tick of that vCPU, hence the window after the silence too.
- **it ran**: its own work took that long (``schedstat`` first field: time on a CPU, ns): a collection of the
  garbage collector, a page fault storm, a slow handler.
- **it overslept**: none of the three: it was asleep (in poll or a sleep to its next tick) and its wake-up came
  late. In a VM, an idle vCPU halts, and the timer interrupt that wakes it waits until the host runs that vCPU
  again; the guest counts that neither as steal nor as run-queue time. ``bench_wakeup.py`` measures how often a
  lone SCHED_FIFO process, with no graph, oversleeps that long on the host.

:class:`StallProbe` is a :class:`bench_loop.CpuSampler` (it is handed to ``run_ours`` in its place) that also
samples, from a thread every ``period_s`` (1 ms), the schedstat of the loop's nodes and the steal of each CPU;
:func:`explain_releases` reads, for each release, the silent node's accounts over the silence. It costs the
machine ~5 % of a core while it runs, so it is opt-in (``bench_faults.py --explain``).
"""

from __future__ import annotations

import threading
import time
from collections import Counter

import numpy as np

from bench_loop import CpuSampler

LOOP_NODES = ("sim_device", "device_emulator", "can_sensing", "planner", "brake")
SILENT_NS = 5_000_000  # a gap between two publications this long is a silence (half the watchdog's 10 ms)
WINDOW_NS = 12_000_000  # what is looked at before a release: the timeout and a little more
STEAL_AFTER_NS = 20_000_000  # steal is accounted at the stolen vCPU's next ticks


def cpu_steal_ticks() -> tuple[int, ...]:
    """Each CPU's steal so far, in USER_HZ ticks (/proc/stat)."""
    with open("/proc/stat") as fh:
        return tuple(int(line.split()[8]) for line in fh if line.startswith("cpu") and line[3].isdigit())


def _schedstat(pid: int) -> tuple[int, int] | None:
    try:
        with open(f"/proc/{pid}/schedstat") as fh:
            ran, waited, _ = fh.read().split()
        return int(ran), int(waited)
    except (OSError, ValueError):
        return None


class StallProbe(CpuSampler):
    """A CpuSampler that also samples, every ``period_s``, each loop node's schedstat and each CPU's steal."""

    def __init__(self, period_s: float = 0.001):
        super().__init__()
        self.period_s = period_s
        self.pids: dict[str, int] = {}
        self.t_ns: list[int] = []
        self.steal: list[tuple[int, ...]] = []
        self.sched: dict[str, list[tuple[int, int, int]]] = {}  # node: (t_ns, ran_ns, waited_ns)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._t = np.zeros(0, dtype=np.int64)
        self._s = np.zeros((0, 0), dtype=np.int64)
        self._sched: dict[str, np.ndarray] = {}

    def sample(self, pids: dict[str, int]) -> None:
        super().sample(pids)
        if pids and not self.pids:
            self.pids = {n: p for n, p in pids.items() if n in LOOP_NODES}
            self._thread = threading.Thread(target=self._run, daemon=True)
            self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            now = time.monotonic_ns()
            self.t_ns.append(now)
            self.steal.append(cpu_steal_ticks())
            for name, pid in self.pids.items():
                s = _schedstat(pid)
                if s is not None:
                    self.sched.setdefault(name, []).append((now, *s))
            time.sleep(self.period_s)

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2)
        # the samples as arrays once: every explained release and random instant looks them up
        self._t = np.asarray(self.t_ns, dtype=np.int64)
        self._s = np.asarray(self.steal, dtype=np.int64).reshape(len(self.t_ns), -1)
        self._sched = {n: np.asarray(rows, dtype=np.int64).reshape(-1, 3) for n, rows in self.sched.items()}

    def delta(self, node: str, t0: int, t1: int) -> tuple[int, int] | None:
        """(ran, waited) ns of a node between the samples nearest before t0 and after t1 (after :meth:`stop`)."""
        rows = self._sched.get(node)
        if rows is None or not len(rows):
            return None
        i = max(int(np.searchsorted(rows[:, 0], t0)) - 1, 0)
        j = min(int(np.searchsorted(rows[:, 0], t1)), len(rows) - 1)
        return int(rows[j, 1] - rows[i, 1]), int(rows[j, 2] - rows[i, 2])

    def steal_ticks(self, t0: int, t1: int) -> int:
        """Steal ticks (10 ms each) accounted on any CPU between t0 and t1 (after :meth:`stop`)."""
        if len(self._t) < 2:
            return 0
        i = max(int(np.searchsorted(self._t, t0)) - 1, 0)
        j = min(int(np.searchsorted(self._t, t1)), len(self._t) - 1)
        return int((self._s[j] - self._s[i]).sum())

    def steal_share(self) -> float:
        """The machine's steal over the probe's samples, as a fraction of all CPUs' time."""
        if len(self.t_ns) < 2:
            return 0.0
        ticks = sum(self.steal[-1]) - sum(self.steal[0])
        return ticks * 0.01 / ((self.t_ns[-1] - self.t_ns[0]) / 1e9 * len(self.steal[0]))


def _max_gap(stamps: np.ndarray, t0: int, t1: int) -> int:
    """The longest stretch of [t0, t1] without a stamp (the stamp before t0 counts)."""
    i = max(int(np.searchsorted(stamps, t0)) - 1, 0)
    j = int(np.searchsorted(stamps, t1, side="right"))
    s = np.append(stamps[i:j], t1)
    return int(np.diff(s).max()) if len(s) > 1 else t1 - t0


def explain_releases(releases: list[tuple[int, str]], states_ns: np.ndarray, commands_ns: np.ndarray,
                     probe: StallProbe | None, device_node: str = "sim_device") -> dict:
    """Each release (stamp_ns, reason): which publisher fell silent before it (the device: no joint_state for
    SILENT_NS; else the planner: no brake_command), and, with a probe, why: ``waited_for_cpu``,
    ``vcpu_stolen``, ``ran`` (its own work) or ``overslept`` (none of those: it was asleep, and its wake-up came late). Counts by (silent node, cause), and the rows."""
    states_ns, commands_ns = np.sort(states_ns), np.sort(commands_ns)
    rows, counts = [], Counter()
    for t, reason in releases:
        device_gap = _max_gap(states_ns, t - WINDOW_NS, t)
        planner_gap = _max_gap(commands_ns, t - WINDOW_NS, t)
        silent = device_node if device_gap > SILENT_NS else "planner" if planner_gap > SILENT_NS else "brake"
        row = {"stamp_ns": int(t), "reason": reason, "silent": silent,
               "device_gap_ms": device_gap / 1e6, "planner_gap_ms": planner_gap / 1e6}
        cause = "unprobed"
        if probe is not None:
            gap_ns = max(device_gap if silent == device_node else planner_gap, SILENT_NS)
            d = probe.delta(silent, t - gap_ns, t)
            steal = probe.steal_ticks(t - gap_ns, t + STEAL_AFTER_NS)
            row["steal_ticks"] = steal
            if d is not None:
                row["ran_ms"], row["waited_ms"] = d[0] / 1e6, d[1] / 1e6
            if d is not None and d[1] >= SILENT_NS:
                cause = "waited_for_cpu"
            elif d is not None and d[0] >= SILENT_NS:
                cause = "ran"  # before steal: a stolen vCPU's time is not the task's run time
            elif steal:
                cause = "vcpu_stolen"
            else:
                cause = "overslept"  # asleep past its wake-up: the timer or message reached it late
        row["cause"] = cause
        rows.append(row)
        counts[f"{silent}:{cause}"] += 1
    return {"by_cause": dict(counts), "releases": rows}


FREEZE_NS = 20_000_000  # a graph freeze: this long without any per-tick message from any node, device included
AFTER_FREEZE_NS = 20_000_000  # a release this soon after a freeze's end answers it (the brake looks once it runs again)


def graph_freezes(stamps_ns: np.ndarray, min_ns: int = FREEZE_NS) -> np.ndarray:
    """The stretches of at least ``min_ns`` in which no message was stamped (``stamps_ns``: every per-tick topic
    of a run, the device's own ``device_truth`` included): rows of (start_ns, length_ns), in time order. Not one
    node's silence: the device and the host's chain alike did not run (a freeze of the machine's FIFO work)."""
    s = np.unique(np.asarray(stamps_ns, dtype=np.int64))
    if len(s) < 2:
        return np.zeros((0, 2), dtype=np.int64)
    d = np.diff(s)
    i = np.flatnonzero(d >= min_ns)
    return np.stack([s[i], d[i]], axis=1)


def releases_in_freezes(releases: list[tuple[int, str]], freezes: np.ndarray,
                        after_ns: int = AFTER_FREEZE_NS) -> int:
    """How many releases (stamp_ns, reason) came during a freeze or within ``after_ns`` of its end."""
    if not len(freezes):
        return 0
    start, end = freezes[:, 0], freezes[:, 0] + freezes[:, 1] + after_ns
    return sum(bool(np.any((start <= t) & (t <= end))) for t, _ in releases)


# the chain in order, each with the topic it publishes per tick: the first one silent before a release is the one
# the release waited for (a node after it starves because of it)
CHAIN = (("device", "device_truth"), ("sensing", "joint_state"), ("planner", "brake_command"))


def silent_before(releases: list[tuple[int, str]], stamps: dict[str, np.ndarray]) -> Counter:
    """For each release (stamp_ns, reason), the first publisher of the chain that had been silent for SILENT_NS
    within WINDOW_NS before it: ``device`` (the device's own ticks, ``device_truth``: sim_device or the CAN
    boards' emulator), ``sensing`` (``joint_state`` while the device ticked: on CAN the bus and can_sensing),
    ``planner`` (``brake_command``), else ``brake`` (the brake itself, or a driver's status frames: driver_lost);
    counted as "reason@node". ``stamps``: topic -> sorted stamps."""
    out = Counter()
    for t, reason in releases:
        node = next((n for n, topic in CHAIN if _max_gap(stamps[topic], t - WINDOW_NS, t) > SILENT_NS), "brake")
        out[f"{reason}@{node}"] += 1
    return out


def chance_of_steal(probe: StallProbe, t0: int, t1: int, n: int = 2000, seed: int = 0) -> float:
    """The share of random instants in [t0, t1] whose window would find steal as :func:`explain_releases`
    does for a release (of ``SILENT_NS``): the rate at which 'vcpu_stolen' would be said by chance."""
    rng = np.random.default_rng(seed)
    ts = rng.integers(t0 + WINDOW_NS, max(t1 - STEAL_AFTER_NS, t0 + WINDOW_NS + 1), n)
    return float(np.mean([probe.steal_ticks(int(t) - SILENT_NS, int(t) + STEAL_AFTER_NS) > 0 for t in ts]))
