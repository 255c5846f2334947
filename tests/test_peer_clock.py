"""Stamps of another host ([[external]] clock = "offset" | "arrival"): the per-peer offset estimator
(a sliding minimum of receive - stamp), its guard against a jump, and the node translating a peer's
stamps into its own clock before the handler and the staleness checks see them."""

import random
import time

import pytest

from passive_haptics.graph.bus import topic_frame
from passive_haptics.graph.clock import PeerClock, PeerClockOffset, RealtimeClock
from passive_haptics.graph.node import Node, NodeConfig, Sub
from passive_haptics.messages import JointState, encode

PEER_AHEAD_NS = 5_000_000_000_000  # the peer booted 5000 s before us: its CLOCK_MONOTONIC is that far ahead


def test_the_offset_is_the_least_delay_over_the_window():
    rng = random.Random(3)
    est = PeerClockOffset(window=50)
    delays, offsets = [], []
    for k in range(400):
        d = rng.randint(200_000, 3_000_000)  # 0.2-3 ms of transport
        stamp = 10**9 * k + PEER_AHEAD_NS
        delays.append(d)
        offsets.append(est.sample(stamp - PEER_AHEAD_NS + d, stamp))
    for k, off in enumerate(offsets):  # exactly the brute-force minimum of the last 50 delays
        assert off == -PEER_AHEAD_NS + min(delays[max(0, k - 49):k + 1])
    assert len(est._mins) - est._head <= 50 and est.implausible == 0


def test_a_slow_first_message_does_not_fix_the_offset():
    est = PeerClockOffset(window=10)
    assert est.sample(50_000_000, 0) == 50_000_000  # the first message took 50 ms
    assert est.sample(1_001_000_000, 1_000_000_000) == 1_000_000  # the next 1 ms: the offset follows it down


def test_a_jump_into_the_peers_future_is_implausible_and_stale():
    est, clock = PeerClockOffset(window=10), RealtimeClock(time_ns=lambda: 10**12)
    for k in range(5):
        est.sample(10**9 * k + 1_000_000, 10**9 * k + PEER_AHEAD_NS)
    before = est.offset_ns
    forged = 2**63 - 1  # a stamp from the far future
    off = est.sample(10**12, forged)
    assert off == before and est.implausible == 1 and est.offset_ns == before  # not taken into the estimate
    assert clock.is_stale(forged + off, 0.005)  # judged with the offset as it was: from the future, stale


def test_arrival_replaces_the_stamps_with_the_receive_time():
    msg = {"stamp_ns": 123, "source_stamp_ns": 100}
    PeerClock("arrival").translate(msg, 999)
    assert msg == {"stamp_ns": 999, "source_stamp_ns": 999}
    with pytest.raises(ValueError):
        PeerClock("guess")


class Listener(Node):
    subscribes = {"remote_state": Sub(JointState)}

    def setup(self):
        self.seen = []

    def on_remote_state(self, msg):
        self.seen.append((msg["stamp_ns"], msg["source_stamp_ns"], self.clock.is_stale(msg["source_stamp_ns"], 0.005)))


def peer_msg(seq, stamp_ns):
    msg = JointState.make(q_rad=[0.0], qdot_rad_s=[0.0], tau_h_N_m=[0.0], valid=[True])
    msg.update(type="JointState", version=1, stamp_ns=stamp_ns, seq=seq, source_stamp_ns=stamp_ns - 1000)
    return encode(msg)


@pytest.mark.parametrize("mode", ["same_host", "offset", "arrival"])
def test_the_node_judges_a_peers_stamps_by_its_declared_clock(tmp_path, mode):
    peer_clocks = {} if mode == "same_host" else {"remote_state": {"clock": mode, "window": 20}}
    node = Listener(NodeConfig(name="l", module="x", run_dir=str(tmp_path), peer_clocks=peer_clocks))
    node.setup()

    frame = topic_frame("remote_state")
    for seq in range(5):
        node.dispatch([(frame, peer_msg(seq, time.monotonic_ns() + PEER_AHEAD_NS))])
    fresh = [not stale for _, _, stale in node.seen]
    if mode == "same_host":
        assert not any(fresh)  # a peer's clock read as ours: 5000 s in the future, never fresh
    else:
        assert all(fresh)  # translated into our clock: as fresh as they are
        s, src, _ = node.seen[-1]
        assert abs(time.monotonic_ns() - s) < 10**9 and s - src == (1000 if mode == "offset" else 0)
    node.close()
