"""The publishers' sampled feed (graph/bus.py): one message per topic per grid period, on a socket of its own.

Real ZeroMQ sockets on inproc endpoints; the publisher's stamp clock is replaced by a counter so that the
grid boundaries each message falls between are known exactly.
"""

from __future__ import annotations

import time

import pytest
import zmq

from passive_haptics.graph.bus import Publisher, Subscriber, split_topic
from passive_haptics.messages import JointState, decode

PERIOD_NS = 10_000_000  # a 100 Hz sampled feed
STEP_NS = 1_000_000  # messages published every 1 ms


def joint_state(i: int) -> dict:
    return JointState.make(q_rad=[0.001 * i, 0.0], qdot_rad_s=[0.0, 0.0], tau_h_N_m=[0.0, 0.0], valid=[True, True])


class Stamps:
    """The publisher's stamp clock: now, moved on by hand."""

    def __init__(self, start_ns: int):
        self.now_ns = start_ns

    def __call__(self) -> int:
        return self.now_ns


@pytest.fixture
def feed():
    ctx = zmq.Context()
    pub = Publisher(ctx, "inproc://main", sample_endpoint="inproc://samples", sample_period_ns=PERIOD_NS)
    stamps = pub.time_ns = Stamps(5 * PERIOD_NS + 3 * STEP_NS)  # mid-period: the first message is a sample
    main, samples = Subscriber(ctx), Subscriber(ctx)
    main.connect("inproc://main")
    samples.connect("inproc://samples")
    for s in (main, samples):
        s.subscribe("joint_state")
    yield pub, stamps, main, samples
    for s in (main, samples):
        s.close()
    pub.close()
    ctx.term()


def wait_readable(sub: Subscriber) -> None:
    end = time.monotonic() + 10
    while not sub.sock.poll(10):
        assert time.monotonic() < end, "nothing arrived"


def test_the_feed_carries_the_first_message_after_each_boundary_and_the_bus_every_message(feed):
    pub, stamps, main, samples = feed
    time.sleep(0.05)  # inproc subscriptions are applied on the publisher's next send; a first send settles them
    sent = []
    for i in range(47):  # 5.03 .. 9.63 periods: boundaries at 6, 7, 8, 9 periods
        msg = pub.publish("joint_state", JointState, joint_state(i))
        sent.append(msg["stamp_ns"])
        stamps.now_ns += STEP_NS
    wait_readable(samples)
    got = [decode(p, JointState)["stamp_ns"] for _, p in samples.recv_pending()]
    assert got == [s for k, s in enumerate(sent) if k == 0 or s // PERIOD_NS > sent[k - 1] // PERIOD_NS]
    assert [s // PERIOD_NS for s in got] == [5, 6, 7, 8, 9]
    wait_readable(main)
    assert len(main.recv_pending()) == 47  # the bus itself is untouched
    assert pub.sampled["joint_state"] == 5 and pub.sent["joint_state"] == 47


def test_each_topic_has_its_own_grid_and_an_unsubscribed_one_reaches_nobody(feed):
    pub, stamps, main, samples = feed
    time.sleep(0.05)
    for i in range(25):
        pub.publish("joint_state", JointState, joint_state(i))
        pub.publish("joint_state_raw", JointState, joint_state(i))
        stamps.now_ns += STEP_NS
    wait_readable(samples)
    got = samples.recv_pending()
    assert {split_topic(f) for f, _ in got} == {"joint_state"}  # ZeroMQ filters on the publishing side
    assert len(got) == 3  # 5.3, 6.0, 7.0 periods
    assert pub.sampled == {"joint_state": 3, "joint_state_raw": 3}  # copied to the feed, matched by no subscriber


def test_packed_publications_are_sampled_too(feed):
    from passive_haptics.graph.bus import pack_body

    pub, stamps, main, samples = feed
    time.sleep(0.05)
    packed = pack_body(JointState, joint_state(1))
    for _ in range(12):
        pub.time_ns = stamps  # publish_packed stamps with the monotonic clock: the grid still applies
        pub.publish_packed("joint_state", packed)
        time.sleep(0.002)
    wait_readable(samples)
    got = [decode(p, JointState) for _, p in samples.recv_pending()]
    assert 1 <= len(got) <= 12 and pub.sampled["joint_state"] == len(got)
    assert all(m["q_rad"] == [0.001, 0.0] for m in got)


def test_a_viewer_that_falls_behind_loses_samples_and_never_blocks_the_publisher():
    from passive_haptics.graph.bus import SAMPLE_HWM

    ctx = zmq.Context()
    pub = Publisher(ctx, "inproc://main2", sample_endpoint="inproc://samples2", sample_period_ns=1)
    sub = Subscriber(ctx, hwm=1)
    sub.connect("inproc://samples2")
    sub.subscribe("joint_state")
    time.sleep(0.05)
    for i in range(4 * SAMPLE_HWM):  # every message a sample; the viewer reads none of them
        pub.publish("joint_state", JointState, joint_state(i))
    assert pub.sent["joint_state"] == pub.sampled["joint_state"] == 4 * SAMPLE_HWM  # none of it waited
    wait_readable(sub)
    held = len(sub.recv_pending(limit=10 * SAMPLE_HWM))
    assert 0 < held <= SAMPLE_HWM + 1  # the queues toward the viewer filled: the rest were dropped
    sub.close()
    pub.close()
    ctx.term()


def test_a_sample_endpoint_needs_a_period():
    ctx = zmq.Context()
    with pytest.raises(ValueError, match="sample_period_ns"):
        Publisher(ctx, "inproc://main3", sample_endpoint="inproc://samples3", sample_period_ns=0)
    ctx.term()


def test_a_graph_with_the_bridge_asks_for_the_feed_at_twice_its_frame_rate_and_viz_sampled_false_for_none():
    import os

    pytest.importorskip("foxglove")
    from graphutil import REPO
    from passive_haptics.graph.launch import load_launch

    path = os.path.join(REPO, "launch", "virtual_wall.toml")

    def rates(*args):
        desc = load_launch(path, dict(a.split("=", 1) for a in args))
        return {n.name: n.sample_rate_hz for n in desc.nodes if n.sample_rate_hz}

    assert rates() == {}  # no viewer: no feed
    assert rates("viz=foxglove") == {"foxglove_bridge": 60.0}
    assert rates("viz=foxglove", "viz_rate=50") == {"foxglove_bridge": 100.0}
    assert rates("viz=foxglove", "viz_sampled=false") == {}
