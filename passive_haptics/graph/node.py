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

import copy
import json
import math
import os
import signal
import sys
import time
import traceback
import typing
from dataclasses import dataclass, field, fields
from typing import Any, Callable, ClassVar

import zmq

from passive_haptics.errors import KeyedError
from passive_haptics.messages import Event, MessageError, MessageType, NodeStatus, decode, lookup, value_text
from passive_haptics.messages.schema import clip_text
from passive_haptics.graph.auth import GraphCurve, SocketWatch
from passive_haptics.graph.bus import split_topic, topic_frame
from passive_haptics.graph.gcpause import GcPauses, freeze_setup_heap
from passive_haptics.graph.clock import (DEFAULT_LOCKSTEP_TIMEOUT_S, DEFAULT_OFFSET_WINDOW, DEFAULT_RATE_HZ, Clock,
                                         PeerClock, make_clock)
from passive_haptics.graph.transport import Transport, ZmqTransport

STATUS_TOPIC = "node_status"  # every node publishes it: the one topic with many publishers
CONTROL_TOPIC = "graph_control"  # the launcher's start signal
_CONTROL_FRAME = topic_frame(CONTROL_TOPIC)
# A signal only sets a flag (it never interrupts a callback half-way), and wakes the
# poll through a wakeup pipe so a stop is seen at once (a brake node's teardown zero
# must reach the recorder before it stops draining); poll returns at least this often anyway.
MAX_POLL_MS = 50


class ParameterError(KeyedError):
    """A parameter value that does not match its declaration; ``key`` is the parameter's name."""

    def __str__(self) -> str:
        return f"parameter '{self.key}': {self.reason}" if self.key else self.reason

    @classmethod
    def of(cls, exc: KeyedError, names: dict[str, str] | None = None, default: str | None = None) -> "ParameterError":
        """A library error as the error of the parameter it came from.

        The outermost name of the library's key is the parameter (``walls`` of
        ``walls[1].radius_m``), renamed through ``names`` (a library argument
        ``links`` is the parameter ``link_lengths_m``); a key that is no
        parameter of its own is ``default``'s. The reason keeps the nested key.
        """
        names = names or {}
        top = exc.top_key
        name = names.get(top, top if default is None else default) or default or top
        whole = exc.key == top and (top in names or top == name)  # the key says nothing the name does not
        return cls(name, exc.reason if whole else str(exc))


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


@dataclass(frozen=True)
class Param:
    """A typed parameter with a default and a unit.

    ``kind``: float, int, bool, str, or list (of floats, ``length`` fixed or None).
    """

    kind: type
    default: Any
    unit: str = ""
    doc: str = ""
    choices: tuple | None = None
    length: int | None = None
    minimum: float | None = None
    maximum: float | None = None
    item_kind: type = float

    def describe(self) -> str:
        text = value_text(self.kind, self.item_kind)
        if self.kind is list and self.length is not None:
            text += f" of length {self.length}"
        if self.choices:
            text += " (one of " + ", ".join(map(repr, self.choices)) + ")"
        if self.minimum is not None:
            text += f" ≥ {self.minimum}"
        if self.maximum is not None:
            text += f" ≤ {self.maximum}"
        if self.unit:
            text += f" [{self.unit}]"
        return text

    def coerce(self, value: Any) -> Any:
        """The value as this parameter's type, or ParameterError saying what was expected."""
        kind = self.kind
        bad = ParameterError("", f"expected {self.describe()}, got {value!r:.80}")
        if kind is float:
            try:
                finite = type(value) in (int, float) and math.isfinite(value)
            except OverflowError:  # an int beyond float range (10**400): no float at all
                finite = False
            if not finite:
                raise bad
            value = float(value)
        elif kind is int:
            if type(value) is not int:
                raise bad
        elif kind is bool:
            if type(value) is not bool:
                raise bad
        elif kind is str:
            if type(value) is not str:
                raise bad
        elif kind is dict:
            if type(value) is not dict:
                raise bad
        elif kind is list:
            if type(value) not in (list, tuple) or (self.length is not None and len(value) != self.length):
                raise bad
            if self.item_kind is float:
                try:
                    finite = all(type(x) in (int, float) and math.isfinite(x) for x in value)
                except OverflowError:  # an int beyond float range
                    finite = False
                if not finite:
                    raise bad
                value = [float(x) for x in value]
            elif self.item_kind is not object and not all(type(x) is self.item_kind for x in value):
                raise bad  # object: the node checks the items itself
        if self.choices is not None and value not in self.choices:
            raise bad
        for x in value if kind is list and self.item_kind is not object else ([value] if kind in (int, float) else []):
            if (self.minimum is not None and x < self.minimum) or (self.maximum is not None and x > self.maximum):
                raise bad
        return value


_DECL = "node_param"  # field metadata: the Param of a field


def param(default: Any, *, unit: str = "", doc: str = "", choices: tuple | None = None, length: int | None = None,
          minimum: float | None = None, maximum: float | None = None) -> Any:
    """One parameter of a node, a field of its ``Params`` class (a :class:`NodeParams`)::

        stiffness_N_m: float = param(2000.0, unit="N/m", doc="wall stiffness k", minimum=0.0)

    The field's annotation is the kind: ``float``, ``int``, ``bool``, ``str``, ``dict`` (a table),
    ``list[float]`` (``list[str]``, ``list[dict]``, ...; a bare ``list`` takes any items, which the
    node checks itself). ``length`` fixes a list's length.
    """
    spec = {"default": default, "unit": unit, "doc": doc, "choices": choices, "length": length,
            "minimum": minimum, "maximum": maximum}
    if isinstance(default, (list, dict)):  # a fresh copy per instance, as dataclasses want
        return field(default_factory=lambda: copy.deepcopy(default), metadata={_DECL: spec})
    return field(default=default, metadata={_DECL: spec})


def _kind_of(hint: Any, where: str) -> tuple[type, type]:
    """(kind, item_kind) of Param from a field's annotation."""
    origin, args = typing.get_origin(hint) or hint, typing.get_args(hint)
    if origin in (float, int, bool, str, dict):
        return origin, float
    if origin is list:
        item = args[0] if args else object
        item = object if item is Any else typing.get_origin(item) or item
        if item in (float, int, bool, str, list, dict, object):
            return list, item
    raise TypeError(f"{where}: a parameter is a float, int, bool, str, dict or list[...], not {hint!r}")


@typing.dataclass_transform(kw_only_default=True, frozen_default=True, field_specifiers=(param,))
class NodeParams:
    """A node's validated parameters: a frozen dataclass with one field per parameter.

    A node declares them as a subclass named ``Params`` whose fields are made with :func:`param`;
    subclassing makes it a frozen, keyword-only dataclass (no decorator needed) and derives the
    name -> :class:`Param` table, ``Node.parameters``, from it. ``self.params`` of a node is an
    instance, built by ``Node.params_of`` from checked values.
    """

    __parameters__: ClassVar[dict[str, Param]] = {}

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        dataclass(frozen=True, kw_only=True)(cls)
        hints = None
        table = {}
        for f in fields(cls):
            decl = f.metadata.get(_DECL)
            if decl is None:
                raise TypeError(f"{cls.__qualname__}.{f.name}: declare a parameter with param(...)")
            if not isinstance(decl, Param):
                hints = hints if hints is not None else typing.get_type_hints(cls)
                kind, item_kind = _kind_of(hints[f.name], f"{cls.__qualname__}.{f.name}")
                decl = Param(kind, item_kind=item_kind, **decl)
            table[f.name] = decl
        cls.__parameters__ = table

    def as_dict(self) -> dict:
        """The values by name, in declaration order (what graph.json and a node's config hold)."""
        return {name: getattr(self, name) for name in self.__parameters__}


def _params_class(name: str, table: dict[str, Param]) -> type[NodeParams]:
    """The Params class of a node that declares its parameters the old way, as a name -> Param table."""
    namespace: dict[str, Any] = {"__annotations__": {n: Any for n in table}, "__qualname__": name}
    for n, decl in table.items():
        namespace[n] = field(default_factory=lambda d=decl.default: copy.deepcopy(d), metadata={_DECL: decl})
    return type(name, (NodeParams,), namespace)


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


class Timer:
    """A periodic callback on absolute deadlines: start + k·period, never drifting.

    A deadline missed by more than a period is skipped and counted in ``overruns``.
    ``precise`` timers sleep the last fraction of a millisecond (poll has 1 ms resolution).
    """

    def __init__(self, period_s: float, callback: Callable[[], None], precise: bool = False,
                 time_ns: Callable[[], int] = time.monotonic_ns):
        if not period_s > 0:
            raise ValueError("timer period must be > 0 s")
        self.period_ns = int(round(period_s * 1e9))
        self.callback = callback
        self.precise = precise
        self._time_ns = time_ns  # the node's clock (Clock.now_ns): wall clock, or an executor's simulated time
        self.next_ns = 0
        self.ticks = 0
        self.overruns = 0
        self.active = False

    def start(self, now_ns: int | None = None) -> None:
        self.next_ns = (self._time_ns() if now_ns is None else now_ns) + self.period_ns
        self.active = True

    def stop(self) -> None:
        self.active = False

    def postpone(self, now_ns: int | None = None) -> None:
        """The next deadline one period from now (a watchdog's look, put off while what it guards arrives):
        a timer that only checks a deadline need not wake the node while the deadline keeps being met."""
        if self.active:
            self.next_ns = (self._time_ns() if now_ns is None else now_ns) + self.period_ns

    def due(self, now_ns: int) -> bool:
        """True when a deadline has passed; moves to the next deadline on the grid start + k·period."""
        if not self.active or now_ns < self.next_ns:
            return False
        late = (now_ns - self.next_ns) // self.period_ns
        self.overruns += late
        self.next_ns += (late + 1) * self.period_ns
        self.ticks += 1
        return True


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
    def params_of(cls, values: dict) -> NodeParams:
        """The typed parameters: defaults filled in, every value checked, then ``check_params``.
        Unknown names are errors (ParameterError naming the parameter)."""
        decls = cls.Params.__parameters__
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
        self._gc_pauses: GcPauses | None = None  # measured in a node's own process (run())
        self.counters: dict[str, int] = {"received": 0, "published": 0, "dropped": 0, "decode_errors": 0, "handler_errors": 0}
        self.state = "starting"
        self.info = ""
        self.exit_code = 0  # what run() returns after a clean stop
        self._start_ns = self.clock.now_ns()
        self._timers: list[Timer] = []
        self._readers: list[tuple] = []
        self._gated_timers: list[Timer] = []
        self._stop = False
        self._signalled = False  # the stop came from SIGINT/SIGTERM (the launcher), not from request_stop
        self._started = False
        self._last_warn: dict[str, float] = {}
        self._topic_of = {port: config.topics.get(port, port) for port in {**self.publishes, **self.subscribes}}
        # topic frame -> (port, type, latest); the control topic is handled here
        self._routes: dict[bytes, tuple[str, MessageType, bool]] = {}
        hwm = {"hwm": config.queue_hwm} if config.queue_hwm else {}
        hwm["curve"] = self._curve = GraphCurve.from_config(self.ctx, config.curve)  # CURVE on every socket, or None
        options = {**hwm, **self.publisher_options()}
        if config.sample_endpoint:
            options.update(sample_endpoint=config.sample_endpoint, sample_period_ns=int(round(config.sample_period_s * 1e9)))
        self._pub = self.transport.publisher(config.pub_endpoint, **options) if config.pub_endpoint else None
        if self._pub is not None:  # bounded: only subscriptions to what this node publishes are kept
            self._pub.honour_only([*(self._topic_of[p] for p in self.publishes), STATUS_TOPIC])
        self._sub = self.transport.subscriber(**hwm)
        max_size = max(t.max_size_bytes for t in (
            Event, *(d.type for d in self.subscribes.values()), *map(lookup, config.all_topics.values())))
        self._sub.limit_message_size(max_size)
        self._quiet = None  # the subscriber of the ports that do not wake the node (Sub.wakes False)
        for port, decl in self.subscribes.items():
            topic = self._topic_of[port]
            self._routes[topic_frame(topic)] = (port, decl.type, decl.latest)
            sub = self._sub
            if not self.wakes(port, decl):
                if self._quiet is None:
                    self._quiet = self.transport.subscriber(wakes=False, **hwm)
                    self._quiet.limit_message_size(max_size)
                sub = self._quiet
            for ep in config.connect.get(topic, []):
                sub.connect(ep)
            sub.subscribe(topic)
        if self.subscribes_all:
            # subscribed to all, as the launcher's wiring counts on; unwanted topics are skipped on arrival
            for topic, type_name in config.all_topics.items():
                route = ("*", lookup(type_name), False) if self.wants_topic(topic) else ("", None, False)
                self._routes[topic_frame(topic)] = route
                for ep in config.connect.get(topic, []):
                    self._sub.connect(ep)
                self._sub.subscribe(topic)
        if config.control_endpoint:
            self._sub.connect(config.control_endpoint)
            self._sub.subscribe(CONTROL_TOPIC)
        # another host's stamps, translated into this node's clock before any handler judges them
        self._peer_clocks = {topic_frame(t): PeerClock(c["clock"], c.get("window", DEFAULT_OFFSET_WINDOW))
                             for t, c in config.peer_clocks.items()}
        self._handlers = {port: getattr(self, f"on_{port}", None) for port in self.subscribes}
        self._handlers["*"] = None
        # what _dispatch reads of a frame, built once: (port, type, latest, handler, topic)
        self._table = {frame: (port, mtype, latest, self._handlers.get(port), split_topic(frame))
                       for frame, (port, mtype, latest) in self._routes.items()}
        # what publish reads of a port: (topic, type)
        self._out = {port: (self._topic_of[port], decl.type) for port, decl in self.publishes.items()}
        self._last_status_ns = self._start_ns
        self._sent_at_status: dict[str, int] = {}
        self._status_timer = self.add_timer(config.status_period_s, self.publish_status, gated=False)
        self._watch = SocketWatch()  # refused peers, lost publisher connections: counted in node_status
        if isinstance(self.transport, ZmqTransport):  # in one process there are no connections to watch
            if self._pub is not None:
                self._watch.watch(self._pub.sock, subscribing=False)
            for s in (self._sub, self._quiet):
                if s is not None:
                    self._watch.watch(s.sock, subscribing=True)

    # -- API for subclasses ---------------------------------------------
    def publisher_options(self) -> dict:
        """Options of this node's ``Publisher`` over the graph's (``hwm``, ``nodrop``), from its parameters
        (``self.params`` is set): a node that must never drop a message (a replay at full speed) waits instead."""
        return {}

    def wakes(self, port: str, decl: Sub) -> bool:
        """Whether messages of ``port`` wake the node (its declaration's ``wakes``, unless the node says
        otherwise from its clock: a lockstep device must wake on the answers that pace it)."""
        return decl.wakes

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
        if self._pub is None:
            raise RuntimeError(f"{self.name}: no publishing endpoint configured")
        topic, mtype = self._out[port]
        out = self._pub.publish(topic, mtype, msg, source_stamp_ns)
        self.counters["published"] += 1
        return out

    def publish_packed(self, port: str, packed: bytes, source_stamp_ns: int | None = None) -> int:
        """Publish a body packed once (``graph.bus.pack_body``, checked there) with a fresh header; its stamp."""
        stamp = self._pub.publish_packed(self._topic_of[port], packed, source_stamp_ns)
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
        self._timers.append(timer)
        if gated and not self._started:
            self._gated_timers.append(timer)
        else:
            timer.start()
        return timer

    def add_reader(self, source, callback: Callable[[], None]) -> None:
        """Poll a file descriptor (or an object with fileno(), e.g. a python-can bus) in the loop;
        ``callback()`` runs when it is readable. For inputs that are not ZeroMQ sockets."""
        self._readers.append((source, callback))

    def read_quiet(self, timeout_s: float = 0.0) -> bool:
        """Wait up to ``timeout_s`` for a message of the ports that do not wake the node (``Sub.wakes``
        False) and run their handlers on what is queued, now, within this wake-up. True when one came."""
        quiet = self._quiet
        if quiet is None:
            return False
        if not quiet.readable() and not quiet.sock.poll(max(0, math.ceil(timeout_s * 1000)), zmq.POLLIN):
            return False
        self._dispatch(quiet.recv_pending())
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
            _to_stderr(f"[{self.name}] {text}")

    def let_gather(self, seconds: float) -> None:
        """Wait up to ``seconds`` so that messages gather before the next wake-up: for a node with no
        deadline that costs more per wake-up than per message (the logger). Nothing on simulated time: the
        in-process executor delivers at once and in order, so nothing would gather, and the run would wait."""
        if seconds > 0 and not self.clock.simulated:
            time.sleep(seconds)

    def request_stop(self) -> None:
        self._stop = True

    # -- status -----------------------------------------------------------
    def publish_status(self) -> None:
        if self._pub is None:
            return
        now = self.clock.now_ns()
        dt = max((now - self._last_status_ns) / 1e9, 1e-9)
        rates = {t: (n - self._sent_at_status.get(t, 0)) / dt for t, n in self._pub.sent.items() if t != STATUS_TOPIC}
        self._sent_at_status = dict(self._pub.sent)
        self._last_status_ns = now
        overruns = sum(t.overruns for t in self._timers)
        if overruns:
            self.counters["timer_overruns"] = overruns
        if self._pub.foreign_subscriptions:
            self.counters["foreign_subscriptions"] = self._pub.foreign_subscriptions
        implausible = sum(c.offset.implausible for c in self._peer_clocks.values() if c.offset is not None)
        if implausible:
            self.counters["implausible_peer_stamps"] = implausible
        for name, n in self._watch.counts.items():
            if n:
                self.counters[name] = n
        if self._gc_pauses is not None:
            self.counters.update(self._gc_pauses.counters())
        msg = NodeStatus.make(
            node=self.name, state=self.state, pid=os.getpid(), uptime_s=(now - self._start_ns) / 1e9,
            counters=dict(self.counters), rates_hz=rates, info=clip_text(self.info),
        )
        self._pub.publish(STATUS_TOPIC, NodeStatus, msg)

    # -- the loop ---------------------------------------------------------
    def _wired(self) -> bool:
        if self._pub is None:
            return True
        self._pub.drain_subscriptions()
        subs = self._pub.subscriptions
        return all(subs.get(t, 0) >= n for t, n in self.config.expected_subscribers.items())

    def _begin(self) -> None:
        self._started = True
        self.state = "running"
        now = self.clock.now_ns()
        for t in self._gated_timers:
            t.start(now)
        self._gated_timers.clear()
        self.on_start()
        self.publish_status()

    def _dispatch(self, batch: list) -> None:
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
        if msg["name"] == "start" and not self._started:
            self._begin()  # the launcher says go (every node ready, or its start-up timeout passed)
        elif msg["name"] == "shutdown":
            self._stop = True

    def _run_timers(self) -> None:
        now = self.clock.now_ns()
        for t in self._timers:
            if t.active and now >= t.next_ns and t.due(now):  # Timer.due's own test first: no call for one not due
                try:
                    t.callback()
                except Exception:
                    self.counters["handler_errors"] += 1
                    self.warn(f"timer callback failed:\n{traceback.format_exc()}", key=f"timer:{id(t)}")
                now = self.clock.now_ns()

    def run(self) -> int:
        """Set up, then loop until SIGINT/SIGTERM or request_stop(). Returns the exit code."""
        def on_signal(signum, frame):
            self._stop = True
            self._signalled = True

        old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
        poller = zmq.Poller()
        poller.register(self._sub.sock, zmq.POLLIN)
        if self._pub is not None:
            poller.register(self._pub.sock, zmq.POLLIN)
        wake_r, wake_w = os.pipe()
        os.set_blocking(wake_r, False)
        os.set_blocking(wake_w, False)
        try:
            old_wakeup = signal.set_wakeup_fd(wake_w)  # the signal writes a byte: poll returns at once
        except ValueError:  # not the main thread: the flag is seen within MAX_POLL_MS
            old_wakeup = None
        poller.register(wake_r, zmq.POLLIN)
        monitors = dict(self._watch.monitors)
        for mon in monitors:
            poller.register(mon, zmq.POLLIN)
        code = None
        quiet = self._quiet
        try:
            self.setup()
            # what setup built lives as long as the process: no collection traverses it again (gcpause.py)
            freeze_setup_heap()
            self._gc_pauses = GcPauses().start()
            readers = {(s if isinstance(s, int) else s.fileno()): cb for s, cb in self._readers}
            for fd in readers:
                poller.register(fd, zmq.POLLIN)
            self.publish_status()
            while not self._stop:
                if not self._started and self._wired():
                    if self.state != "ready":
                        self.state = "ready"
                        self.on_ready()
                        self.publish_status()  # the launcher starts the graph once all are ready
                    if not self.config.control_endpoint:
                        self._begin()
                timeout_ms, precise_ns = self._poll_timeout()
                events = dict(poller.poll(timeout_ms))
                if self._stop:
                    break
                if wake_r in events:
                    os.read(wake_r, 512)
                if self._pub is not None and self._pub.sock in events:
                    self._pub.drain_subscriptions()
                for mon, subscribing in monitors.items():
                    if mon in events:
                        self._watch.read(mon, subscribing)
                if readers:
                    for fd, cb in readers.items():
                        if fd in events:
                            try:
                                cb()
                            except Exception:
                                self.counters["handler_errors"] += 1
                                self.warn(f"reader callback failed:\n{traceback.format_exc()}", key=f"reader:{fd}")
                if quiet is not None and quiet.readable():
                    self._dispatch(quiet.recv_pending())  # before what woke the node: it reads the newest values
                if self._sub.sock in events:
                    self._dispatch(self._sub.recv_pending())
                elif precise_ns is not None:
                    remaining = precise_ns - self.clock.now_ns()
                    if 0 < remaining < 2_000_000:
                        time.sleep(remaining / 1e9)
                    if quiet is not None and quiet.readable():
                        self._dispatch(quiet.recv_pending())  # what came while sleeping, for the timer
                self._run_timers()
        except Exception:
            self.info = _last_error()  # in the final node_status too: its stderr may be on a full disk
            _to_stderr(traceback.format_exc())
            code = 1
        finally:
            self.state = "stopping"
            if self._stop and not self._signalled:
                # it ends on its own (request_stop): said before its teardown, so that a launcher stops the
                # rest of the graph while this node still serves what they need to stop (an emulated bus)
                try:
                    self.publish_status()
                except Exception:
                    pass
            poller.unregister(wake_r)  # a second signal must not end the drain of the backlog
            if self.drain_on_stop_s > 0 and code is None:
                self._drain_backlog(poller)
            try:
                self.teardown()
            except Exception:
                self.info = _last_error()
                _to_stderr(traceback.format_exc())
                code = 1
            try:
                self.publish_status()
            except Exception:
                pass
            if self._gc_pauses is not None:
                self._gc_pauses.stop()
            if old_wakeup is not None:
                signal.set_wakeup_fd(old_wakeup)
            os.close(wake_r)
            os.close(wake_w)
            self._watch.close()
            self._sub.close()
            if self._quiet is not None:
                self._quiet.close()
            if self._pub is not None:
                self._pub.close()
            # last: a stop signal during the teardown (the launcher's, to a node that ended on its own) only
            # sets the flag, rather than a KeyboardInterrupt out of a socket's close
            for s, h in old.items():
                signal.signal(s, h)
        return self.exit_code if code is None else code

    def _drain_backlog(self, poller) -> None:
        end = time.monotonic() + self.drain_on_stop_s
        while time.monotonic() < end and dict(poller.poll(20)).get(self._sub.sock):
            self._dispatch(self._sub.recv_pending())

    def _poll_timeout(self) -> tuple[int, int | None]:
        """Milliseconds to block in poll, and the deadline to sleep to when a precise timer is next."""
        nxt = None
        for t in self._timers:  # every loop pass: no list, no lambda
            if t.active and (nxt is None or t.next_ns < nxt.next_ns):
                nxt = t
        if nxt is None:
            return MAX_POLL_MS, None
        remaining_ns = nxt.next_ns - self.clock.now_ns()
        if remaining_ns <= 0:
            return 0, None
        if nxt.precise:
            # wake up to 1 ms early, then sleep the rest: poll only has ms resolution
            return max(0, remaining_ns // 1_000_000 - 1), nxt.next_ns
        return min(MAX_POLL_MS, -(-remaining_ns // 1_000_000)), None


def _to_stderr(text: str) -> None:
    """A line on stderr, unless it cannot be written (a full disk): a node never stops over its log."""
    try:
        print(text, file=sys.stderr, flush=True)
    except OSError:
        pass


def _last_error() -> str:
    """The exception being handled, in one line: ``OSError: [Errno 28] No space left on device``."""
    return "".join(traceback.format_exception_only(*sys.exc_info()[:2])).strip()


def find_node_class(module) -> type[Node]:
    cls = getattr(module, "NODE", None)
    if not (isinstance(cls, type) and issubclass(cls, Node)):
        raise TypeError(f"module {module.__name__} defines no NODE = <Node subclass>")
    return cls
