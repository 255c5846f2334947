"""Executors: what runs a node's loop. A node (graph/node.py) is the entity: declared ports, parameters,
sockets, timers, handlers; an executor drives it through its public interface — ``setup``, ``wired``,
``start_running``, ``dispatch``, ``run_timers``, ``publish_status``, ``teardown``, ``close``, ``request_stop``, and its
``subscriber``, ``quiet_subscriber``, ``publisher``, ``timers``, ``readers``, ``socket_watch``,
``stop_requested``, ``started`` — never through its private members (tests/test_layers.py), as rclpy's executors
read a node's entity lists.

- :class:`ProcessExecutor`: one node in its own process (``graph.runner``), a blocking ZeroMQ poll loop on
  the wall clock, stopped by SIGINT/SIGTERM or ``request_stop``.
- :class:`InprocExecutor`: every node of a graph in one process on simulated time, scheduled by
  ``graph.inproc`` (its bus, its simulated time, its launcher); the node test harness uses it too.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import time
import traceback

import zmq

from passive_haptics.graph.gcpause import GcPauses, freeze_setup_heap
from passive_haptics.graph.node import Node, last_error, to_stderr

# A signal only sets a flag (it never interrupts a callback half-way), and wakes the
# poll through a wakeup pipe so a stop is seen at once (a brake node's teardown zero
# must reach the recorder before it stops draining); poll returns at least this often anyway.
MAX_POLL_MS = 50


class ProcessExecutor:
    """One node, the only one of its process: its loop on a ZeroMQ poller, its signals, its stop."""

    def __init__(self, node: Node):
        self.node = node

    def run(self) -> int:
        """Set up, then loop until SIGINT/SIGTERM or request_stop(). Returns the exit code."""
        node = self.node
        signalled = False  # the stop came from SIGINT/SIGTERM (the launcher), not from request_stop

        def on_signal(signum, frame):
            nonlocal signalled
            node.request_stop()
            signalled = True

        old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
        poller = zmq.Poller()
        poller.register(node.subscriber.sock, zmq.POLLIN)
        if node.publisher is not None:
            poller.register(node.publisher.sock, zmq.POLLIN)
        wake_r, wake_w = os.pipe()
        os.set_blocking(wake_r, False)
        os.set_blocking(wake_w, False)
        try:
            old_wakeup = signal.set_wakeup_fd(wake_w)  # the signal writes a byte: poll returns at once
        except ValueError:  # not the main thread: the flag is seen within MAX_POLL_MS
            old_wakeup = None
        poller.register(wake_r, zmq.POLLIN)
        monitors = dict(node.socket_watch.monitors)
        for mon in monitors:
            poller.register(mon, zmq.POLLIN)
        code = None
        quiet = node.quiet_subscriber
        try:
            node.setup()
            # what setup built lives as long as the process: no collection traverses it again (gcpause.py)
            freeze_setup_heap()
            node.gc_pauses = GcPauses().start()
            readers = {(s if isinstance(s, int) else s.fileno()): cb for s, cb in node.readers}
            for fd in readers:
                poller.register(fd, zmq.POLLIN)
            node.publish_status()
            while not node.stop_requested:
                if not node.started and node.wired():
                    if node.state != "ready":
                        node.state = "ready"
                        node.on_ready()
                        node.publish_status()  # the launcher starts the graph once all are ready
                    if not node.config.control_endpoint:
                        node.start_running()
                timeout_ms, precise_ns = self._poll_timeout()
                events = dict(poller.poll(timeout_ms))
                if node.stop_requested:
                    break
                if wake_r in events:
                    os.read(wake_r, 512)
                if node.publisher is not None and node.publisher.sock in events:
                    node.publisher.drain_subscriptions()
                for mon, subscribing in monitors.items():
                    if mon in events:
                        node.socket_watch.read(mon, subscribing)
                if node.socket_watch.lost:
                    node.publishers_lost()
                if readers:
                    for fd, cb in readers.items():
                        if fd in events:
                            _read(node, fd, cb)
                if quiet is not None and quiet.readable():
                    node.dispatch(quiet.recv_pending())  # before what woke the node: it reads the newest values
                if node.subscriber.sock in events:
                    node.dispatch(node.subscriber.recv_pending())
                elif precise_ns is not None:
                    remaining = precise_ns - node.clock.now_ns()
                    if 0 < remaining < 2_000_000:
                        time.sleep(remaining / 1e9)
                    if quiet is not None and quiet.readable():
                        node.dispatch(quiet.recv_pending())  # what came while sleeping, for the timer
                node.run_timers()
        except Exception:
            node.info = last_error()  # in the final node_status too: its stderr may be on a full disk
            to_stderr(traceback.format_exc())
            code = 1
        finally:
            node.state = "stopping"
            if node.stop_requested and not signalled:
                # it ends on its own (request_stop): said before its teardown, so that a launcher stops the
                # rest of the graph while this node still serves what they need to stop (an emulated bus)
                try:
                    node.publish_status()
                except Exception:
                    pass
            poller.unregister(wake_r)  # a second signal must not end the drain of the backlog
            if node.drain_on_stop_s > 0 and code is None:
                self._drain_backlog(poller)
            try:
                node.teardown()
            except Exception:
                node.info = last_error()
                to_stderr(traceback.format_exc())
                code = 1
            try:
                node.publish_status()
            except Exception:
                pass
            if node.gc_pauses is not None:
                node.gc_pauses.stop()
            if old_wakeup is not None:
                signal.set_wakeup_fd(old_wakeup)
            os.close(wake_r)
            os.close(wake_w)
            node.close()
            # last: a stop signal during the teardown (the launcher's, to a node that ended on its own) only
            # sets the flag, rather than a KeyboardInterrupt out of a socket's close
            for s, h in old.items():
                signal.signal(s, h)
        return node.exit_code if code is None else code

    def _drain_backlog(self, poller) -> None:
        node = self.node
        end = time.monotonic() + node.drain_on_stop_s
        while time.monotonic() < end and dict(poller.poll(20)).get(node.subscriber.sock):
            node.dispatch(node.subscriber.recv_pending())

    def _poll_timeout(self) -> tuple[int, int | None]:
        """Milliseconds to block in poll, and the deadline to sleep to when a precise timer is next."""
        node = self.node
        nxt = None
        for t in node.timers:  # every loop pass: no list, no lambda
            if t.active and (nxt is None or t.next_ns < nxt.next_ns):
                nxt = t
        return _timeout_to(nxt, node.clock.now_ns())


def _read(node: Node, fd: int, callback) -> None:
    """A node's reader callback (add_reader): a failure is counted and said, the loop goes on."""
    try:
        callback()
    except Exception:
        node.counters["handler_errors"] += 1
        node.warn(f"reader callback failed:\n{traceback.format_exc()}", key=f"reader:{fd}")


def _timeout_to(nxt, now_ns: int) -> tuple[int, int | None]:
    """Poll's timeout (ms) toward the timer ``nxt`` (None: none), and the deadline to sleep to if it is precise."""
    if nxt is None:
        return MAX_POLL_MS, None
    remaining_ns = nxt.next_ns - now_ns
    if remaining_ns <= 0:
        return 0, None
    if nxt.precise:
        # wake up to 1 ms early, then sleep the rest: poll only has ms resolution
        return max(0, remaining_ns // 1_000_000 - 1), nxt.next_ns
    return min(MAX_POLL_MS, -(-remaining_ns // 1_000_000)), None


class InprocExecutor:
    """The nodes of one graph in this process, on simulated time: their set-up, readiness, wake-ups, timers and
    stop, in the deterministic order of graph/inproc.py's scheduler (which owns the bus, the simulated time and
    the launcher's bookkeeping). ``slots``: the nodes in launch order (``inproc.Slot``: ``node``, ``alive``,
    ``queued``, ``first_ns``); ``run_queue``: the bus's slots with a waking message; ``on_end(slot, code)``: told
    when a node has stopped (its own request, a failure: code 1, or the graph's end)."""

    reads_descriptors = False  # a node's own descriptors (add_reader) need a poll on the wall clock

    def __init__(self, slots: list, run_queue, on_end=lambda slot, code: None):
        self.slots, self.run_queue, self.on_end = slots, run_queue, on_end

    def fail(self, slot) -> None:
        """The node raised outside its handlers (set-up, on_ready, on_start, teardown): it exits with 1."""
        slot.node.info = last_error()
        print(f"[{slot.node.name}] " + traceback.format_exc(), file=sys.stderr)
        self.end(slot, 1)

    def setup(self, slot) -> None:
        node = slot.node
        try:
            node.setup()
            if node.readers and not self.reads_descriptors:
                raise RuntimeError("reads file descriptors of its own (add_reader): it cannot run in one process")
            node.publish_status()
        except Exception:
            self.fail(slot)

    def ready(self, slot) -> bool:
        node = slot.node
        try:
            if not node.wired():
                return False
            node.state = "ready"
            node.on_ready()
            node.publish_status()
        except Exception:
            self.fail(slot)
        return True

    def timers(self, slot) -> None:
        node = slot.node
        try:
            quiet = node.quiet_subscriber
            if quiet is not None and quiet.inbox:
                node.dispatch(quiet.recv_pending())
            node.run_timers()
        except Exception:
            self.fail(slot)
            return
        if node.stop_requested:
            self.end(slot)

    def end(self, slot, code: int | None = None) -> None:
        """The node stops (its own request, a failure, or the graph's end): teardown, final status, exit code."""
        if not slot.alive:
            return
        slot.alive = False
        node = slot.node
        node.state = "stopping"
        if node.drain_on_stop_s > 0 and code is None:
            with contextlib.suppress(Exception):
                for sub in (node.quiet_subscriber, node.subscriber):
                    if sub is not None and sub.inbox:
                        node.dispatch(sub.recv_pending())
        try:
            node.teardown()
        except Exception:
            node.info = last_error()
            print(f"[{node.name}] " + traceback.format_exc(), file=sys.stderr)
            code = 1
        with contextlib.suppress(Exception):
            node.publish_status()
        node.close()
        self.on_end(slot, node.exit_code if code is None else code)

    def deliver(self, limit: int = 0) -> None:
        """Every queued wake-up, in queue order: the node's quiet inbox, then its waking inbox as one batch
        (``limit`` > 0: at most that many, so that a container's loop also reads its sockets and timers)."""
        queue = self.run_queue
        pop = queue.popleft
        done = 0
        while queue:
            if done == limit and limit:
                return
            done += 1
            slot = pop()
            slot.queued = False
            if not slot.alive:
                continue
            node = slot.node  # the node's wake-up, here: one per delivery, about ten a device tick
            try:
                quiet = node.quiet_subscriber
                if quiet is not None and quiet.inbox:
                    batch, quiet.inbox = quiet.inbox, []
                    node.dispatch(batch)  # before what woke it: the newest values
                sub = node.subscriber
                batch = sub.inbox
                if batch:
                    sub.inbox = []
                    node.dispatch(batch)
            except Exception:
                self.fail(slot)
                continue
            if node.stop_requested:
                self.end(slot)

    def next_deadline_ns(self) -> int | None:
        """The earliest timer deadline of any running node (None: no timer), each slot's own noted for run_due."""
        next_ns = None
        for slot in self.slots:  # each one's earliest deadline: only a node's own code changes its timers
            first = None
            if slot.alive:
                for t in slot.node.timers:
                    if t.active and (first is None or t.next_ns < first):
                        first = t.next_ns
                if first is not None and (next_ns is None or first < next_ns):
                    next_ns = first
            slot.first_ns = first
        return next_ns

    def run_due(self, now_ns: int) -> None:
        """The timers of every node with one due at ``now_ns``, in launch order (after next_deadline_ns)."""
        for slot in self.slots:
            first = slot.first_ns
            if first is not None and first <= now_ns and slot.alive:
                self.timers(slot)


class ContainerSlot:
    """One node of a container as its executor sees it (what ``inproc.Slot`` is to the in-process executor)."""

    __slots__ = ("index", "name", "node", "queued", "alive", "first_ns")

    def __init__(self, index: int, name: str):
        self.index, self.name = index, name
        self.node = None
        self.queued = False
        self.alive = False
        self.first_ns: int | None = None


# wake-ups delivered per pass of a container's loop before it reads its sockets and timers again: on the lockstep
# clock the chain answers itself (device, planner, brake, device...) and would never leave the run queue
CONTAINER_DELIVERIES = 64


class ContainerExecutor(InprocExecutor):
    """The nodes of a ``[[container]]`` (graph/container.py) in one process, on the graph's clock: the in-process
    executor's run queue for what they hand each other in memory, one ZeroMQ poller for everything else (their
    other subscriptions, subscription notices, socket monitors, their readers, the launcher's signals), their
    timers on the wall clock with the process executor's precise wait. The nodes share a fate, as a process's
    do: when one ends (its own stop, a failure), the others are stopped and torn down too (the brake releases),
    and the container exits with the first non-zero code of its nodes."""

    reads_descriptors = True

    def __init__(self, slots: list, run_queue):
        super().__init__(slots, run_queue, self._ended)
        self.codes: list[int] = []
        self.stopping = False

    def _ended(self, slot, code: int) -> None:
        self.codes.append(code)
        self.stopping = True

    def _poll_timeout(self) -> tuple[int, int | None]:
        nxt = None
        for slot in self.slots:
            if slot.alive:
                for t in slot.node.timers:
                    if t.active and (nxt is None or t.next_ns < nxt.next_ns):
                        nxt = t
        return _timeout_to(nxt, time.monotonic_ns())

    def run_due(self, now_ns: int) -> None:
        """The due timers node by node in the graph's order, each node's hand-overs delivered before the next node's
        timers: after a stall of the whole process the device's tick reaches the brake, as a command computed from
        a fresh state, before the brake's watchdog looks (else every stall longer than its command timeout would
        release once)."""
        for slot in self.slots:
            first = slot.first_ns
            if first is not None and first <= now_ns and slot.alive:
                self.timers(slot)
                if self.run_queue:
                    self.deliver(CONTAINER_DELIVERIES)

    def _start_ready(self) -> None:
        """Each node not started yet: ready once wired (on_ready, a status), then started by the launcher's signal."""
        for slot in self.slots:
            node = slot.node
            if not slot.alive or node.started:
                continue
            try:
                if not node.wired():
                    continue
                if node.state != "ready":
                    node.state = "ready"
                    node.on_ready()
                    node.publish_status()
                if not node.config.control_endpoint:
                    node.start_running()
            except Exception:
                self.fail(slot)

    def run(self) -> int:
        """Set up every node, then loop until a signal or one node's end. Returns the exit code."""
        signalled = False

        def on_signal(signum, frame):
            nonlocal signalled
            signalled = True

        old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
        wake_r, wake_w = os.pipe()
        os.set_blocking(wake_r, False)
        os.set_blocking(wake_w, False)
        try:
            old_wakeup = signal.set_wakeup_fd(wake_w)
        except ValueError:
            old_wakeup = None
        poller = zmq.Poller()
        poller.register(wake_r, zmq.POLLIN)
        code = None
        gc = None
        try:
            for slot in self.slots:
                self.setup(slot)
            freeze_setup_heap()
            gc = self.slots[0].node.gc_pauses = GcPauses().start()  # the process's collections: the first node says
            subs, publishers, monitors, readers = {}, {}, {}, {}
            for slot in self.slots:
                node = slot.node
                for sub in (node.subscriber, node.quiet_subscriber):
                    if sub is not None:
                        subs[sub.sock] = (slot, sub)
                if node.publisher is not None:
                    publishers[node.publisher.sock] = node
                for mon, subscribing in node.socket_watch.monitors:
                    monitors[mon] = (node, subscribing)
                for source, cb in node.readers:
                    readers[source if isinstance(source, int) else source.fileno()] = (node, cb)
            for sock in (*subs, *publishers, *monitors, *readers):
                poller.register(sock, zmq.POLLIN)
            queue = self.run_queue
            while not self.stopping and not signalled:
                self._start_ready()
                timeout_ms, precise_ns = (0, None) if queue else self._poll_timeout()
                events = dict(poller.poll(timeout_ms))
                if signalled:
                    break
                if events:
                    if wake_r in events:
                        os.read(wake_r, 512)
                    for sock, node in publishers.items():
                        if sock in events:
                            node.publisher.drain_subscriptions()
                    for mon, (node, subscribing) in monitors.items():
                        if mon in events:
                            node.socket_watch.read(mon, subscribing)
                            if node.socket_watch.lost:
                                node.publishers_lost()
                    for fd, (node, cb) in readers.items():
                        if fd in events:
                            _read(node, fd, cb)
                    for sock, (slot, sub) in subs.items():
                        if sock in events and slot.alive:
                            sub.take_zmq()  # behind what was handed over; a quiet port's waits for a wake-up
                            if sub.wakes and sub.inbox and not slot.queued:
                                slot.queued = True
                                queue.append(slot)
                elif precise_ns is not None:
                    remaining = precise_ns - time.monotonic_ns()
                    if 0 < remaining < 2_000_000:
                        time.sleep(remaining / 1e9)
                self.deliver(CONTAINER_DELIVERIES)
                if self.next_deadline_ns() is not None:
                    self.run_due(time.monotonic_ns())
                    self.deliver(CONTAINER_DELIVERIES)
        except Exception:
            to_stderr(traceback.format_exc())
            code = 1
        finally:
            poller.unregister(wake_r)
            for slot in self.slots:  # graph order: each torn down (the brake releases), its last status, closed
                if slot.alive:
                    self.end(slot)
            if gc is not None:
                gc.stop()
            if old_wakeup is not None:
                signal.set_wakeup_fd(old_wakeup)
            os.close(wake_r)
            os.close(wake_w)
            for s, h in old.items():
                signal.signal(s, h)
        if code is not None:
            return code
        return next((c for c in self.codes if c), 0)
