"""The garbage collector's pauses in a node process: kept off the control loop, and measured.

CPython's cyclic collector stops the process for as long as it takes to traverse a generation. The
youngest two are small and take microseconds; a full (generation-2) collection traverses every tracked
container of the process, and a node's heap after its imports (numpy, msgpack, zmq, the library and its
tables: ~30,000–40,000 objects) took 7–13 ms to traverse on the project's 2-core machine (``gc.collect()``
timed after importing the planner node), up to ~45 ms while the machine was loaded: longer than the brake's
10 ms command timeout. A full collection comes when enough objects have survived the younger two (CPython
3.11: after ten generation-1 collections, and only while the objects waiting are a quarter of those already
old): rarely in a node whose loop frees what it allocates (none in the control nodes in 60 s runs at 1 kHz),
but nothing bounds when, and any node that keeps objects (a queue that grows while the machine is busy)
brings one on.

:func:`freeze_setup_heap` (called by the runtime once a node's setup is done, before its loop) collects
once and moves every object alive then into CPython's permanent generation (``gc.freeze``): those
objects live as long as the process anyway, and no later collection traverses them, so a full
collection scans only what the loop itself keeps (a few thousand objects at most: well under 1 ms).
Cycles created after it are still collected; nothing is disabled. It is for a process that runs one
node to its end: the in-process executor does not call it, since a process that runs many graphs
one after another would keep every frozen graph's objects for good.

:class:`GcPauses` measures what is left, through ``gc.callbacks``: every collection's duration, per
generation, for the node's ``node_status`` counters (``gc_full_collections``, ``gc_max_pause_us``).
"""

from __future__ import annotations

import gc
import time


def freeze_setup_heap() -> int:
    """Collect once, then freeze what is alive (never traversed again). Returns the number of objects frozen."""
    gc.collect()
    gc.freeze()
    return gc.get_freeze_count()


class GcPauses:
    """Counts the collector's runs and keeps the longest pause, from the moment it is :meth:`start`-ed."""

    def __init__(self) -> None:
        self.full_collections = 0  # generation-2 collections
        self.max_pause_ns = 0  # the longest collection of any generation
        self.max_full_pause_ns = 0
        self._t0 = 0

    def _on_gc(self, phase: str, info: dict) -> None:
        if phase == "start":
            self._t0 = time.perf_counter_ns()
            return
        pause = time.perf_counter_ns() - self._t0
        if pause > self.max_pause_ns:
            self.max_pause_ns = pause
        if info.get("generation") == 2:
            self.full_collections += 1
            if pause > self.max_full_pause_ns:
                self.max_full_pause_ns = pause

    def start(self) -> "GcPauses":
        gc.callbacks.append(self._on_gc)
        return self

    def stop(self) -> None:
        if self._on_gc in gc.callbacks:
            gc.callbacks.remove(self._on_gc)

    def counters(self) -> dict[str, int]:
        """The node_status counters (none before the first collection)."""
        out = {}
        if self.full_collections:
            out["gc_full_collections"] = self.full_collections
        if self.max_pause_ns:
            out["gc_max_pause_us"] = self.max_pause_ns // 1000
        return out
