"""What a node's base needs of the bus: a publisher, subscribers, and the time they run on.

As python-can's ``BusABC`` lets one node talk to any CAN interface, a
:class:`Transport` lets one node class run on any executor without knowing
which: :class:`ZmqTransport` (the default: a ZeroMQ socket per publisher and
subscriber, the wall clock; one process per node, ``graph.launcher``) or the
in-process transport of ``graph.inproc`` (every node of the graph in one
process, messages handed over in memory through the same encoding and checks,
the executor's simulated time).

A publisher has the interface of :class:`passive_haptics.graph.bus.Publisher`
(``publish``, ``sent``, ``subscriptions``, ``drain_subscriptions``,
``honour_only``, ``foreign_subscriptions``, ``close``; on ZeroMQ also ``peer_event``
and ``peers_cut``, the connections it cuts), a subscriber that of
:class:`passive_haptics.graph.bus.Subscriber` (``connect``, ``subscribe``,
``limit_message_size``, ``readable``, ``recv_pending``, ``close``; on ZeroMQ also
``reconnect``).
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod

import zmq

from passive_haptics.graph.bus import Publisher, Subscriber


class Transport(ABC):
    """The bus and time of one node."""

    simulated_time = False  # True: time passes only when the executor moves it on (Clock.simulated)
    ctx = None  # a ZeroMQ context, for a node with sockets of its own (only on ZeroMQ)

    @abstractmethod
    def time_ns(self) -> int:
        """Now, in monotonic ns: the node clock's source and the header stamps'."""

    @abstractmethod
    def publisher(self, endpoint: str, **options):
        """The node's one publisher, bound at ``endpoint`` (``hwm``: its queue per peer)."""

    @abstractmethod
    def subscriber(self, wakes: bool = True, **options):
        """A subscriber of the node; ``wakes`` False: its messages do not wake the node (quiet ports)."""


class ZmqTransport(Transport):
    """ZeroMQ sockets and the wall clock: one node per process."""

    def __init__(self, ctx: zmq.Context | None = None):
        self.ctx = ctx or zmq.Context.instance()

    time_ns = staticmethod(time.monotonic_ns)  # the builtin itself: read on every message and timer

    def publisher(self, endpoint: str, **options) -> Publisher:
        return Publisher(self.ctx, endpoint, **options)

    def subscriber(self, wakes: bool = True, **options) -> Subscriber:
        return Subscriber(self.ctx, **options)  # the loop polls the waking one only
