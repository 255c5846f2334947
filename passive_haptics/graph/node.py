"""The node base: declared ports and parameters, a blocking poll loop, timers.

A node module defines one subclass of :class:`Node` and names it ``NODE``::

    class Wall(Node):
        publishes = {"wall_contact": Pub(WallContact)}
        subscribes = {"joint_state": Sub(JointState)}

        class Params(NodeParams):
            stiffness_N_m: float = param(2000.0, unit="N/m", doc="wall stiffness k")

        params: Params

        def on_joint_state(self, msg): ...
    NODE = Wall

Ports are declared names; the launcher maps each to a topic (namespace and
remaps) and computes the wiring before any process starts. ``on_<port>`` is
called for every message of a subscribed port; a ``latest`` port (the default,
for state topics) only ever sees the newest sample of a burst, never a queue of
stale ones. Timers run on absolute deadlines and do not drift.

Time is the runtime's service: ``self.clock`` is the graph's clock (realtime
or lockstep, at the graph's ``rate_hz``), from the launcher through the config.
A node asks it for deadlines, staleness, throttles and a device's pacing, and
never asks which clock it is; see ``passive_haptics.graph.clock``.
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
import traceback
from dataclasses import dataclass, field
from typing import Any, Callable

import zmq

from passive_haptics.messages import Event, MessageError, MessageType, NodeStatus, decode, lookup
from passive_haptics.messages.schema import clip_text
from passive_haptics.graph.auth import GraphCurve, SocketWatch
from passive_haptics.graph.bus import split_topic, topic_frame
from passive_haptics.graph.gcpause import GcPauses
from passive_haptics.graph.clock import (DEFAULT_LOCKSTEP_TIMEOUT_S, DEFAULT_OFFSET_WINDOW, DEFAULT_RATE_HZ, Clock,
                                         PeerClock, make_clock)
from passive_haptics.graph.transport import Transport, ZmqTransport
# the parameter system and the timers have modules of their own; nodes import them from here too
from passive_haptics.graph.params import (NodeParams, Param, ParameterError, _params_class, launch_cwd,  # noqa: F401
                                          param, resolve_paths)
from passive_haptics.graph.timer import Timer

STATUS_TOPIC = "node_status"  # every node publishes it: the one topic with many publishers
CONTROL_TOPIC = "graph_control"  # the launcher's start signal
_CONTROL_FRAME = topic_frame(CONTROL_TOPIC)
QUIET_SLICE_S = 0.05  # read_quiet's longest poll: how soon a stop is seen in an unbounded wait


@dataclass(frozen=True)
class Pub:
    type: MessageType
    doc: str = ""


@dataclass(frozen=True)
class Sub:
    type: MessageType
    doc: str = ""
    latest: bool = True  # act on the newest sample only (state topics)
    optional: bool = False  # no publisher is not an error
    # False: the message does not wake the node; it is read (and its handler run) at the node's next
    # wake-up, before what woke it (a value needed only when something else arrives or a timer runs).
    # Such ports share a second SUB socket that the loop drains but does not poll.
    wakes: bool = True


@dataclass
class NodeConfig:
    """What the launcher hands a node process (``graph.json`` holds the same)."""

    name: str
    module: str
    params: dict = field(default_factory=dict)
    pub_endpoint: str = ""
    topics: dict = field(default_factory=dict)  # port -> topic
    connect: dict = field(default_factory=dict)  # topic -> [publisher endpoints]
    expected_subscribers: dict = field(default_factory=dict)  # topic -> count, gates 'ready'
    all_topics: dict = field(default_factory=dict)  # topic -> type name, for subscribes_all nodes
    control_endpoint: str = ""  # the launcher's start signal; '' starts at once
    run_dir: str = "."
    status_period_s: float = 0.5
    queue_hwm: int = 0  # ZeroMQ high-water mark of the node's sockets, messages per peer (0: the bus default)
    clock: str = "realtime"  # the graph's clock (graph.clock.CLOCKS), its rate and lockstep wait: [launch] of the top file
    rate_hz: float = DEFAULT_RATE_HZ
    lockstep_timeout_s: float = DEFAULT_LOCKSTEP_TIMEOUT_S
    curve: dict = field(default_factory=dict)  # graph/auth.py GraphCurve.from_config: {} without CURVE
    peer_clocks: dict = field(default_factory=dict)  # [[external]] topic -> {"clock", "window"}: graph/clock.py PeerClock
    # the sampled feed (graph/bus.py), in a graph with a viewer: where this node's publisher copies one message per
    # topic per period, and, for a viewer (``sample_rate_hz``), topic -> [the feed's endpoints of its publisher]
    sample_endpoint: str = ""
    sample_period_s: float = 0.0
    samples: dict = field(default_factory=dict)

    @classmethod
    def load(cls, path: str) -> "NodeConfig":
        with open(path) as fh:
            return cls(**json.load(fh))


class Node:
    """Base class of every node process. Subclasses declare ports and parameters.

    Parameters: a nested ``class Params(NodeParams)`` with :func:`param` fields (and ``params: Params``
    so that type checkers know ``self.params``); ``parameters``, the name -> Param table the launcher
    and ``phd node info`` read, is derived from it. The older form, ``parameters = {name: Param(...)}``,
    still works: the Params class is then derived from the table.
    """

    publishes: dict[str, Pub] = {}
    subscribes: dict[str, Sub] = {}
    Params: type[NodeParams] = NodeParams
    parameters: dict[str, Param] = {}
    params: NodeParams
    description: str = ""
    # A recorder subscribes to every topic of the graph (and node_status) and
    # receives each message, in order, in on_message(topic, msg).
    subscribes_all: bool = False
    # On a stop signal, first handle what is already queued (at most this long, s): a
    # recorder must not lose the backlog of a busy moment. 0 for control nodes: stop at once.
    drain_on_stop_s: float = 0.0
    # A recorder (subscribes_all) that takes the frames as received, undecoded: on_raw((topic frame, payload) list)
    # instead of on_message; only the launcher's control topic is decoded by the base.
    records_raw: bool = False
    # A viewer that reads the graph's sampled feed (graph/bus.py) defines ``sample_rate_hz(cls, params) -> float``
    # (samples per second per topic it needs, 0: none); every publisher of its graph then keeps the feed, and
    # ``config.samples`` names where each topic's samples are read.
    # False: the node needs the wall clock or descriptors of its own (a CAN bus, a WebSocket), so it cannot run on
    # the in-process executor's simulated time (graph.inproc); see runs_in_process
    in_process: bool = True
    # False: the node keeps a process of its own, never composed into a [[container]] with others (the reason in
    # ``separate_because``); see composable_reason
    composable: bool = True
    separate_because: str = ""

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if "Params" in cls.__dict__ and "parameters" in cls.__dict__:
            raise TypeError(f"{cls.__qualname__}: declare the parameters once, as a Params class or as a parameters table")
        if "Params" in cls.__dict__:
            cls.parameters = dict(cls.Params.__parameters__)
        elif "parameters" in cls.__dict__:
            cls.Params = _params_class(f"{cls.__qualname__}.Params", cls.parameters)

    # -- declarations -----------------------------------------------------
    @classmethod
    def ports_for(cls, params: NodeParams) -> tuple[dict, dict]:
        """(publishes, subscribes) of a node with these parameters: the class's declarations, unless
        a node's ports follow from its parameters (a log player's topics come from its log). The one
        place that decides them: the launcher wires, and the node subscribes, by what this returns."""
        return dict(cls.publishes), dict(cls.subscribes)

    @classmethod
    def params_of(cls, values: dict, base_dir: str | None = None, base_dirs: dict[str, str] | None = None) -> NodeParams:
        """The typed parameters: file parameters resolved (:func:`resolve_paths`, against ``base_dir``/``base_dirs``,
        by default :func:`launch_cwd`), defaults filled in, every value checked, then ``check_params``.
        Unknown names are errors (ParameterError naming the parameter)."""
        decls = cls.Params.__parameters__
        values = resolve_paths(decls, values, launch_cwd() if base_dir is None else base_dir, base_dirs)
        unknown = set(values) - set(decls)
        if unknown:
            name = sorted(unknown)[0]
            raise ParameterError(name, f"not a parameter of this node (declared: {', '.join(sorted(decls)) or 'none'})")
        out = {}
        for name, decl in decls.items():
            value = values.get(name, decl.default)
            try:
                out[name] = decl.coerce(value)
            except ParameterError as exc:
                raise ParameterError(name, exc.reason) from None
        params = cls.Params(**out)
        cls.check_params(params)
        return params

    @classmethod
    def validate_params(cls, values: dict) -> dict:
        """``params_of`` as a plain table, in declaration order: what graph.json and the node's config hold."""
        return cls.params_of(values).as_dict()

    @classmethod
    def check_params(cls, params: NodeParams) -> None:
        """Checks across parameters (lengths that must agree, a matrix that must be regular...).

        Raise ParameterError naming the parameter; the launcher calls this before
        any process starts, so a bad combination never reaches a running graph.
        """

    @classmethod
    def runs_in_process(cls, params: NodeParams) -> bool:
        """Whether the node with these parameters can run in one process with the others (``in_process``)."""
        return cls.in_process

    @classmethod
    def composable_reason(cls, params: NodeParams) -> str:
        """Why the node with these parameters cannot share a process with others in a ``[[container]]`` ('' when it
        can): a recorder or viewer of the whole graph reads every topic off the bus, apart from the loop it watches."""
        if cls.subscribes_all:
            return "it records or shows the whole graph (subscribes_all), apart from the loop it watches"
        if not cls.composable:
            return cls.separate_because or "the node says so (composable = False)"
        return ""

    @classmethod
    def check_clock(cls, params: "Params", clock: Clock) -> None:
        """Checks of the parameters against the graph's clock (lockstep needs an emulated device...).

        Raise KeyedError; the launcher reports it at the top file's ``launch.clock``, before any process starts.
        """

    # -- construction -----------------------------------------------------
    def __init__(self, config: NodeConfig, ctx: zmq.Context | None = None, transport: Transport | None = None):
        self.config = config
        self.name = config.name
        self.params = self.params_of(config.params)
        # the bus and the time it runs on: ZeroMQ and the wall clock, unless an executor gives another
        self.transport = transport if transport is not None else ZmqTransport(ctx)
        self.clock = make_clock(config.clock, config.rate_hz, config.lockstep_timeout_s, host=self,
                                time_ns=self.transport.time_ns, simulated=self.transport.simulated_time)
        type(self).check_clock(self.params, self.clock)
        self.publishes, self.subscribes = type(self).ports_for(self.params)
        self.run_dir = config.run_dir
        self.ctx = self.transport.ctx
        self.gc_pauses: GcPauses | None = None  # measured in a node's own process (the process executor)
        self.counters: dict[str, int] = {"received": 0, "published": 0, "dropped": 0, "decode_errors": 0, "handler_errors": 0}
        self.state = "starting"
        self.info = ""
        self.exit_code = 0  # what run() returns after a clean stop
        self._start_ns = self.clock.now_ns()
        self.timers: list[Timer] = []
        self.readers: list[tuple] = []
        self._gated_timers: list[Timer] = []
        # plain attributes, read on every wake-up by the executors: the node is to stop (request_stop, the
        # launcher's shutdown, a signal), and the graph has started (the launcher's start signal)
        self.stop_requested = False
        self.started = False
        self._last_warn: dict[str, float] = {}
        self._topic_of = {port: config.topics.get(port, port) for port in {**self.publishes, **self.subscribes}}
        # topic frame -> (port, type, latest); the control topic is handled here
        self._routes: dict[bytes, tuple[str, MessageType, bool]] = {}
        hwm = {"hwm": config.queue_hwm} if config.queue_hwm else {}
        hwm["curve"] = self._curve = GraphCurve.from_config(self.ctx, config.curve)  # CURVE on every socket, or None
        options = {**hwm, **self.publisher_options()}
        if config.sample_endpoint:
            options.update(sample_endpoint=config.sample_endpoint, sample_period_ns=int(round(config.sample_period_s * 1e9)))
        # refused peers, lost publisher connections: counted in node_status. A socket is watched before it
        # connects: a handshake done before its monitor is missed, and a connection dropped after it unseen
        # is never revived (SocketWatch.read), so a 13 MB message cut an [[external]] publisher off for good
        self.socket_watch = SocketWatch()
        watched = isinstance(self.transport, ZmqTransport)  # in one process there are no connections to watch
        self.publisher = self.transport.publisher(config.pub_endpoint, **options) if config.pub_endpoint else None
        if self.publisher is not None:  # bounded: only subscriptions to what this node publishes are kept
            self.publisher.honour_only([*(self._topic_of[p] for p in self.publishes), STATUS_TOPIC])
            if watched:
                self.socket_watch.watch(self.publisher.sock, subscribing=False, on_peer=self.publisher.peer_event)
        self.subscriber = self.transport.subscriber(**hwm)
        if watched:
            self.socket_watch.watch(self.subscriber.sock, subscribing=True, reconnect=self.subscriber.reconnect)
        max_size = max(t.max_size_bytes for t in (
            Event, *(d.type for d in self.subscribes.values()), *map(lookup, config.all_topics.values())))
        self.subscriber.limit_message_size(max_size)
        self.quiet_subscriber = None  # the subscriber of the ports that do not wake the node (Sub.wakes False)
        for port, decl in self.subscribes.items():
            topic = self._topic_of[port]
            self._routes[topic_frame(topic)] = (port, decl.type, decl.latest)
            sub = self.subscriber
            if not self.wakes(port, decl):
                if self.quiet_subscriber is None:
                    self.quiet_subscriber = self.transport.subscriber(wakes=False, **hwm)
                    self.quiet_subscriber.limit_message_size(max_size)
                    if watched:
                        self.socket_watch.watch(self.quiet_subscriber.sock, subscribing=True,
                                                reconnect=self.quiet_subscriber.reconnect)
                sub = self.quiet_subscriber
            for ep in config.connect.get(topic, []):
                sub.connect(ep)
            sub.subscribe(topic)
        if self.subscribes_all:
            # subscribed to all, as the launcher's wiring counts on; unwanted topics are skipped on arrival
            for topic, type_name in config.all_topics.items():
                route = ("*", lookup(type_name), False) if self.wants_topic(topic) else ("", None, False)
                self._routes[topic_frame(topic)] = route
                for ep in config.connect.get(topic, []):
                    self.subscriber.connect(ep)
                self.subscriber.subscribe(topic)
        if config.control_endpoint:
            self.subscriber.connect(config.control_endpoint)
            self.subscriber.subscribe(CONTROL_TOPIC)
        # another host's stamps, translated into this node's clock before any handler judges them
        self._peer_clocks = {topic_frame(t): PeerClock(c["clock"], c.get("window", DEFAULT_OFFSET_WINDOW))
                             for t, c in config.peer_clocks.items()}
        self._handlers = {port: getattr(self, f"on_{port}", None) for port in self.subscribes}
        self._handlers["*"] = None
        # what dispatch reads of a frame, built once: (port, type, latest, handler, topic)
        self._table = {frame: (port, mtype, latest, self._handlers.get(port), split_topic(frame))
                       for frame, (port, mtype, latest) in self._routes.items()}
        # what publish reads of a port: (topic, type)
        self._out = {port: (self._topic_of[port], decl.type) for port, decl in self.publishes.items()}
        self._last_status_ns = self._start_ns
        self._sent_at_status: dict[str, int] = {}
        self._status_timer = self.add_timer(config.status_period_s, self.publish_status, gated=False)

    # -- API for subclasses ---------------------------------------------
    def publisher_options(self) -> dict:
        """Options of this node's ``Publisher`` over the graph's (``hwm``, ``nodrop``), from its parameters
        (``self.params`` is set): a node that must never drop a message (a replay at full speed) waits instead."""
        return {}

    def wakes(self, port: str, decl: Sub) -> bool:
        """Whether messages of ``port`` wake the node (its declaration's ``wakes``, unless the node says
        otherwise from its clock: a lockstep device must wake on the answers that pace it)."""
        return decl.wakes

    def on_publisher_lost(self, endpoint: str) -> None:
        """Called in the loop when the connection to a publisher this node subscribes to dropped (it exited or
        was killed; ZeroMQ reconnects by itself if it comes back). :meth:`publisher_endpoints` says whose."""

    def publisher_endpoints(self, port: str) -> list[str]:
        """The endpoints of the publishers of a subscribed port (as the launcher wired them)."""
        return list(self.config.connect.get(self._topic_of[port], []))

    def on_ready(self) -> None:
        """Called once when every expected subscriber is connected, before the graph starts: the moment
        to publish what the others need before the first sample (a scene)."""

    def setup(self) -> None:
        """Called once before the loop starts (sockets exist, parameters are valid)."""

    def on_start(self) -> None:
        """Called when the graph is wired (every expected subscriber is connected)."""

    def teardown(self) -> None:
        """Called once on shutdown, before the sockets close (e.g. release the brakes)."""

    def wants_topic(self, topic: str) -> bool:
        """For subscribes_all nodes: which of the graph's topics to take (all by default)."""
        return True

    def on_message(self, topic: str, msg: dict) -> None:
        """For subscribes_all nodes: every message of every wanted topic, in arrival order."""

    def on_raw(self, frames: list) -> None:
        """For records_raw nodes: each batch of (topic frame, payload or None when malformed), in arrival
        order, unchecked and undecoded (topics the node does not want included)."""

    def topic(self, port: str) -> str:
        return self._topic_of[port]

    def publish(self, port: str, msg: dict, source_stamp_ns: int | None = None) -> dict:
        """Publish on a declared port. The header is stamped here."""
        if self.publisher is None:
            raise RuntimeError(f"{self.name}: no publishing endpoint configured")
        topic, mtype = self._out[port]
        out = self.publisher.publish(topic, mtype, msg, source_stamp_ns)
        self.counters["published"] += 1
        return out

    def publish_packed(self, port: str, packed: bytes, source_stamp_ns: int | None = None) -> int:
        """Publish a body packed once (``graph.bus.pack_body``, checked there) with a fresh header; its stamp."""
        stamp = self.publisher.publish_packed(self._topic_of[port], packed, source_stamp_ns)
        self.counters["published"] += 1
        return stamp

    def own_subscriber(self, hwm: int | None = None):
        """A subscriber of the node's own, outside the runtime's loop (never polled: the node reads it when it
        chooses), with the graph's CURVE keys on every connection like the runtime's; the node closes it."""
        hwm = hwm or self.config.queue_hwm
        return self.transport.subscriber(wakes=False, curve=self._curve, **({"hwm": hwm} if hwm else {}))

    def add_timer(self, period_s: float, callback: Callable[[], None], precise: bool = False, gated: bool = True) -> Timer:
        """A periodic callback. ``gated`` timers start when the graph is wired (on_start)."""
        timer = Timer(period_s, callback, precise, time_ns=self.clock.now_ns)
        self.timers.append(timer)
        if gated and not self.started:
            self._gated_timers.append(timer)
        else:
            timer.start()
        return timer

    def add_reader(self, source, callback: Callable[[], None]) -> None:
        """Poll a file descriptor (or an object with fileno(), e.g. a python-can bus) in the loop;
        ``callback()`` runs when it is readable. For inputs that are not ZeroMQ sockets."""
        self.readers.append((source, callback))

    def read_quiet(self, timeout_s: float = 0.0) -> bool:
        """Wait up to ``timeout_s`` for a message of the ports that do not wake the node (``Sub.wakes``
        False) and run their handlers on what is queued, now, within this wake-up. True when one came.
        ``timeout_s`` may be ``math.inf`` (``Clock.answer_wait_s``): then a stop request ends the wait."""
        quiet = self.quiet_subscriber
        if quiet is None:
            return False
        if not quiet.readable():
            sock = getattr(quiet, "sock", None)  # none in process (graph/inproc.py): nothing comes while a node runs
            if sock is None:
                return False
            end_s = time.monotonic() + timeout_s
            # a long wait in slices: a stop signal only sets a flag, seen at the next slice
            while not sock.poll(max(0, math.ceil(min(end_s - time.monotonic(), QUIET_SLICE_S) * 1000)), zmq.POLLIN):
                if self.stop_requested or time.monotonic() >= end_s:
                    return False
        self.dispatch(quiet.recv_pending())
        return True

    def count(self, name: str, n: int = 1) -> None:
        self.counters[name] = self.counters.get(name, 0) + n

    def warn(self, text: str, key: str | None = None, every_s: float = 1.0) -> None:
        """Log a warning to stderr, at most once per ``every_s`` per key; the latest shows in node_status."""
        self.info = text
        key = key or text
        now = self.clock.now_ns() / 1e9
        if now - self._last_warn.get(key, -1e9) >= every_s:
            self._last_warn[key] = now
            to_stderr(f"[{self.name}] {text}")

    def let_gather(self, seconds: float) -> None:
        """Wait up to ``seconds`` so that messages gather before the next wake-up: for a node with no
        deadline that costs more per wake-up than per message (the logger). Nothing on simulated time: the
        in-process executor delivers at once and in order, so nothing would gather, and the run would wait."""
        if seconds > 0 and not self.clock.simulated:
            time.sleep(seconds)

    def request_stop(self) -> None:
        self.stop_requested = True


    # -- status -----------------------------------------------------------
    def publish_status(self) -> None:
        if self.publisher is None:
            return
        now = self.clock.now_ns()
        dt = max((now - self._last_status_ns) / 1e9, 1e-9)
        rates = {t: (n - self._sent_at_status.get(t, 0)) / dt for t, n in self.publisher.sent.items() if t != STATUS_TOPIC}
        self._sent_at_status = dict(self.publisher.sent)
        self._last_status_ns = now
        overruns = sum(t.overruns for t in self.timers)
        if overruns:
            self.counters["timer_overruns"] = overruns
        if self.publisher.foreign_subscriptions:
            self.counters["foreign_subscriptions"] = self.publisher.foreign_subscriptions
        if getattr(self.publisher, "peers_cut", 0):  # a bus of sockets only (graph/bus.py FOREIGN_PER_PEER)
            self.counters["peers_cut"] = self.publisher.peers_cut
        implausible = sum(c.offset.implausible for c in self._peer_clocks.values() if c.offset is not None)
        if implausible:
            self.counters["implausible_peer_stamps"] = implausible
        self.socket_watch.revive()  # a publisher cut off by an oversized message: connected again within a status period
        for name, n in self.socket_watch.counts.items():
            if n:
                self.counters[name] = n
        if self.gc_pauses is not None:
            self.counters.update(self.gc_pauses.counters())
        msg = NodeStatus.make(
            node=self.name, state=self.state, pid=os.getpid(), uptime_s=(now - self._start_ns) / 1e9,
            counters=dict(self.counters), rates_hz=rates, info=clip_text(self.info),
        )
        self.publisher.publish(STATUS_TOPIC, NodeStatus, msg)

    # -- the loop ---------------------------------------------------------
    def wired(self) -> bool:
        if self.publisher is None:
            return True
        self.publisher.drain_subscriptions()
        subs = self.publisher.subscriptions
        return all(subs.get(t, 0) >= n for t, n in self.config.expected_subscribers.items())

    def start_running(self) -> None:
        self.started = True
        self.state = "running"
        now = self.clock.now_ns()
        for t in self._gated_timers:
            t.start(now)
        self._gated_timers.clear()
        self.on_start()
        self.publish_status()

    def dispatch(self, batch: list) -> None:
        if self.records_raw:
            frames = [f for f in batch if f[0] != b"graph_control\0"]
            if len(frames) < len(batch):
                for frame, payload in batch:
                    if frame == b"graph_control\0" and payload is not None:
                        self._on_control(payload)
            if frames:
                try:
                    self.on_raw(frames)
                except Exception:
                    self.counters["handler_errors"] += 1
                    self.warn(f"on_raw failed:\n{traceback.format_exc()}", key="handler:raw")
            return
        table = self._table
        last_index: dict[bytes, int] | None = None  # one message (the in-process case): nothing superseded
        if len(batch) > 1:
            last_index = {}
            for i, (frame, _) in enumerate(batch):
                entry = table.get(frame)
                if entry is not None and entry[2]:
                    last_index[frame] = i
        counters = self.counters
        for i, (frame, payload) in enumerate(batch):
            entry = table.get(frame)
            if entry is None:
                if frame == _CONTROL_FRAME and payload is not None:
                    self._on_control(payload)
                    continue
                counters["dropped"] += 1
                continue
            port, mtype, latest, handler, topic = entry
            if mtype is None:
                continue
            if latest and last_index is not None and last_index[frame] != i:
                counters["dropped"] += 1  # superseded by a newer sample in this burst
                continue
            if payload is None:
                counters["decode_errors"] += 1
                self.warn(f"malformed frames on '{topic}'", key="frames:" + port)
                continue
            if payload.__class__ is dict:  # handed over in one process (graph/container.py): checked when published
                msg = payload
            else:
                try:
                    msg = decode(payload, mtype)
                except MessageError as exc:
                    counters["decode_errors"] += 1
                    self.warn(f"rejected message on '{topic}': {exc}", key=f"decode:{port}:{exc.key}")  # rate-limited per wrong field
                    continue
            counters["received"] += 1
            if self._peer_clocks and frame in self._peer_clocks:
                self._peer_clocks[frame].translate(msg, time.monotonic_ns())
            try:
                if port == "*":
                    self.on_message(topic, msg)
                elif handler is not None:
                    handler(msg)
            except Exception:
                counters["handler_errors"] += 1
                self.warn(f"on_{port} failed:\n{traceback.format_exc()}", key="handler:" + port)

    def _on_control(self, payload: bytes) -> None:
        try:
            msg = decode(payload, Event)
        except MessageError:
            self.counters["decode_errors"] += 1
            return
        if msg["name"] == "start" and not self.started:
            self.start_running()  # the launcher says go (every node ready, or its start-up timeout passed)
        elif msg["name"] == "shutdown":
            self.stop_requested = True

    def run_timers(self) -> None:
        now = self.clock.now_ns()
        for t in self.timers:
            if t.active and now >= t.next_ns and t.due(now):  # Timer.due's own test first: no call for one not due
                try:
                    t.callback()
                except Exception:
                    self.counters["handler_errors"] += 1
                    self.warn(f"timer callback failed:\n{traceback.format_exc()}", key=f"timer:{id(t)}")
                now = self.clock.now_ns()

    def close(self) -> None:
        """Close the node's sockets (its executor's last step, after the teardown and the final status)."""
        self.socket_watch.close()
        self.subscriber.close()
        if self.quiet_subscriber is not None:
            self.quiet_subscriber.close()
        if self.publisher is not None:
            self.publisher.close()

    def publishers_lost(self) -> None:
        """Hand each dropped publisher connection the socket watch saw to :meth:`on_publisher_lost` (the executor
        calls it after reading the monitors)."""
        lost, self.socket_watch.lost = self.socket_watch.lost, []
        for endpoint in lost:
            try:
                self.on_publisher_lost(endpoint)
            except Exception:
                self.counters["handler_errors"] += 1
                self.warn(f"on_publisher_lost failed:\n{traceback.format_exc()}", key="handler:publisher_lost")


def to_stderr(text: str) -> None:
    """A line on stderr, unless it cannot be written (a full disk): a node never stops over its log."""
    try:
        print(text, file=sys.stderr, flush=True)
    except OSError:
        pass


def last_error() -> str:
    """The exception being handled, in one line: ``OSError: [Errno 28] No space left on device``."""
    return "".join(traceback.format_exception_only(*sys.exc_info()[:2])).strip()


def find_node_class(module) -> type[Node]:
    cls = getattr(module, "NODE", None)
    if not (isinstance(cls, type) and issubclass(cls, Node)):
        raise TypeError(f"module {module.__name__} defines no NODE = <Node subclass>")
    return cls
