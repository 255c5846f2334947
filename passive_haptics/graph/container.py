"""A component container: several nodes of a graph in one process, as ROS 2's component container.

A launch file's ``[[container]]`` table (graph/launch.py ``ContainerSpec``) names nodes that share a
process; the launcher starts ``python -m passive_haptics.graph.container CONFIG.json`` once for them, at
the container's SCHED_FIFO priority and CPUs, and the process runs them on the container executor
(graph/executors.py ``ContainerExecutor``) on the graph's clock. Everything else is as for a node process:
each node has its own config, name, parameters, publisher socket and ``node_status``.

Intra-process communication (ROS 2's): a message from one node of the container to another is checked
once, when published (``Publisher.publish``: header, schema, size), and handed over as that map, never
encoded for it nor decoded; it is still published on the node's ZeroMQ socket byte for byte as in a
process of its own, so the logger, the Foxglove bridge, ``phd topic`` and ``[[external]]`` peers see
the same graph. A subscription to another node of the container is made in memory instead of on ZeroMQ
(:class:`ComposedSubscriber`), and the publisher's wiring gate counts it (``expected_subscribers``
lowered by the container's own subscribers, :func:`local_wiring`). The map handed over is shared by
every subscriber of the container: a published message is not changed after its publication, by its
publisher or a subscriber.
"""

from __future__ import annotations

import importlib
import json
import os
import signal
import sys
import traceback
from collections import deque

import zmq

from passive_haptics.graph.bus import Publisher, Subscriber, topic_frame
from passive_haptics.graph.executors import ContainerExecutor, ContainerSlot
from passive_haptics.graph.node import NodeConfig, find_node_class
from passive_haptics.graph.transport import ZmqTransport

_EVENTS, _POLLIN = int(zmq.EVENTS), int(zmq.POLLIN)


class LocalBus:
    """The container's in-memory routes: (publisher endpoint, topic frame) -> its subscribers in this process.

    ``endpoints``: where the container's publishers are reached (what the other nodes' configs connect to)."""

    def __init__(self, endpoints, run_queue: deque):
        self.endpoints = set(endpoints)
        self.run_queue = run_queue
        self.subscribers: list[ComposedSubscriber] = []
        self._routes: dict[tuple[str, bytes], list] = {}

    def changed(self) -> None:
        self._routes.clear()

    def hand_over(self, endpoint: str, frame: bytes, msg: dict) -> None:
        """A message published at ``endpoint`` to its subscribers here: their inbox, their node on the run queue."""
        subs = self._routes.get((endpoint, frame))
        if subs is None:
            subs = self._routes[(endpoint, frame)] = [s for s in self.subscribers
                                                      if endpoint in s.local and frame in s.local_frames]
        for sub in subs:
            sub.inbox.append((frame, msg))
            slot = sub.slot
            if sub.wakes and not slot.queued:
                slot.queued = True
                self.run_queue.append(slot)


class ComposedPublisher(Publisher):
    """The bus's Publisher (ZeroMQ, byte for byte), whose checked map also goes to the container's subscribers."""

    def __init__(self, bus: LocalBus, reached_at: str, ctx: zmq.Context, endpoint: str, **options):
        super().__init__(ctx, endpoint, **options)
        self.bus = bus
        self.reached_at = reached_at  # the endpoint the others connect to (a tcp bind address may differ)
        self._local_frames: dict[str, bytes] = {}

    def publish(self, topic: str, mtype, msg: dict, source_stamp_ns: int | None = None) -> dict:
        out = super().publish(topic, mtype, msg, source_stamp_ns)
        frame = self._local_frames.get(topic)
        if frame is None:
            frame = self._local_frames[topic] = topic_frame(topic)
        self.bus.hand_over(self.reached_at, frame, out)
        return out


class ComposedSubscriber(Subscriber):
    """A node's subscriber in a container: the container's publishers in memory (``inbox``), the others on ZeroMQ."""

    def __init__(self, bus: LocalBus, slot: ContainerSlot, wakes: bool, ctx: zmq.Context, **options):
        super().__init__(ctx, **options)
        self.bus, self.slot, self.wakes = bus, slot, wakes
        self.inbox: list = []
        self.local: set[str] = set()  # the container's endpoints this subscriber takes from
        self.local_frames: set[bytes] = set()
        bus.subscribers.append(self)
        bus.changed()

    def connect(self, endpoint: str) -> None:
        if endpoint in self.bus.endpoints:
            self.local.add(endpoint)
            self.bus.changed()
        else:
            super().connect(endpoint)

    def subscribe(self, topic: str) -> None:
        super().subscribe(topic)
        self.local_frames.add(topic_frame(topic))
        self.bus.changed()

    def zmq_readable(self) -> bool:
        return bool(self.endpoints) and bool(self.sock.getsockopt(_EVENTS) & _POLLIN)

    def readable(self) -> bool:
        return bool(self.inbox) or self.zmq_readable()

    def recv_pending(self, limit: int = 1000) -> list:
        out, self.inbox = self.inbox, []
        if self.zmq_readable():
            out.extend(super().recv_pending(limit))
        return out

    def take_zmq(self) -> None:
        """What ZeroMQ holds, into the inbox behind what was handed over (the executor's poll saw it readable)."""
        if self.zmq_readable():
            self.inbox.extend(super().recv_pending())

    def close(self) -> None:
        super().close()
        if self in self.bus.subscribers:
            self.bus.subscribers.remove(self)
            self.bus.changed()
        self.inbox = []


class ContainerTransport(ZmqTransport):
    """ZeroMQ and the wall clock, as a node process has, with the container's in-memory hand-over."""

    def __init__(self, bus: LocalBus, slot: ContainerSlot, reached_at: str, ctx: zmq.Context | None = None):
        super().__init__(ctx)
        self.bus, self.slot, self.reached_at = bus, slot, reached_at

    def publisher(self, endpoint: str, **options) -> ComposedPublisher:
        return ComposedPublisher(self.bus, self.reached_at, self.ctx, endpoint, **options)

    def subscriber(self, wakes: bool = True, **options) -> ComposedSubscriber:
        return ComposedSubscriber(self.bus, self.slot, wakes, self.ctx, **options)


def local_wiring(configs: list[NodeConfig], reached_at: dict[str, str]) -> None:
    """Lower each publisher's ``expected_subscribers`` by the subscriptions the container makes in memory (no
    ZeroMQ notice comes for them): a node of the container connected to another's endpoint, per topic."""
    by_endpoint = {reached_at[c.name]: c for c in configs}
    for c in configs:
        for topic, endpoints in c.connect.items():
            for ep in endpoints:
                pub = by_endpoint.get(ep)
                if pub is not None and pub is not c and pub.expected_subscribers.get(topic, 0) > 0:
                    pub.expected_subscribers[topic] -= 1
                    if not pub.expected_subscribers[topic]:
                        del pub.expected_subscribers[topic]


def build(configs: list[NodeConfig], reached_at: dict[str, str]) -> ContainerExecutor:
    """The container's nodes on one executor: wiring, transports, construction in the given (the graph's) order."""
    local_wiring(configs, reached_at)
    run_queue: deque = deque()
    bus = LocalBus(reached_at.values(), run_queue)
    slots = []
    ctx = zmq.Context.instance()
    for i, config in enumerate(configs):
        slot = ContainerSlot(i, config.name)
        cls = find_node_class(importlib.import_module(config.module))
        slot.node = cls(config, transport=ContainerTransport(bus, slot, reached_at[config.name], ctx))
        slot.alive = True
        slots.append(slot)
    return ContainerExecutor(slots, run_queue)


def main(argv: list[str] | None = None) -> int:
    """``python -m passive_haptics.graph.container CONFIG.json``: {"name", "configs": [node config paths],
    "reached_at": {node: endpoint}}, written by the launcher."""
    from passive_haptics.graph.bus import gate_peers
    from passive_haptics.graph.runner import die_with_parent, resolve_module, set_cpus, set_realtime_priority
    from passive_haptics.graph.runsecret import given_secret

    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1:
        print("usage: python -m passive_haptics.graph.container CONTAINER.json", file=sys.stderr)
        return 2
    with open(argv[0]) as fh:
        spec = json.load(fh)
    given_secret()
    parent = os.getppid()
    die_with_parent()
    if os.getppid() != parent:
        return 1
    cpus = [int(c) for c in os.environ.get("PHD_CPUS", "").split(",") if c]
    warning = " ".join(w for w in (set_cpus(cpus), set_realtime_priority(int(os.environ.get("PHD_REALTIME_PRIORITY", "0") or 0))) if w)
    gate_peers()  # as a node process's (graph/runner.py)
    configs = [NodeConfig.load(p) for p in spec["configs"]]
    for c in configs:
        c.module = resolve_module(c.module)
    try:
        executor = build(configs, spec["reached_at"])
    except Exception:  # a node that cannot be constructed: the container, like its process, does not start
        traceback.print_exc()
        return 1
    if warning:
        for slot in executor.slots:
            slot.node.warn(warning)
    try:
        return executor.run()
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        zmq.Context.instance().destroy()  # what the publishers still hold goes out within their LINGER (graph/runner.py)


if __name__ == "__main__":
    sys.exit(main())
