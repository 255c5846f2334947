"""Foxglove bridge: a live view of the experiment over the Foxglove WebSocket protocol.

Serves ws://HOST:PORT (127.0.0.1:8765 by default, as Foxglove's own bridges do)
with foxglove-sdk and orjson, an optional extra (``pip install 'passive-haptics[viz]'``),
and publishes, at ``rate_hz`` (a display needs 30-60 Hz, not the 1 kHz of the
loop: on a timer, only the newest message of each state topic is decoded and
sent). The state topics come from the publishers' sampled feed (graph/bus.py:
one message per topic per 1 / (2 rate_hz), the first after each boundary of a
grid all publishers share), read on the frame timer from a socket of the
bridge's own that is never polled, so the loop's 1 kHz messages cost the bridge
nothing and a frame's samples come from one turn of the loop
(``superseded_states`` in its status counts samples never decoded). A topic
from outside the graph ([[external]]) has no sampled feed and is read whole.
Each message sent is encoded once, by orjson; and, as Foxglove's own bridges
do, a state topic is subscribed only while a viewer subscribes to its channel
or to the scene that draws it, so with nobody watching the bridge receives none of them:

- ``/scene`` (``foxglove.SceneUpdate``): the arm, the walls, the desired and
  displayed force arrows, the FME and the passive FME (``records.foxglove``);
- ``/tf`` (``foxglove.FrameTransforms``) and ``/joint_states`` (``foxglove.JointStates``);
- ``/log`` (``foxglove.Log``): events, node status changes, brake watchdog changes, at once;
- every graph topic as JSON with its JSON Schema, for plots (events: every message).

The walls and link lengths come from the run's ``graph.json`` (the wall node's
parameters), read when the graph starts. Times are wall-clock: a message's
``stamp_ns`` (monotonic) plus this host's wall − monotonic offset. The WebSocket
is unauthenticated: keep it on 127.0.0.1, a trusted network, or an SSH tunnel
(docs/visualization.md).
"""

from __future__ import annotations

import importlib
import json
import os
import time

import zmq

from passive_haptics.graph.bus import TOPIC_END, split_topic, topic_frame
from passive_haptics.graph.node import STATUS_TOPIC, Node, NodeParams, ParameterError, param
from passive_haptics.messages import MessageError, decode, lookup
from passive_haptics.records.foxglove import (LOG_TOPIC, TOPIC_SCHEMAS, Frames, Geometry, geometry_from_manifest,
                                              pair_fields, schema_bytes, viewer_message, viewer_schema)

INSTALL_HINT = "pip install 'passive-haptics[viz]'"
# Topics whose every message matters (log lines, events); the node runtime delivers these. The others
# (the 1 kHz state topics) are read here, on the frame timer, from the sampled feed on a socket of the
# bridge's own that is never polled: the newest sample of each is decoded, the rest are only received.
EVERY_MESSAGE_TYPES = ("Event", "NodeStatus", "BrakeStatus")
SAMPLES_PER_FRAME = 2  # the sampled feed's rate over the frame rate (sample_rate_hz)
STATE_DRAIN_LIMIT = 4000  # messages taken per frame: 120 k/s at 30 Hz, 20x what a 1 kHz graph sends


def drain_newest(sock: zmq.Socket, limit: int) -> tuple[dict[bytes, bytes | None], int]:
    """What ``sock`` has queued, without blocking: the newest payload of each topic frame (None when that
    message was malformed: not two frames, or a head that is no topic frame), and how many messages were
    taken (at most ``limit``).

    Only the newest of a topic is kept, as frames rather than bytes until then: ``Frame.more`` costs
    no ``getsockopt`` (which converts its option to an enum in pyzmq 27), so a message costs about
    1.5 µs here against 3.5 µs through ``Subscriber.recv_pending``; at 1 kHz per watched topic the
    receive is most of the bridge's CPU with a viewer on every channel.
    """
    newest: dict[bytes, zmq.Frame | None] = {}
    recv, nb = sock.recv, zmq.NOBLOCK
    taken = 0
    try:
        while taken < limit:
            head = recv(nb, copy=False)
            taken += 1
            if not head.more:
                newest[head.bytes] = None  # one frame: not ours
                continue
            payload = recv(nb, copy=False)
            if payload.more:
                while recv(nb, copy=False).more:  # three frames or more: drop the rest of it
                    pass
                payload = None
            newest[head.bytes] = payload
    except zmq.Again:
        pass
    # a head that is no topic frame, checked once per topic rather than per message
    return {k: None if f is None or not k.endswith(TOPIC_END) else f.bytes for k, f in newest.items()}, taken


def foxglove_sdk():
    """The foxglove-sdk module (and orjson, the ``viz`` extra's JSON encoder), or ImportError saying how to install it."""
    for module, dist in (("foxglove", "foxglove-sdk"), ("orjson", "orjson")):
        try:
            importlib.import_module(module)
        except ImportError as exc:
            raise ImportError(f"the foxglove_bridge node needs {dist} ({exc}): {INSTALL_HINT}") from None
    return importlib.import_module("foxglove")


def json_encoder():
    """bytes of a message as JSON: orjson, 15x the standard library's speed on a scene (20 against 320 µs);
    numpy scalars and arrays as numbers and lists, compact separators."""
    import orjson

    dumps, option = orjson.dumps, orjson.OPT_SERIALIZE_NUMPY

    def to_json(msg) -> bytes:
        return dumps(msg, option=option)

    return to_json


class FoxgloveBridge(Node):
    description = "Live Foxglove view: scene, transforms, joint states, log lines and every topic as JSON, at rate_hz."
    in_process = False  # a WebSocket on the wall clock
    subscribes_all = True

    class Params(NodeParams):
        host: str = param("127.0.0.1", doc="address to serve on (0.0.0.0: every interface; the WebSocket is unauthenticated)")
        port: int = param(8765, doc="TCP port of the WebSocket (0: any free port)", minimum=0, maximum=65535)
        rate_hz: float = param(30.0, unit="Hz", doc="frames sent per second (newest message of each topic)",
                               minimum=1.0, maximum=200.0)
        topics: list[str] = param([], doc="graph topics to send as JSON (empty: all)")
        include_status: bool = param(True, doc="also send node_status as JSON (its changes are log lines either way)")
        sampled_feed: bool = param(True, doc="read the state topics from the publishers' sampled feed, 2 x rate_hz "
                                             "(false: every message, as a recorder reads them; about 1.5x the bridge's CPU)")

    params: Params

    @classmethod
    def sample_rate_hz(cls, p) -> float:
        """The sampled feed it reads (graph/bus.py): twice the frame rate, so each frame has a sample at most
        half a frame old, whatever the phase of its timer to the samples' grid."""
        return SAMPLES_PER_FRAME * p.rate_hz if p.sampled_feed else 0.0

    @classmethod
    def check_params(cls, p) -> None:
        try:
            foxglove_sdk()
        except ImportError as exc:
            raise ParameterError("", str(exc)) from None  # the launch check says so before anything starts

    def wants_topic(self, topic: str) -> bool:
        return self.config.all_topics.get(topic) in EVERY_MESSAGE_TYPES

    def setup(self) -> None:
        fox = foxglove_sdk()
        p = self.params
        self.offset_ns = time.time_ns() - time.monotonic_ns()
        self.encode = json_encoder()  # once per message sent: the SDK's own encoding is the standard library's
        self.fox_ctx = fox.Context()
        self.replay_status = False
        # every channel before the server: a viewer that connects while channels are still being made can
        # lose its subscriptions to them without a word from the SDK (2 of 30 early connections lost some)
        self.channels = {}
        for topic, name in TOPIC_SCHEMAS.items():
            self.channels[topic] = self._channel(fox, topic, name, schema_bytes(name))
        self.pairs = {}  # graph topic -> its [x, y] pair fields, sent as {x, y} objects (viewer_schema)
        self.every = set()  # topics sent message by message: events are rare and each one matters
        for topic, type_name in sorted(self.config.all_topics.items()):
            if (p.topics and topic not in p.topics) or (topic == STATUS_TOPIC and not p.include_status):
                continue
            mtype = lookup(type_name)
            self.channels[topic] = self._channel(fox, topic, mtype.name, viewer_schema(mtype),
                                                 {"type": mtype.name, "version": str(mtype.version)})
            self.pairs[topic] = pair_fields(mtype)
            if mtype.name == "Event":
                self.every.add(topic)
        self.server = fox.start_server(name=f"passive-haptics {self.name}", host=p.host, port=p.port, context=self.fox_ctx,
                                       server_listener=_Listener(self))
        self.state_sub = self.own_subscriber(hwm=STATE_DRAIN_LIMIT)  # a backlog of at most one drain
        self.state_types = {}
        sampled = 0
        for topic, type_name in self.config.all_topics.items():
            if type_name not in EVERY_MESSAGE_TYPES:
                self.state_types[topic] = lookup(type_name)
                # the publisher's sampled feed where it has one; every message of a topic from outside the graph
                endpoints = self.config.samples.get(topic) or self.config.connect.get(topic, [])
                sampled += topic in self.config.samples
                for ep in endpoints:
                    self.state_sub.connect(ep)
        # subscribed while watched (``watch_states``): connected now, so a viewer's first frame needs no handshake
        self.frames = Frames(Geometry([0.3, 0.3]))
        self.pending: dict[str, dict] = {}
        self.fresh_state = False
        self.add_timer(1.0 / p.rate_hz, self.send_frame)
        self.counters.update(frames=0, sent=0, received_states=0, superseded_states=0, decoded_states=0,
                             sampled_topics=sampled)
        self.info = f"ws://{p.host}:{self.server.port}"
        print(f"[{self.name}] Foxglove WebSocket on {self.info}", flush=True)

    def _channel(self, fox, topic: str, schema_name: str, data: bytes, metadata: dict | None = None):
        schema = fox.Schema(name=schema_name, encoding="jsonschema", data=data)
        return fox.Channel(topic, schema=schema, message_encoding="json", context=self.fox_ctx, metadata=metadata)

    def on_start(self) -> None:
        # The runtime subscribed its socket to every topic for the launcher's wiring (which counts
        # subscriptions before the start); now wired, it need not wake up for the state topics read
        # on the frame timer. Best effort: a runtime without that socket only costs more CPU.
        runtime_sub = getattr(self.subscriber, "sock", None)
        if runtime_sub is not None:
            for topic in self.state_types:
                runtime_sub.setsockopt(zmq.UNSUBSCRIBE, topic_frame(topic))
        try:
            with open(os.path.join(self.run_dir, "graph.json")) as fh:
                self.frames.geo = geometry_from_manifest(json.load(fh), self.run_dir)
        except (OSError, ValueError) as exc:
            self.warn(f"no graph.json ({exc}): the arm is drawn with 0.3 m links and no walls")

    def on_message(self, topic: str, msg: dict) -> None:
        """Events, node status and brake status: each one, for the log lines."""
        wall_ns = msg["stamp_ns"] + self.offset_ns
        for line in self.frames.log.of(topic, msg, wall_ns):
            self._send(LOG_TOPIC, line, wall_ns)
        if topic in self.every:
            self._send(topic, msg, wall_ns)
        elif topic in self.channels:
            self.pending[topic] = msg

    def watched_states(self) -> set[str]:
        """The state topics some viewer needs now: those of its subscribed channels, and what the scene draws."""
        want = {t for t in self.state_types if t in self.channels and self.channels[t].has_sinks()}
        if any(self.channels[t].has_sinks() for t in TOPIC_SCHEMAS):
            want.update(t for t in self.frames.topics if t in self.state_types)
        return want

    def watch_states(self) -> None:
        """Subscribe the state socket to what is watched and no more (a viewer joined, left or changed panels)."""
        want = self.watched_states()
        for topic in want - self.state_sub.topics:
            self.state_sub.subscribe(topic)
        for topic in self.state_sub.topics - want:
            self.state_sub.unsubscribe(topic)
            self.frames.latest.pop(topic, None)  # no stale arm when it is watched again
        self.counters["watched_states"] = len(want)

    def take_states(self) -> None:
        """Everything queued on the state topics; the newest message of each is decoded and kept."""
        # one bounded drain per frame: the frame timer stays on time when the graph outruns the bridge
        newest, taken = drain_newest(self.state_sub.sock, STATE_DRAIN_LIMIT)
        c = self.counters
        c["received_states"] += taken
        c["superseded_states"] += taken - len(newest)  # received, replaced by a newer one, never decoded
        for frame, payload in newest.items():
            topic = split_topic(frame)
            mtype = self.state_types.get(topic)
            if mtype is None or payload is None:
                continue
            try:
                msg = decode(payload, mtype)
            except MessageError as exc:
                c["decode_errors"] += 1
                self.warn(f"rejected message on '{topic}': {exc}", key=f"decode:{topic}")
                continue
            c["decoded_states"] += 1
            self.frames.take(topic, msg)
            if topic == self.frames.topics[0]:
                self.fresh_state = True
            if topic in self.channels:
                self.pending[topic] = msg

    def send_frame(self) -> None:
        self.watch_states()
        self.take_states()
        if self.replay_status:  # a viewer subscribed to the log: show it every node's state first
            self.replay_status = False
            for line in self.frames.log.current():
                self._send(LOG_TOPIC, line, time.time_ns())
        pending, self.pending = self.pending, {}
        for topic, msg in pending.items():
            self._send(topic, msg, msg["stamp_ns"] + self.offset_ns)
        if not self.fresh_state or not any(self.channels[t].has_sinks() for t in TOPIC_SCHEMAS):
            return
        self.fresh_state = False
        js = self.frames.latest[self.frames.topics[0]]
        wall_ns = js["stamp_ns"] + self.offset_ns
        for topic, msg in self.frames.frame(wall_ns):
            self._send(topic, msg, wall_ns)
        self.counters["frames"] += 1

    def _send(self, topic: str, msg: dict, wall_ns: int) -> None:
        channel = self.channels[topic]
        if channel.has_sinks():  # nobody subscribed: no JSON to encode
            msg = viewer_message(msg, self.pairs.get(topic, ()))
            channel.log(self.encode(msg), log_time=wall_ns)
            self.counters["sent"] += 1

    def teardown(self) -> None:
        sub = getattr(self, "state_sub", None)
        if sub is not None:
            sub.close()
        server = getattr(self, "server", None)
        if server is not None:
            server.stop()


class _Listener:
    """The SDK's server callbacks (on its own threads): only set a flag the node's loop reads."""

    def __init__(self, node: FoxgloveBridge):
        self.node = node

    def on_subscribe(self, client, channel) -> None:
        if channel.topic == LOG_TOPIC:
            self.node.replay_status = True

    def on_unsubscribe(self, client, channel) -> None:
        pass

    def on_client_advertise(self, client, channel) -> None:
        pass

    def on_client_unadvertise(self, client, client_channel_id) -> None:
        pass


NODE = FoxgloveBridge
