"""The live bridge's own pieces (nodes/foxglove_bridge.py): the newest-only drain of the state topics and its JSON."""

from __future__ import annotations

import json
import math
import time

import numpy as np
import pytest
import zmq

from passive_haptics.messages import JointState, decode, encode
from passive_haptics.records import foxglove as fx

jsonschema = pytest.importorskip("jsonschema")
pytest.importorskip("orjson")
from passive_haptics.nodes.foxglove_bridge import drain_newest, json_encoder  # noqa: E402

from test_foxglove_scene import T0, contact, diagnostics, geometry, state  # noqa: E402


@pytest.fixture
def pub_sub():
    ctx = zmq.Context()
    pub, sub = ctx.socket(zmq.PUB), ctx.socket(zmq.SUB)
    for s in (pub, sub):
        s.setsockopt(zmq.LINGER, 0)
    pub.bind("inproc://states")
    sub.connect("inproc://states")
    for topic in (b"joint_state\0", b"wall_contact\0", b"brake_command\0", b"probe\0"):
        sub.setsockopt(zmq.SUBSCRIBE, topic)
    end = time.monotonic() + 10
    while not sub.poll(10):  # the subscription reaches the publisher asynchronously
        assert time.monotonic() < end, "the subscription never reached the publisher"
        pub.send_multipart([b"probe\0", b"x"])
    while sub.poll(0):
        sub.recv_multipart()
    yield pub, sub
    pub.close()
    sub.close()
    ctx.term()


def stamped(msg: dict, seq: int = 0) -> bytes:
    """A message as a node publishes it: the header filled in, msgpack."""
    msg.update(stamp_ns=T0 + seq, seq=seq, source_stamp_ns=T0 + seq)
    return encode(msg)


def joint_state(i: int) -> bytes:
    return stamped(JointState.make(q_rad=[0.1 * i, 0.2], qdot_rad_s=[0.0, 0.0], tau_h_N_m=[0.0, 0.0], valid=[True, True]), i)


def test_the_drain_keeps_the_newest_payload_of_each_topic_and_counts_every_message(pub_sub):
    pub, sub = pub_sub
    for i in range(10):
        pub.send_multipart([b"joint_state\0", (joint_state(i))])
    wc = [stamped(contact(), i) for i in range(3)]
    for payload in wc:
        pub.send_multipart([b"wall_contact\0", payload])
    assert sub.poll(5000)  # inproc: everything sent is queued once the first part is
    newest, taken = drain_newest(sub, limit=100)
    assert taken == 13
    assert set(newest) == {b"joint_state\0", b"wall_contact\0"}
    assert decode(newest[b"joint_state\0"], JointState)["q_rad"][0] == pytest.approx(0.9)  # the 10th, the newest
    assert newest[b"wall_contact\0"] == wc[-1]
    assert drain_newest(sub, limit=100) == ({}, 0)  # nothing left, and no blocking


def test_the_drain_marks_malformed_messages_and_stays_in_step(pub_sub):
    pub, sub = pub_sub
    pub.send_multipart([b"joint_state\0", (joint_state(1))])
    pub.send(b"brake_command\0")  # one frame
    pub.send_multipart([b"wall_contact\0", b"a", b"b"])  # three frames
    pub.send_multipart([b"joint_state\0", (joint_state(2))])
    assert sub.poll(5000)
    newest, taken = drain_newest(sub, limit=100)
    assert taken == 4
    assert newest[b"brake_command\0"] is None and newest[b"wall_contact\0"] is None
    assert decode(newest[b"joint_state\0"], JointState)["q_rad"][0] == pytest.approx(0.2)  # read in step after them


def test_the_drain_takes_at_most_its_limit_and_leaves_the_rest_queued(pub_sub):
    pub, sub = pub_sub
    for i in range(5):
        pub.send_multipart([b"joint_state\0", (joint_state(i))])
    assert sub.poll(5000)
    newest, taken = drain_newest(sub, limit=3)
    assert taken == 3 and decode(newest[b"joint_state\0"], JointState)["q_rad"][0] == pytest.approx(0.2)
    newest, taken = drain_newest(sub, limit=3)
    assert taken == 2 and decode(newest[b"joint_state\0"], JointState)["q_rad"][0] == pytest.approx(0.4)


def test_the_json_is_what_the_standard_library_reads_and_valid_against_the_schemas():
    encode_json = json_encoder()
    geo = geometry()
    frames = [(fx.TOPIC_SCHEMAS[t], m) for t, m in
              [(fx.SCENE_TOPIC, fx.scene_update(geo, T0, state(), contact(), diagnostics())),
               (fx.TF_TOPIC, fx.frame_transforms(geo, T0, state())), (fx.JOINTS_TOPIC, fx.joint_states(geo, T0, state()))]]
    for name, msg in frames:
        data = encode_json(msg)
        assert isinstance(data, bytes) and json.loads(data) == json.loads(json.dumps(msg))
        jsonschema.validate(json.loads(data), fx.WELL_KNOWN_SCHEMAS[name])
    graph_msg = {**contact(), "penetration_m": np.float64(0.005), "normal": np.array([0.0, -1.0])}
    assert json.loads(encode_json(graph_msg)) == json.loads(json.dumps(contact()))  # numpy values as numbers
    assert json.loads(encode_json({"x": 1e-5, "big": 2 ** 62, "pi": math.pi})) == {"x": 1e-5, "big": 2 ** 62, "pi": math.pi}


def test_a_viewer_that_connects_as_the_server_opens_is_offered_every_channel(monkeypatch):
    """The SDK can drop a viewer's subscription to a channel made while that viewer connects (no status says
    so; a CI run's viewer got /joint_states but never joint_state): the bridge makes every channel first."""
    import foxglove
    from websockets.sync.client import connect

    from nodeharness import NodeHarness
    from passive_haptics.nodes.foxglove_bridge import FoxgloveBridge

    first_offer: list[str] = []
    start_server = foxglove.start_server

    def start_and_connect(**kwargs):
        server = start_server(**kwargs)
        with connect(f"ws://127.0.0.1:{server.port}", subprotocols=["foxglove.sdk.v1", "foxglove.websocket.v1"], open_timeout=5) as ws:
            end = time.monotonic() + 5
            while not first_offer and time.monotonic() < end:
                try:
                    op = json.loads(ws.recv(timeout=0.2))
                except TimeoutError:
                    continue
                if op["op"] == "advertise":
                    first_offer.extend(ch["topic"] for ch in op["channels"])
        return server

    monkeypatch.setattr(foxglove, "start_server", start_and_connect)
    with NodeHarness(FoxgloveBridge, {"port": 0}, name="foxglove_bridge", setup=False) as h:
        h.node.config.all_topics = {"joint_state": "JointState", "wall_contact": "WallContact", "events": "Event"}
        h.node.setup()
        assert sorted(first_offer) == sorted(h.node.channels)
        assert {"joint_state", "wall_contact", "events", fx.JOINTS_TOPIC, fx.SCENE_TOPIC} <= set(first_offer)
