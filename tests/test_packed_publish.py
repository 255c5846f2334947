"""A body packed once and published with fresh headers (the replay's path), and a node reading its quiet
ports within a wake-up (the brake waiting for a command's own state)."""

import msgpack
import pytest
import zmq

from passive_haptics.graph.bus import Publisher, ipc_endpoint, pack_body
from passive_haptics.graph.node import Node, NodeConfig, Sub
from passive_haptics.messages import JointState, MessageError, decode


def capture(pub):
    """The payloads the publisher sends (each after its topic frame)."""
    sent = []
    pub.sock.send = lambda data, flags=0: None if flags else sent.append(data)
    return sent


def test_a_packed_body_goes_out_as_publish_sends_it_with_a_fresh_header(tmp_path):
    pub = Publisher(zmq.Context.instance(), ipc_endpoint(str(tmp_path), "p"))
    try:
        sent = capture(pub)
        body = JointState.make(q_rad=[0.1, 0.2], qdot_rad_s=[0.0, -1.5], tau_h_N_m=[0.3, 0.0], valid=[True, False])
        recorded = pub.publish("js", JointState, dict(body), source_stamp_ns=77)
        published = sent[-1]
        packed = pack_body(JointState, recorded)  # a recorded message, header and all: the header is dropped
        stamps = [pub.publish_packed("js", packed), pub.publish_packed("js", packed, source_stamp_ns=42)]
        a, b, c = (msgpack.unpackb(p) for p in (published, sent[-2], sent[-1]))
        assert list(a) == list(b)  # the same fields in the same order
        assert {k: v for k, v in a.items() if k not in ("seq", "stamp_ns", "source_stamp_ns")} == \
               {k: v for k, v in b.items() if k not in ("seq", "stamp_ns", "source_stamp_ns")}
        assert [b["seq"], c["seq"]] == [1, 2] and pub.sent["js"] == 3
        assert b["stamp_ns"] == b["source_stamp_ns"] == stamps[0]  # a source: its own stamp
        assert c["stamp_ns"] == stamps[1] and c["source_stamp_ns"] == 42
        assert decode(sent[-1], JointState)["qdot_rad_s"] == [0.0, -1.5]  # valid on the wire
    finally:
        pub.close()


def test_pack_body_refuses_a_body_too_large_for_its_type():
    with pytest.raises(MessageError):
        pack_body(JointState, JointState.make(q_rad=[0.0] * 100_000, qdot_rad_s=[0.0], tau_h_N_m=[0.0], valid=[True]))


class Waiter(Node):
    subscribes = {"state": Sub(JointState, latest=False, wakes=False)}

    def setup(self):
        self.seen = []

    def on_state(self, msg):
        self.seen.append(msg["seq"])


def test_read_quiet_waits_for_a_quiet_port_and_runs_its_handler_now(tmp_path):
    ep = ipc_endpoint(str(tmp_path), "src")
    ctx = zmq.Context()  # its own: after test_container.py's in-process hand-over the shared instance did not connect
    pub = Publisher(ctx, ep)
    node = Waiter(NodeConfig(name="w", module="x", run_dir=str(tmp_path), connect={"state": [ep]}), ctx=ctx)
    node.setup()
    try:
        assert not node.read_quiet(0.0)  # nothing queued, no wait
        sample = JointState.make(q_rad=[0.0], qdot_rad_s=[0.0], tau_h_N_m=[0.0], valid=[True])
        for _ in range(500):  # a fresh connection may lose its first messages: publish until one comes (bounded)
            pub.drain_subscriptions()
            pub.publish("state", JointState, dict(sample))
            if node.read_quiet(0.01):
                break
        assert node.seen, "nothing arrived"
        seq = pub.publish("state", JointState, dict(sample))["seq"]
        while seq not in node.seen and node.read_quiet(5.0):
            pass
        assert node.seen[-1] == seq
    finally:
        node.close()
        pub.close()
        ctx.term()


def test_a_nodrop_publisher_waits_on_a_full_queue_instead_of_dropping(tmp_path):
    """The replay's back-pressure at rate 0: with nodrop a send to a subscriber whose queue is full does not
    go (EAGAIN, without blocking here) instead of being dropped; without it, it is dropped and the send 'succeeds'."""
    ctx = zmq.Context()  # its own, as above
    for nodrop in (True, False):
        ep = ipc_endpoint(str(tmp_path), f"nd{nodrop}")
        pub = Publisher(ctx, ep, hwm=10, nodrop=nodrop)
        sub = ctx.socket(zmq.SUB)
        sub.setsockopt(zmq.RCVHWM, 10)
        sub.setsockopt(zmq.SUBSCRIBE, b"js\0")
        sub.connect(ep)
        try:
            for _ in range(500):  # the subscription arrived (bounded)
                if pub.sock.poll(10):
                    pub.drain_subscriptions()
                if pub.subscriptions.get("js"):
                    break
            refused = 0
            for _i in range(100_000):  # far more than both queues and the socket buffers hold; nobody reads
                try:
                    pub.sock.send(b"js\0", zmq.SNDMORE | zmq.NOBLOCK)
                    pub.sock.send(b"x" * 200)
                except zmq.Again:
                    refused += 1
                    break
            assert (refused == 1) is nodrop
        finally:
            sub.close(linger=0)
            pub.close()
    ctx.term()
