"""Bounded inputs: a maximum message size per SUB socket, only the graph's subscriptions honoured."""

import contextlib
import os
import subprocess
import sys
import time

import msgpack
import pytest
import zmq
from zmq.utils.monitor import recv_monitor_message

from graphutil import Graph, node_status, wait_for, write
from passive_haptics.graph.bus import (CONNECTIONS_PER_PEER, FOREIGN_PER_PEER, Publisher, Subscriber, gate_peers, ipc_endpoint,
                                      process_start_ticks, topic_frame)
from passive_haptics.graph.node import Node, NodeConfig, Sub
from passive_haptics.messages import REGISTRY, JointState, MessageError, decode, encode
from passive_haptics.messages.schema import MAP_MAX_ENTRIES, MAX_ITEMS, MAX_JOINTS, NAME_MAX_BYTES, TEXT_MAX_BYTES

HEADER = {"stamp_ns": 2**64 - 1, "seq": 2**64 - 1, "source_stamp_ns": 2**64 - 1}


def largest(mtype) -> dict:
    """The largest valid message of a type: every array, map and string at its bound."""
    msg = {"type": mtype.name, "version": mtype.version, **HEADER}
    for f in mtype.fields:
        n = f.length if type(f.length) is int else MAX_JOINTS if f.length == "joints" else MAX_ITEMS
        item = {"float": -1.5e308, "int": -(2**63), "bool": True, "str": "é" * (TEXT_MAX_BYTES // 2)}
        if f.kind in item:
            msg[f.name] = item[f.kind]
        elif f.kind.startswith("map["):
            value = -1.5e308 if f.kind.endswith("float]") else -(2**63)
            msg[f.name] = {f"{i:03d}" + "k" * (NAME_MAX_BYTES - 3): value for i in range(MAP_MAX_ENTRIES)}
        elif f.kind == "float[][2]":
            msg[f.name] = [[-1.5e308, 1.5e308]] * n
        elif f.kind == "str[]":
            msg[f.name] = ["n" * NAME_MAX_BYTES] * n
        else:
            msg[f.name] = [item[f.kind[:-2]]] * n
    return msg


@pytest.mark.parametrize("name", sorted(REGISTRY))
def test_the_largest_valid_message_of_each_type_fits_its_bound(name):
    mtype = REGISTRY[name]
    msg = largest(mtype)
    payload = msgpack.packb(msg, use_bin_type=True)
    assert decode(payload, mtype) and len(payload) <= mtype.max_size_bytes
    assert mtype.max_size_bytes < 64 * 1024  # what a node's socket accepts is small: no 13 MB message


def test_a_publisher_refuses_a_message_beyond_the_bound():
    pub = Publisher(zmq.Context.instance(), "tcp://127.0.0.1:*")
    try:
        n = MAX_JOINTS + 30  # valid by schema, beyond the bound of at most 8 joints
        msg = JointState.make(q_rad=[0.1] * n, qdot_rad_s=[0.0] * n, tau_h_N_m=[0.0] * n, valid=[True] * n)
        with pytest.raises(MessageError, match="more than the largest valid JointState"):
            pub.publish("joint_state", JointState, msg)
        assert pub.sent["joint_state"] == 0
    finally:
        pub.close()


def test_an_oversized_message_disconnects_its_publisher_before_it_is_read():
    # ZeroMQ takes it for a protocol error: that publisher is cut off for good (no reconnect)
    ctx = zmq.Context.instance()
    pub = ctx.socket(zmq.XPUB)
    port = pub.bind_to_random_port("tcp://127.0.0.1")
    sub = Subscriber(ctx)
    sub.limit_message_size(JointState.max_size_bytes)
    try:
        sub.connect(f"tcp://127.0.0.1:{port}")
        sub.subscribe("joint_state")
        assert pub.poll(20000) and pub.recv() == b"\x01joint_state\0"
        mon = sub.sock.get_monitor_socket(zmq.EVENT_DISCONNECTED)
        pub.send_multipart([topic_frame("joint_state"), b"\x00" * 13_000_000])  # 13 MB
        assert mon.poll(20000), "the subscriber never dropped the publisher"
        assert recv_monitor_message(mon)["event"] == zmq.EVENT_DISCONNECTED
        sub.sock.disable_monitor()
        mon.close()
        assert sub.recv_pending() == []  # nothing of it was read
    finally:
        sub.close()
        pub.close(linger=0)


def test_a_subscription_longer_than_any_topic_disconnects_its_peer():
    ctx = zmq.Context.instance()
    pub = Publisher(ctx, "tcp://127.0.0.1:*")
    pub.honour_only(["joint_state", "node_status"])
    sub = ctx.socket(zmq.SUB)
    try:
        mon = sub.get_monitor_socket(zmq.EVENT_DISCONNECTED)
        sub.connect(pub.endpoint)
        sub.setsockopt(zmq.SUBSCRIBE, b"x" * 100_000)
        while not mon.poll(50):
            pub.drain_subscriptions()  # the notice never reaches the publisher's table
        assert recv_monitor_message(mon)["event"] == zmq.EVENT_DISCONNECTED
        sub.disable_monitor()
        mon.close()
        pub.drain_subscriptions()
        assert pub.foreign_subscriptions == 0 and not pub.subscriptions
    finally:
        sub.close(linger=0)
        pub.close()


def test_a_banned_process_loses_the_connections_its_monitor_never_reported(tmp_path):
    """The monitor's queue drops events when full (a flood of connections on a loaded machine: CI once saw +212 MB
    held by connections whose accept went unreported). Here no event is read at all: once the process (this one)
    holds more than FOREIGN_PER_PEER foreign subscriptions, the publisher finds its connections among the
    descriptors and ends every one, and each subscriber sees its connection drop."""
    ctx = zmq.Context.instance()
    pub = Publisher(ctx, ipc_endpoint(str(tmp_path), "pub"))
    pub.honour_only(["joint_state", "node_status"])
    subs = [ctx.socket(zmq.SUB) for _ in range(4)]
    mons = []
    try:
        for sub in subs:
            sub.setsockopt(zmq.RECONNECT_IVL, -1)  # a cut connection stays cut: its subscriber's monitor tells
            mons.append(sub.get_monitor_socket(zmq.EVENT_DISCONNECTED))
            sub.connect(pub.endpoint)
        for k in range(FOREIGN_PER_PEER + 40):
            subs[k % len(subs)].setsockopt(zmq.SUBSCRIBE, f"foreign/{k:06d}".encode())
        dropped = set()

        def all_dropped():
            pub.drain_subscriptions()
            dropped.update(i for i, mon in enumerate(mons) if mon.poll(0))
            return len(dropped) == len(subs)

        wait_for(all_dropped, timeout=60, what="every connection of the banned process to end")
        assert pub.peers_cut >= len(subs)
    finally:
        for sub in subs:
            sub.disable_monitor()
            sub.close(linger=0)
        for mon in mons:
            mon.close()
        pub.close()


def test_the_gate_refuses_a_process_beyond_its_connections_and_a_banned_one_in_the_handshake(tmp_path):
    """With the gate (a node process's), ZeroMQ asks the publisher in each handshake: of 40 connections of one
    process (this one), CONNECTIONS_PER_PEER finish it and the rest are refused before anything they send is
    read; a banned process is refused outright. Without the gate every one would finish (the node's own cut comes
    later, from its monitor, after ZeroMQ has read what they queued)."""
    ctx = zmq.Context()  # a context of its own: its ZAP endpoint is the gate's
    gate_peers()
    try:
        pub = Publisher(ctx, ipc_endpoint(str(tmp_path), "pub"))
    finally:
        gate_peers(False)
    subs, mons, outcome = [], [], {}
    finished = (zmq.EVENT_HANDSHAKE_SUCCEEDED, zmq.EVENT_HANDSHAKE_FAILED_AUTH, zmq.EVENT_HANDSHAKE_FAILED_PROTOCOL,
                zmq.EVENT_HANDSHAKE_FAILED_NO_DETAIL, zmq.EVENT_DISCONNECTED)

    def connect(n):
        for _ in range(n):
            sub = ctx.socket(zmq.SUB)
            sub.setsockopt(zmq.RECONNECT_IVL, -1)  # a refused connection stays refused
            mons.append(sub.get_monitor_socket(sum(finished)))
            sub.connect(pub.endpoint)
            subs.append(sub)

    def settled():
        for i, mon in enumerate(mons):
            while i not in outcome and mon.poll(0):
                event = recv_monitor_message(mon)["event"]
                if event in finished:
                    outcome[i] = event
        return len(outcome) == len(mons)

    try:
        connect(40)
        wait_for(settled, timeout=60, what="every handshake to end")
        ok = sum(e == zmq.EVENT_HANDSHAKE_SUCCEEDED for e in outcome.values())
        assert ok == CONNECTIONS_PER_PEER, outcome
        pub._banned.add((os.getpid(), process_start_ticks(os.getpid())))
        pub._live_counted.clear()
        pub._handshakes.clear()
        connect(1)
        wait_for(settled, timeout=60, what="the banned process's handshake to end")
        assert outcome[40] != zmq.EVENT_HANDSHAKE_SUCCEEDED
    finally:
        for sub in subs:
            sub.disable_monitor()
            sub.close(linger=0)
        for mon in mons:
            mon.close(linger=0)
        pub.close()
        ctx.term()


FLOOD = """
import sys, time, zmq
endpoint, connections, subscriptions, server_key = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
ctx = zmq.Context()
socks = []
for i in range(connections):
    s = ctx.socket(zmq.SUB)
    if server_key:  # a CURVE client with a key of its own, which the graph does not admit
        s.curve_publickey, s.curve_secretkey = zmq.curve_keypair()
        s.curve_serverkey = server_key.encode()
    s.setsockopt(zmq.SNDHWM, 0)  # every subscription goes out
    s.setsockopt(zmq.LINGER, 0)
    s.connect(endpoint)
    socks.append(s)
for k in range(subscriptions):  # ~115 bytes each, short of the longest topic name: only their number bounds them
    socks[k % connections].setsockopt(zmq.SUBSCRIBE, f"foreign/{k:06d}/".encode() + b"z" * 100)
print("sent", flush=True)
sys.stdin.read()  # held until the test has measured
"""


def rss_bytes(pid: int) -> int:
    with open(f"/proc/{pid}/statm") as fh:
        return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


@contextlib.contextmanager
def flooding(endpoint: str, connections: int, subscriptions: int, server_key: str = ""):
    """Another process floods ``endpoint`` with foreign subscriptions (not this one: it reads the node's status,
    and the node cuts the flooding process) and holds its sockets open until the block ends; with ``server_key``
    (a CURVE publisher's public key) as CURVE clients of keys of their own."""
    flood = subprocess.Popen([sys.executable, "-c", FLOOD, endpoint, str(connections), str(subscriptions), server_key],
                             stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert flood.stdout.readline() == "sent\n"
        yield flood
    finally:
        flood.kill()
        flood.wait()



RELAY = """
[[external]]
topic = "joint_state"
type = "JointState"
endpoint = "tcp://127.0.0.1:{port}"

[[node]]
name = "relay"
module = "relay"
params = {{ keep_all = true }}

[[node]]
name = "tap"
module = "tap"
"""


@pytest.mark.process
def test_a_node_survives_a_13_MB_message_and_a_subscription_flood(tmp_path):
    ctx = zmq.Context.instance()
    ext = ctx.socket(zmq.XPUB)
    port = ext.bind_to_random_port("tcp://127.0.0.1")
    launch = write(str(tmp_path / "relay.toml"), RELAY.format(port=port))
    run_dir = str(tmp_path / "run")
    try:
        with Graph(launch, run_dir) as g:
            manifest = g.wait_running()
            assert ext.poll(20000), "relay never subscribed"
            ext.recv()
            relay = next(n for n in manifest["nodes"] if n["name"] == "relay")
            n = 400_000  # a JointState of 400,000 joints: 14 MB, valid by its schema
            huge = dict(JointState.make(q_rad=[0.1] * n, qdot_rad_s=[0.0] * n, tau_h_N_m=[0.0] * n, valid=[True] * n),
                        **HEADER)
            mon = ext.get_monitor_socket(zmq.EVENT_DISCONNECTED)
            ext.send_multipart([b"joint_state\0", msgpack.packb(huge)])
            assert mon.poll(30000), "the relay never dropped the publisher of the 14 MB message"
            ext.disable_monitor()
            mon.close()
            st = node_status(relay["endpoint"], "relay", timeout=30)  # alive, and it never read the message
            assert st["state"] == "running" and st["counters"]["received"] == 0
            assert st["counters"]["decode_errors"] == 0 and st["counters"]["handler_errors"] == 0

            # 3,000 subscriptions to topics that are no topic of the relay, from another process: counted, not
            # kept; beyond FOREIGN_PER_PEER its connection is cut (this process reads the status)
            with flooding(relay["endpoint"], 1, 3000):
                node_status(relay["endpoint"], "relay", timeout=60, predicate=lambda s: (
                    s["counters"].get("foreign_subscriptions", 0) > FOREIGN_PER_PEER and s["counters"].get("peers_cut")))
            code, _, err = g.interrupt()
            assert code == 0, err
    finally:
        ext.close(linger=0)


def test_a_subscription_to_the_longest_topic_name_is_honoured():
    ctx = zmq.Context.instance()
    longest = "t" * NAME_MAX_BYTES
    pub = Publisher(ctx, "tcp://127.0.0.1:*")
    pub.honour_only([longest, "node_status"])
    sub = Subscriber(ctx)
    try:
        sub.connect(pub.endpoint)
        sub.subscribe("other")  # foreign: counted, not kept
        sub.subscribe(longest)
        sub.subscribe_prefix("")  # a tool's prefix subscription matches our topics: kept, not counted

        def subscribed():
            pub.sock.poll(50)
            pub.drain_subscriptions()
            return pub.subscriptions.get(longest)

        wait_for(subscribed, 20, what="the subscription to the longest topic")
        assert pub.foreign_subscriptions == 1 and set(pub.subscriptions) == {longest}
        msg = JointState.make(q_rad=[0.0], qdot_rad_s=[0.0], tau_h_N_m=[0.0], valid=[True])

        def received():
            pub.publish(longest, JointState, dict(msg))
            return sub.sock.poll(50) and sub.recv_pending()

        assert wait_for(received, 20, what="a message on the longest topic")[0][0] == topic_frame(longest)
    finally:
        sub.close()
        pub.close()


class _Listener(Node):
    subscribes = {"joint_state": Sub(JointState)}


def test_a_publisher_cut_off_by_an_oversized_message_is_counted_in_node_status(tmp_path):
    ctx = zmq.Context.instance()
    pub = ctx.socket(zmq.XPUB)
    port = pub.bind_to_random_port("tcp://127.0.0.1")
    node = _Listener(NodeConfig(name="l", module="x", run_dir=str(tmp_path), pub_endpoint=ipc_endpoint(str(tmp_path), "l"),
                                connect={"joint_state": [f"tcp://127.0.0.1:{port}"]}), ctx=ctx)
    try:
        assert pub.poll(20000) and pub.recv() == b"\x01joint_state\0"
        pub.send_multipart([topic_frame("joint_state"), b"\x00" * 13_000_000])
        [(mon, subscribing)] = [m for m in node.socket_watch.monitors if m[1]]
        end = time.monotonic() + 20  # bounded: the drop comes at once
        while not node.socket_watch.counts["publisher_disconnects"] and time.monotonic() < end:
            if mon.poll(100):
                node.socket_watch.read(mon, subscribing)  # what the node's loop does when its monitor is readable
        node.publish_status()
        assert node.counters["publisher_disconnects"] == 1 and node.counters["received"] == 0
    finally:
        node.close()
        pub.close(linger=0)


class _ConnectedBeforeWatched(_Listener):
    """A node whose constructor goes on only once its first port's publisher has its subscription (the handshake
    done): as a loaded machine may, before the node's socket monitors exist."""
    subscribes = {"joint_state": Sub(JointState), "later": Sub(JointState)}
    publisher_sock = None

    def wakes(self, port, decl):
        if port == "later":
            assert self.publisher_sock.poll(20000) and self.publisher_sock.recv() == b"\x01joint_state\0"
        return super().wakes(port, decl)


def test_a_publisher_connected_before_the_node_watched_it_is_revived_after_an_oversized_message(tmp_path):
    """The handshake is done before the node's constructor reaches its monitors: its connection, cut by a 13 MB
    message, is connected again and the next valid message arrives (the relay was once never heard again)."""
    ctx = zmq.Context.instance()
    pub = ctx.socket(zmq.XPUB)
    port = pub.bind_to_random_port("tcp://127.0.0.1")
    _ConnectedBeforeWatched.publisher_sock = pub
    node = _ConnectedBeforeWatched(NodeConfig(name="l", module="x", run_dir=str(tmp_path),
                                              pub_endpoint=ipc_endpoint(str(tmp_path), "l"),
                                              connect={"joint_state": [f"tcp://127.0.0.1:{port}"]}), ctx=ctx)
    try:
        pub.send_multipart([topic_frame("joint_state"), b"\x00" * 13_000_000])
        [(mon, subscribing)] = [m for m in node.socket_watch.monitors if m[1]]

        def revived():  # what the node's loop does: its monitor when readable, revive on its status timer
            if mon.poll(50):
                node.socket_watch.read(mon, subscribing)
            node.socket_watch.revive()
            return node.socket_watch.counts["publisher_reconnects"]

        wait_for(revived, 20, interval=0, what="the publisher connected again")
        valid = encode(dict(JointState.make(q_rad=[0.1], qdot_rad_s=[0.0], tau_h_N_m=[0.0], valid=[True]),
                            seq=0, stamp_ns=1, source_stamp_ns=1))

        def heard():  # a fresh connection may lose its first messages: publish until one comes (bounded)
            while pub.poll(0):
                pub.recv()  # the subscription again
            pub.send_multipart([topic_frame("joint_state"), valid])
            return node.subscriber.sock.poll(50) and node.subscriber.recv_pending()

        assert wait_for(heard, 20, interval=0, what="a valid message after the 13 MB one")[0][1] == valid
        assert node.socket_watch.counts["publisher_disconnects"] == 1
    finally:
        node.close()
        pub.close(linger=0)


@pytest.mark.process
def test_an_external_publisher_cut_off_by_a_13_MB_message_is_heard_again(tmp_path):
    """ZeroMQ ends a connection on a message part beyond MAXMSGSIZE as on a protocol error, and does not retry
    it: the node connects again (SocketWatch.revive, within a status period), and the peer's next valid
    messages arrive."""
    ctx = zmq.Context.instance()
    ext = ctx.socket(zmq.XPUB)
    port = ext.bind_to_random_port("tcp://127.0.0.1")
    launch = write(str(tmp_path / "relay.toml"), RELAY.format(port=port))
    status = Subscriber(ctx)
    try:
        with Graph(launch, str(tmp_path / "run")) as g:
            manifest = g.wait_running()
            assert ext.poll(20000), "relay never subscribed"
            ext.recv()
            relay = next(n for n in manifest["nodes"] if n["name"] == "relay")
            ext.send_multipart([b"joint_state\0", b"\x00" * 13_000_000])
            status.connect(relay["endpoint"])
            status.subscribe("node_status")
            valid = JointState.make(q_rad=[0.1], qdot_rad_s=[0.0], tau_h_N_m=[0.0], valid=[True])
            seq, heard, end = 0, None, time.monotonic() + 60  # generous: the machine may be loaded
            while heard is None and time.monotonic() < end:
                while ext.poll(0):
                    ext.recv()  # the relay's subscription again, after the reconnection
                ext.send_multipart([b"joint_state\0", encode(dict(valid, seq=seq, stamp_ns=time.monotonic_ns(),
                                                                   source_stamp_ns=time.monotonic_ns()))])
                seq += 1
                if status.sock.poll(20):
                    for _, payload in status.recv_pending():
                        st = decode(payload, REGISTRY["NodeStatus"])
                        if st["node"] == "relay" and st["counters"].get("received", 0) > 0:
                            heard = st
            assert heard is not None, "the relay never heard the publisher again after the 13 MB message"
            c = heard["counters"]
            assert c["publisher_disconnects"] >= 1 and c["publisher_reconnects"] >= 1 and c["decode_errors"] == 0
            code, _, err = g.interrupt()
            assert code == 0, err
    finally:
        status.close()
        ext.close(linger=0)



@pytest.mark.process
def test_a_flood_of_short_foreign_subscriptions_is_cut_and_bounds_memory(tmp_path):
    """50,000 foreign subscriptions of ~115 bytes over 900 connections of one process (issue: +266 MB): the
    process is cut off once it holds FOREIGN_PER_PEER of them, its connections beyond CONNECTIONS_PER_PEER and
    its reconnections as they come, so ZeroMQ frees what it kept; the node's memory grows by well under the
    unbounded +266 MB (+2.3 to +2.6 MB in 4 runs at load 6-8; 900 idle connections alone cost ZeroMQ 21 MB) and
    the node goes on. The bound holds for a node that runs when the flood arrives, as a SCHED_FIFO control node
    does: on the normal scheduler of a loaded machine the same relay grew 25-157 MB in 3 runs (CI once: 212 MB), ZeroMQ having
    moved every queued notice into its table before the node could read one (docs/safety.md)."""
    ext = zmq.Context.instance().socket(zmq.XPUB)
    port = ext.bind_to_random_port("tcp://127.0.0.1")
    # the relay on SCHED_FIFO, as the shipped graphs' control nodes are (root: as in CI; else the normal scheduler)
    relay_fifo = RELAY.replace('module = "relay"', 'module = "relay"\nrealtime_priority = 50')
    launch = write(str(tmp_path / "relay.toml"), relay_fifo.format(port=port))
    try:
        with Graph(launch, str(tmp_path / "run")) as g:
            manifest = g.wait_running()
            relay = next(n for n in manifest["nodes"] if n["name"] == "relay")
            assert relay["endpoint"].startswith("ipc://")  # the default transport: a notice names its process
            before = rss_bytes(relay["pid"])
            with flooding(relay["endpoint"], 900, 50000):
                st = node_status(relay["endpoint"], "relay", timeout=120, predicate=lambda s: (
                    s["counters"].get("peers_cut", 0) >= 900
                    and s["counters"].get("foreign_subscriptions", 0) > FOREIGN_PER_PEER))
                # the flood's process is cut whenever it connects again: what is left of it is bounded
                st = node_status(relay["endpoint"], "relay", timeout=30,
                                 predicate=lambda s: s["counters"]["peers_cut"] > st["counters"]["peers_cut"])
                growth = rss_bytes(relay["pid"]) - before
            if os.geteuid() == 0:  # SCHED_FIFO needs root (CI's case); else the relay ran on the normal scheduler
                assert growth < 150 * 2**20, f"relay RSS grew {growth / 2**20:.0f} MB"  # unbounded: +266 MB
            assert st["state"] == "running" and st["counters"]["handler_errors"] == 0
            code, _, err = g.interrupt()
            assert code == 0, err
    finally:
        ext.close(linger=0)


CURVE_SOURCE = """
[launch]
name = "flood_curve"
curve_key = "keys/g.key_secret"

[[node]]
name = "source"
module = "signal_source"
params = { rate_hz = 200.0, joints = 2 }
"""


@pytest.mark.process
def test_on_curve_a_flood_of_plain_and_wrong_key_peers_reads_no_subscription(tmp_path):
    """On tcp the notices name only the host, so the per-process bound of ipc cannot apply; a graph on tcp off
    loopback is CURVE, where a peer without an admitted key completes no handshake: none of its subscriptions is
    ever read into ZeroMQ's table, each refusal is counted (bench_flood.py --transport curve: 900 connections of
    50,000 subscriptions)."""
    from graphutil import curve_node_status
    from passive_haptics.graph.auth import create_keypair

    create_keypair(str(tmp_path / "keys"), "g")
    launch = write(str(tmp_path / "flood_curve.toml"), CURVE_SOURCE)
    with Graph(launch, str(tmp_path / "run"), transport="tcp") as g:
        manifest = g.wait_running()
        source = next(n for n in manifest["nodes"] if n["name"] == "source")
        assert manifest["curve"]["on"] and source["endpoint"].startswith("tcp://")
        refused = 0
        for server_key in ("", manifest["curve"]["public_key"]):  # plain peers, then CURVE peers of their own keys
            with flooding(source["endpoint"], 60, 6000, server_key):
                st = curve_node_status(manifest, "source", timeout=60,
                                       predicate=lambda s, before=refused: s["counters"].get("refused_peers", 0) >= before + 60)
            refused = st["counters"]["refused_peers"]
            assert st["counters"].get("foreign_subscriptions", 0) == 0, st["counters"]
            assert st["state"] == "running" and st["counters"]["handler_errors"] == 0
        code, _, err = g.interrupt()
        assert code == 0, err
