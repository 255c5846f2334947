"""The in-process executor: every node of a launch description in one process, on simulated time.

``phd launch FILE --inproc`` (or ``executor = "inproc"`` in the top file's
``[launch]``) runs the very description the multi-process launcher runs: the
same checks (``load_launch``), the same run directory, ``config/*.json`` node
configs and ``graph.json`` (``"executor": "inproc"``), the same node classes
and parameters, the same post-run step. What changes is the transport
(:mod:`passive_haptics.graph.transport`): a published message is stamped,
validated and encoded by the bus's own ``Publisher.publish`` and handed over in
memory: to a node that decodes, as the checked map itself (checked once, when
published, as between the nodes of a container: graph/container.py; the
published map is not changed afterwards, by its publisher or a subscriber), to
a recorder (``records_raw``) and the launcher as its two frames, byte for byte
what ZeroMQ would carry; and the time: every node's clock reads one
simulated time that passes only when the scheduler moves it on, so a run is a
function of its launch file and arguments alone, its whole log included.

The scheduler (deterministic; the order is part of the executor's contract):

1. A publication is appended, as it is made, to the inbox of every subscriber
   connected to its publisher and subscribed to its topic, in launch order
   (the order of the nodes in ``graph.json``). A node with a message in a
   waking inbox joins the back of the run queue, once.
2. The node at the front of the run queue runs: its quiet inbox first
   (``Sub(..., wakes=False)``: read at the node's next wake-up, before what
   woke it), then everything in its waking inbox as one batch (``latest`` ports
   keep the newest sample of the batch, a recorder's ``on_raw`` takes the batch
   whole), exactly as the process loop handles one ``recv_pending``.
3. When the run queue is empty, simulated time moves on to the earliest timer
   deadline of any node; every node with a timer due then runs its timers, in
   launch order (its quiet inbox first), and the deliveries they cause are
   handled as in 2 before time moves again.

Simulated time is device time: a lockstep device's tick lasts one period
(``Clock.simulated``: an answered tick waits for the next period instead of
running at once), so heartbeats, status publications, watchdog looks and a
moving wall run on the device's time. Header stamps are the simulated time plus
the count of the instant's publications (1 ns each): unique, ordered, the same
in every run. ``duration_s`` is simulated seconds here.

What cannot run here is refused before anything starts (:func:`refusals`): the
realtime clock, plain executables, nodes that need the wall clock or file
descriptors of their own (``Node.runs_in_process``: a CAN bus, a WebSocket),
respawned nodes. The nodes' warnings and tracebacks go to ``logs/inproc.stderr``.
"""

from __future__ import annotations

import contextlib
import importlib
import os
import signal
import sys
import time
import traceback
from collections import defaultdict, deque

import zmq

from passive_haptics.graph.bus import Publisher
from passive_haptics.graph.executors import InprocExecutor
from passive_haptics.graph.launch import EXECUTORS, LaunchDescription, LaunchError
from passive_haptics.graph.launcher import Launcher, catch_signals
from passive_haptics.graph.node import STATUS_TOPIC, NodeConfig, find_node_class, last_error
from passive_haptics.graph.transport import Transport
from passive_haptics.messages import Event

_SNDMORE = int(zmq.SNDMORE)  # a plain int: pyzmq's enum arithmetic costs more than the handover itself
SIM_ORIGIN_NS = 1_000_000_000  # simulated time at the start (not 0: a stamp of 0 reads as none)


class SimulatedTime:
    """The graph's one time: ``time_ns`` for every clock and timer; ``stamp_ns`` for header stamps."""

    def __init__(self, origin_ns: int = SIM_ORIGIN_NS):
        self.origin_ns = self.now_ns = origin_ns
        self._stamps = 0  # publications at this instant

    def time_ns(self) -> int:
        return self.now_ns

    def stamp_ns(self) -> int:
        self._stamps += 1
        return self.now_ns + self._stamps

    def advance(self, to_ns: int) -> None:
        self.now_ns = to_ns
        self._stamps = 0

    @property
    def elapsed_s(self) -> float:
        return (self.now_ns - self.origin_ns) / 1e9


class Slot:
    """One node of the graph as the scheduler sees it."""

    __slots__ = ("index", "child", "node", "queued", "alive", "first_ns")

    def __init__(self, index: int, child):
        self.index, self.child = index, child
        self.node = None
        self.queued = False  # in the run queue
        self.alive = False
        self.first_ns: int | None = None  # its earliest timer deadline when the scheduler last looked


class InprocBus:
    """The in-memory bus: routes by topic frame and publisher endpoint, as ZeroMQ's subscriptions and connects do."""

    def __init__(self, sim_time: SimulatedTime):
        self.time = sim_time
        self.subscribers: list[InprocSubscriber] = []
        self._routes: dict[bytes, list[InprocSubscriber]] = {}
        self._endpoint_routes: dict[str, dict[bytes, list[InprocSubscriber]]] = {}  # endpoint -> frame -> subscribers
        self.run_queue: deque[Slot] = deque()

    def changed(self) -> None:
        """A subscription, connection or subscriber came or went: every route is worked out again."""
        self._routes.clear()
        for routes in self._endpoint_routes.values():
            routes.clear()

    def route(self, frame: bytes) -> list:
        subs = self._routes.get(frame)
        if subs is None:
            subs = self._routes[frame] = [s for s in self.subscribers if s.takes(frame)]
        return subs

    def routes_of(self, endpoint: str) -> dict[bytes, list]:
        """frame -> the subscribers of it connected to ``endpoint``, filled by :meth:`send` as frames come
        (kept by the publisher's handover, emptied by :meth:`changed`)."""
        return self._endpoint_routes.setdefault(endpoint, {})

    def send(self, endpoint: str, frame: bytes, payload: bytes, routes: dict | None = None, msg: dict | None = None) -> None:
        """``payload`` to the subscribers of ``frame`` at ``endpoint``; ``msg``, the checked map it encodes, to the
        nodes that decode (handed over as that map, as graph/container.py does: checked once, when published), the
        payload to recorders (``records_raw``) and the launcher."""
        if routes is None:
            routes = self.routes_of(endpoint)
        subs = routes.get(frame)
        if subs is None:
            subs = routes[frame] = [s for s in self.route(frame) if endpoint in s.endpoints]
        if not subs:
            return
        queue = self.run_queue
        size = len(payload)
        for sub in subs:
            if size <= sub.max_bytes:  # bigger: ZeroMQ drops the peer's message
                sub.inbox.append((frame, msg if msg is not None and sub.takes_maps else payload))
                slot = sub.slot
                if sub.wakes and not slot.queued:
                    slot.queued = True
                    queue.append(slot)

    def subscriptions_of(self, endpoint: str) -> dict[str, int]:
        """topic -> subscribers connected to ``endpoint`` (what an XPUB socket counts)."""
        out: dict[str, int] = defaultdict(int)
        for s in self.subscribers:
            if endpoint in s.endpoints:
                for t in s.topics:
                    out[t] += 1
        return out


class _Handover:
    """The socket of an in-process publisher: the two frames of a message go to the bus."""

    def __init__(self, bus: InprocBus):
        self.bus = bus
        self.endpoint = ""
        self._frame = b""
        self._routes: dict = {}
        self.map: dict | None = None  # the checked map of the message being sent (InprocPublisher.publish)

    def setsockopt(self, option, value) -> None:
        pass

    def bind(self, endpoint: str) -> None:
        self.endpoint = endpoint
        self._routes = self.bus.routes_of(endpoint)  # this endpoint's routes, looked up once

    def send(self, data: bytes, flags: int = 0) -> None:
        if flags & _SNDMORE:
            self._frame = data
        else:
            self.bus.send(self.endpoint, self._frame, data, self._routes, self.map)

    def recv(self, flags: int = 0):
        raise zmq.Again()  # no subscription notices: InprocPublisher counts its subscribers from the bus

    def close(self) -> None:
        pass


class _HandoverContext:
    def __init__(self, bus: InprocBus):
        self.bus = bus

    def socket(self, kind) -> _Handover:
        return _Handover(self.bus)


class InprocPublisher(Publisher):
    """The bus's Publisher (header, validation, encoding, size check: its ``publish``) on a handover socket,
    stamping with simulated time."""

    def __init__(self, bus: InprocBus, endpoint: str, hands_maps: bool = True, **options):
        super().__init__(_HandoverContext(bus), endpoint, **options)
        self.bus = bus
        self.time_ns = bus.time.stamp_ns
        self.hands_maps = hands_maps  # False: its subscribers get the encoded payload only (the launcher's control)

    def publish(self, topic: str, mtype, msg: dict, source_stamp_ns: int | None = None) -> dict:
        if not self.hands_maps:
            return super().publish(topic, mtype, msg, source_stamp_ns)
        handover = self.sock
        handover.map = msg  # what Publisher.publish checks and returns: handed over beside its encoding
        try:
            return super().publish(topic, mtype, msg, source_stamp_ns)
        finally:
            handover.map = None

    def drain_subscriptions(self) -> None:
        self.subscriptions = self.bus.subscriptions_of(self.endpoint)

    def honour_only(self, topics) -> None:
        pass  # every subscription in one process is one of the graph's own


class InprocSubscriber:
    """A node's subscriber on the in-memory bus (the interface of ``bus.Subscriber``)."""

    def __init__(self, bus: InprocBus, slot: Slot | None, wakes: bool = True, **options):
        self.bus, self.slot, self.wakes = bus, slot, wakes and slot is not None
        self.endpoints: set[str] = set()
        self.topics: set[str] = set()
        self.prefixes: list[bytes] = []
        self.max_bytes = float("inf")
        self.inbox: list = []
        self.takes_maps = False  # a node that decodes (InprocTransport): handed the published map itself
        self.order = (slot.index if slot is not None else -1, len(bus.subscribers))
        bus.subscribers.append(self)
        bus.subscribers.sort(key=lambda s: s.order)  # launch order, then the node's own order of subscribers
        bus.changed()

    def takes(self, frame: bytes) -> bool:
        return frame[:-1].decode(errors="replace") in self.topics or any(frame.startswith(p) for p in self.prefixes)

    def connect(self, endpoint: str) -> None:
        self.endpoints.add(endpoint)
        self.bus.changed()

    def limit_message_size(self, max_bytes: int) -> None:
        self.max_bytes = max_bytes

    def subscribe(self, topic: str) -> None:
        self.topics.add(topic)
        self.bus.changed()

    def subscribe_prefix(self, prefix: str) -> None:
        self.prefixes.append(prefix.encode())
        self.bus.changed()

    def readable(self) -> bool:
        return bool(self.inbox)

    def recv_pending(self, limit: int = 0) -> list:
        out, self.inbox = self.inbox, []
        return out

    def close(self) -> None:
        if self in self.bus.subscribers:
            self.bus.subscribers.remove(self)
            self.bus.changed()
        self.inbox = []


class InprocTransport(Transport):
    """The transport of one node of an in-process graph."""

    simulated_time = True

    def __init__(self, bus: InprocBus, slot: Slot, takes_maps: bool = False):
        self.bus, self.slot = bus, slot
        self.takes_maps = takes_maps  # its subscribers are handed the published maps (not a recorder's raw frames)
        self.time_ns = bus.time.time_ns  # the method below without its call (every clock look)

    def time_ns(self) -> int:
        return self.bus.time.now_ns

    def publisher(self, endpoint: str, **options) -> InprocPublisher:
        return InprocPublisher(self.bus, endpoint, **options)

    def subscriber(self, wakes: bool = True, **options) -> InprocSubscriber:
        sub = InprocSubscriber(self.bus, self.slot, wakes)
        sub.takes_maps = self.takes_maps
        return sub


class _Process:
    """What the launcher's bookkeeping reads of a child process, for a node in this one."""

    def __init__(self):
        self.pid = os.getpid()
        self.returncode: int | None = None

    def poll(self) -> int | None:
        return self.returncode

    def wait(self) -> int | None:
        return self.returncode


def refusals(desc: LaunchDescription) -> list[str]:
    """Why this graph cannot run in one process: one line per reason, naming the node ([] when it can)."""
    out = []
    if desc.clock != "lockstep":
        out.append(f"the graph's clock is {desc.clock} (the in-process executor runs on the lockstep clock: "
                   f"give clock=lockstep, or clock = \"lockstep\" in [launch])")
    for n in desc.nodes:
        if n.is_exec:
            out.append(f"{n.name}: a plain executable ({os.path.basename(n.exec[0])})")
            continue
        if n.respawn:
            out.append(f"{n.name}: respawn = true (a node in one process is not restarted)")
        cls = find_node_class(importlib.import_module(n.module))
        if not cls.runs_in_process(cls.params_of(n.params)):
            out.append(f"{n.name}: module {n.module} needs the wall clock or a device of its own (a CAN bus, a socket)")
    return out


def check_inproc(desc: LaunchDescription) -> None:
    """LaunchError naming every node (and the clock) that cannot run in one process."""
    found = refusals(desc)
    if found:
        raise LaunchError(desc.file, "launch.executor", "cannot run in one process (--inproc): " + "; ".join(found)
                          + "; run it without --inproc (one process per node)")


class InprocLauncher(Launcher):
    """Runs a launch description in this process; the run directory, graph.json, summary and post-run step
    are the multi-process launcher's."""

    executor = "inproc"

    def __init__(self, desc: LaunchDescription, run_dir: str, quiet: bool = False, **_process_options):
        check_inproc(desc)
        super().__init__(desc, run_dir, transport="inproc", console=False, quiet=quiet)
        self.time = SimulatedTime()
        self.bus = InprocBus(self.time)
        self.slots = [Slot(i, c) for i, c in enumerate(self.children)]
        self.driver = InprocExecutor(self.slots, self.bus.run_queue, self._ended)
        self._stopping = False

    def _log_path(self, c, stream: str) -> str:
        return os.path.join(self.run_dir, "logs", f"inproc.{stream}")  # one process: one stdout, one stderr

    # -- one node --------------------------------------------------------
    def _construct(self, slot: Slot) -> bool:
        c = slot.child
        c.proc = _Process()
        c.started_at = time.monotonic()
        try:
            config = NodeConfig.load(self._config_path(c))  # what a node process would load
            cls = find_node_class(importlib.import_module(config.module))
            slot.node = cls(config, transport=InprocTransport(self.bus, slot, takes_maps=not cls.records_raw))
        except Exception:
            c.start_error = f"cannot construct {c.spec.module}: {last_error()}"
            print(f"[{c.spec.name}] " + traceback.format_exc(), file=sys.stderr)
            c.proc = None
            return False
        slot.alive = True
        return True

    def _ended(self, slot: Slot, code: int) -> None:
        """A node stopped (the executor tore it down) with exit code ``code``: the launcher's bookkeeping."""
        node, c = slot.node, slot.child
        c.proc.returncode = code
        c.exit_codes.append(c.proc.returncode)
        if self._stopping:
            return
        what = f"exited with code {c.proc.returncode}"
        self._say(f"[launch] {c.spec.name}: {what}")
        if c.spec.required:
            self._stop_reason = f"required node {c.spec.name} {what}"
            self._exit_code = 1 if c.proc.returncode != 0 else 0
            self._stopping = True
        else:
            self.lost.append({"name": c.spec.name, "exit_code": c.proc.returncode, "at_s": round(self.time.elapsed_s, 3),
                              "respawned": False, "info": node.info})
            if not any(s.alive for s in self.slots):
                failed = [s.child.spec.name for s in self.slots if s.child.exit_codes and s.child.exit_codes[-1] != 0]
                self._stop_reason = "all nodes exited" + (f" ({', '.join(failed)} with an error)" if failed else "")
                self._exit_code = 1 if failed else 0
                self._stopping = True

    # -- the graph -------------------------------------------------------
    def _start(self, control: InprocPublisher) -> None:
        """Set-up, ready, start: the process loop's first steps, node by node in launch order."""
        for slot in self.slots:
            self.driver.setup(slot)  # every node set up before any handles a message, as each process's loop
        self.driver.deliver()
        late = [s.child.spec.name for s in self.slots if s.alive and not self.driver.ready(s)]
        self.driver.deliver()
        if late:
            self._say(f"[launch] not every node is wired: {', '.join(late)}; starting anyway")
        self.write_manifest("running")
        self._say("[launch] graph started in one process" +
                  (f", running for {self.desc.duration_s:g} s of simulated time" if self.desc.duration_s > 0 else ""))
        control.publish("graph_control", Event, Event.make(name="start"))
        self.driver.deliver()

    def _loop(self, stop: dict) -> None:
        end_ns = self.time.origin_ns + int(self.desc.duration_s * 1e9) if self.desc.duration_s > 0 else None
        while not self._stopping:
            self.driver.deliver()
            if self._stopping:
                return
            if stop["sig"] is not None:
                self._stop_reason = "interrupted (SIGINT)" if stop["sig"] == signal.SIGINT else "terminated (SIGTERM)"
                return
            next_ns = self.driver.next_deadline_ns()
            if next_ns is None:
                self._stop_reason = "nothing left to run (no timer, no message)"
                return
            if end_ns is not None and next_ns > end_ns:
                self._stop_reason = f"duration {self.desc.duration_s:g} s of simulated time reached"
                return
            self.time.advance(max(next_ns, self.time.now_ns))
            self.driver.run_due(self.time.now_ns)

    def _stop_nodes(self) -> None:
        """The graph's end: every node still running stops, recorders last (they take the others' last words)."""
        self._stopping = True
        for recorders in (False, True):
            for slot in self.slots:
                if slot.alive and slot.node.subscribes_all == recorders:
                    self.driver.end(slot)
                    self.driver.deliver()

    def run(self) -> int:
        self._t0 = time.monotonic()
        self._prepare()
        control = InprocPublisher(self.bus, self.control_endpoint, hands_maps=False)  # nodes decode graph_control
        status = InprocSubscriber(self.bus, None)  # the launcher's: the summary's counters
        status.endpoints.update(self.endpoints.values())
        status.subscribe(STATUS_TOPIC)
        cwd, env = os.getcwd(), dict(os.environ)
        failed = []
        with open(self._log_path(None, "stderr"), "a") as err, contextlib.redirect_stderr(err), _signal_flag(self._stop_request) as stop:
            try:
                os.environ.update({"PHD_RUN_DIR": self.run_dir, "PHD_LAUNCH_CWD": cwd})
                os.chdir(self.run_dir)  # where node processes run: relative paths of nodes resolve alike
                failed = [s for s in self.slots if not self._construct(s)]
                self.write_manifest("starting")
                if failed:
                    c = failed[0].child
                    c.exit_codes.append(127)
                    self._stop_reason = f"node {c.spec.name} could not be started ({c.start_error})"
                    self._exit_code = 1
                else:
                    self._say(f"[launch] {self.desc.name}: {len(self.children)} nodes in one process, "
                              f"run directory {self.run_dir}")
                    self._start(control)
                    self._loop(stop)
            finally:
                self._stop_nodes()
                self._read_status(status)
                os.chdir(cwd)
                os.environ.clear()
                os.environ.update(env)
                self.ctx.term()
                self.write_manifest("stopped")
        failures = [n for n in self.lost if n["exit_code"] != 0]
        if (failures or self.errors) and self._exit_code == 0:
            self._exit_code = 1
        self._summary()
        if self.desc.post_run and not failed:
            self._post_run()
        return self._exit_code


@contextlib.contextmanager
def _signal_flag(stop: dict):
    """SIGINT and SIGTERM only set ``["sig"]`` (the scheduler looks between instants); restored after."""
    old = catch_signals(lambda signum, frame: stop.update(sig=signum))
    try:
        yield stop
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def launcher_for(executor: str) -> type[Launcher]:
    """The launcher class of ``executor`` (one of :data:`EXECUTORS`)."""
    if executor not in EXECUTORS:
        raise ValueError(f"unknown executor {executor!r} (one of: {', '.join(EXECUTORS)})")
    return InprocLauncher if executor == "inproc" else Launcher
