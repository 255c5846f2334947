"""One node on the in-process executor (``graph.executors.InprocExecutor`` and its transport), for unit tests: publish to its ports, collect what it
publishes, move its simulated time; its sockets are closed when the ``with`` block ends.

    with NodeHarness(Relay, {"keep_all": True}) as h:
        h.publish("joint_state", msg)          # dispatched at once, as the in-process scheduler does
        h.published("joint_state")             # what the node published there, decoded
        h.advance(0.5)                         # 0.5 s of simulated time: its timers run on their deadlines

``publishers``: port -> more endpoints the node is told publish there (beside the test's own), e.g. to lose one.

The node sees what a node of an ``--inproc`` graph sees (graph/inproc.py): messages encoded and checked by
the bus's Publisher, decoded and checked by ``Node.dispatch``, a clock on simulated time.
"""

from __future__ import annotations

import tempfile

from passive_haptics.graph.bus import topic_frame
from passive_haptics.graph.executors import InprocExecutor
from passive_haptics.graph.inproc import InprocBus, InprocPublisher, InprocSubscriber, InprocTransport, SimulatedTime, Slot
from passive_haptics.graph.node import Node, NodeConfig
from passive_haptics.graph.bus import split_topic
from passive_haptics.messages import decode

TEST_ENDPOINT = "inproc://test"  # the test's publisher, to every port the node subscribes


class NodeHarness:
    def __init__(self, cls: type[Node], params: dict | None = None, *, name: str = "node", run_dir: str | None = None,
                 clock: str = "lockstep", rate_hz: float = 1000.0, topics: dict | None = None, setup: bool = True,
                 publishers: dict | None = None):
        self._tmp = tempfile.TemporaryDirectory(prefix="phd-harness-") if run_dir is None else None
        self.time = SimulatedTime()
        self.bus = InprocBus(self.time)
        self.slot = Slot(0, None)
        publishes, subscribes = cls.ports_for(cls.params_of(params or {}))
        topics = {**{p: p for p in {**publishes, **subscribes}}, **(topics or {})}
        config = NodeConfig(name=name, module=cls.__module__, params=dict(params or {}), pub_endpoint=f"inproc://{name}",
                            topics=topics, connect={topics[p]: [TEST_ENDPOINT, *(publishers or {}).get(p, ())] for p in subscribes},
                            run_dir=run_dir or self._tmp.name, clock=clock, rate_hz=rate_hz)
        self.node = cls(config, transport=InprocTransport(self.bus, self.slot))
        self.slot.node, self.slot.alive = self.node, True
        self.ended: int | None = None  # the node's exit code once it stopped (its own request_stop, a failure)
        self.executor = InprocExecutor([self.slot], self.bus.run_queue, lambda slot, code: setattr(self, "ended", code))
        self._types = {topics[p]: d.type for p, d in {**publishes, **subscribes}.items()}
        self._pub = InprocPublisher(self.bus, TEST_ENDPOINT)
        self._collector = InprocSubscriber(self.bus, None)  # takes everything the node publishes, wakes nobody
        self._collector.connect(config.pub_endpoint)
        for p in publishes:
            self._collector.subscribe(topics[p])
        self._seen: dict[str, list[dict]] = {}
        if setup:
            self.node.setup()

    # -- in --------------------------------------------------------------
    def publish(self, topic: str, msg: dict, source_stamp_ns: int | None = None) -> dict:
        """``msg`` on ``topic`` (a subscribed port's topic) from the test, handled by the node at once."""
        out = self.queue(topic, msg, source_stamp_ns)
        self.deliver()
        return out

    def queue(self, topic: str, msg: dict, source_stamp_ns: int | None = None) -> dict:
        """``msg`` on ``topic`` from the test, queued in the node's inbox but not handled: what came while the
        node was busy (it reads it at its next wake-up, or within this one: ``Node.read_quiet``)."""
        return self._pub.publish(topic, self._types[topic], dict(msg), source_stamp_ns)

    def deliver(self) -> None:
        """The node's wake-ups for what is queued (``InprocExecutor.deliver``): its quiet inbox, then its waking
        inbox as one batch."""
        self.executor.deliver()

    def advance(self, seconds: float) -> None:
        """Simulated time moves on by ``seconds``; each timer deadline on the way runs the node's timers."""
        end = self.time.now_ns + int(round(seconds * 1e9))
        while True:
            due = [t.next_ns for t in self.node.timers if t.active]
            if not due or min(due) > end:
                break
            self.time.advance(max(min(due), self.time.now_ns))
            self.executor.deliver()
            self.executor.next_deadline_ns()
            self.executor.run_due(self.time.now_ns)
            self.executor.deliver()
        self.time.advance(end)

    # -- out -------------------------------------------------------------
    def published(self, topic: str) -> list[dict]:
        """Every message the node published on ``topic`` so far, decoded and checked, in order."""
        for frame, payload in self._collector.recv_pending():
            t = split_topic(frame)
            self._seen.setdefault(t, []).append(decode(payload, self._types[t]))
        return list(self._seen.get(topic, []))

    def close(self) -> None:
        """The node's teardown and final status (``InprocExecutor.end``, unless it stopped already), its sockets closed."""
        self.executor.end(self.slot)  # closes the node's sockets (nothing if it stopped already)
        self._collector.close()
        if self._tmp is not None:
            self._tmp.cleanup()

    def __enter__(self) -> "NodeHarness":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


__all__ = ["NodeHarness", "TEST_ENDPOINT", "topic_frame"]
