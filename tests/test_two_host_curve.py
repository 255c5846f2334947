"""Two graphs over tcp with CURVE on 127.0.0.1 (two launch files, two key pairs), as two hosts would run:
graph A publishes joint_state, graph B records it through [[external]]. A peer with an unknown key and a
plain-tcp peer receive nothing from A and inject nothing into B (impostors bound where B expects its
peers); the refusals are counted. Bounded waits, processes killed by pid."""

import os
import socket
import time

import pytest
import zmq

from graphutil import Graph, phd, write
from passive_haptics.graph.auth import create_keypair, curve_client, curve_server, load_secret
from passive_haptics.graph.bus import Publisher
from passive_haptics.messages import JointState
from passive_haptics.records.mcaplog import read_log

pytestmark = pytest.mark.process

HOST_A = """
[launch]
name = "host_a"
curve_key = "keys/a.key_secret"
allowed_keys = ["keys/b.key"]

[args.port]
default = 0

[[node]]
name = "source"
module = "signal_source"
port = "${port}"
params = { rate_hz = 100.0, joints = 2 }
"""

HOST_B = """
[launch]
name = "host_b"
curve_key = "keys/b.key_secret"
duration_s = 4.0

[args.port]
default = 0
[args.impostor_curve]
default = 0
[args.impostor_plain]
default = 0

[[external]]
topic = "joint_state"
type = "JointState"
endpoint = "tcp://127.0.0.1:${port}"
server_key = "keys/a.key"
clock = "offset"   # another host's stamps: judged against the estimated offset of its clock

[[external]]   # an impostor with another key where B expects graph A
topic = "forged_curve"
type = "JointState"
endpoint = "tcp://127.0.0.1:${impostor_curve}"
server_key = "keys/a.key"

[[external]]   # a plain-tcp impostor
topic = "forged_plain"
type = "JointState"
endpoint = "tcp://127.0.0.1:${impostor_plain}"
server_key = "keys/a.key"

[[node]]
name = "logger"
module = "logger"
"""


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class _Server:
    """A CURVE server role with a key pair of its own (an impostor's)."""

    def __init__(self, pair):
        self.pair = pair

    def server(self, sock):
        curve_server(sock, *self.pair)


def test_two_curve_graphs_talk_and_strangers_get_nothing_in_or_out(tmp_path):
    keys = str(tmp_path / "keys")
    pairs = {n: create_keypair(keys, n) for n in ("a", "b", "stranger")}
    a_file, b_file = write(str(tmp_path / "a.toml"), HOST_A), write(str(tmp_path / "b.toml"), HOST_B)
    port, p_curve, p_plain = free_port(), free_port(), free_port()
    a_public = load_secret(pairs["a"].secret_file)[0]
    stranger = load_secret(pairs["stranger"].secret_file)
    ctx = zmq.Context()
    socks, pubs = [], []
    try:
        with Graph(a_file, str(tmp_path / "run_a"), f"port={port}", transport="tcp") as ga:
            manifest = ga.wait_running()
            assert manifest["curve"]["on"] and manifest["nodes"][0]["endpoint"] == f"tcp://127.0.0.1:{port}"
            r = phd("topic", "echo", "joint_state", "-n", "2", "--run-dir", str(tmp_path / "run_a"), timeout=60)
            assert r.returncode == 0 and r.stdout.count("q_rad") == 2, r.stdout + r.stderr  # the run's own tools
            readers = {}
            for name in ("stranger", "plain"):  # would-be readers of graph A
                s = ctx.socket(zmq.SUB)
                if name == "stranger":
                    curve_client(s, *stranger, a_public)
                s.subscribe(b"")
                s.connect(f"tcp://127.0.0.1:{port}")
                readers[name] = s
                socks.append(s)
            # impostors where graph B expects its peer: one with another key, one on plain tcp
            pubs.append(Publisher(ctx, f"tcp://127.0.0.1:{p_curve}", curve=_Server(stranger)))
            pubs.append(Publisher(ctx, f"tcp://127.0.0.1:{p_plain}"))
            got = {n: 0 for n in readers}
            with Graph(b_file, str(tmp_path / "run_b"), f"port={port}", f"impostor_curve={p_curve}",
                       f"impostor_plain={p_plain}", transport="tcp") as gb:
                end = time.monotonic() + 90  # bound; B stops by itself after 4 s of running
                while gb.proc.poll() is None and time.monotonic() < end:
                    for topic, pub in zip(("forged_curve", "forged_plain"), pubs):
                        pub.drain_subscriptions()
                        pub.publish(topic, JointState, JointState.make(q_rad=[9.0, 9.0], qdot_rad_s=[0.0, 0.0],
                                                                       tau_h_N_m=[0.0, 0.0], valid=[True, True]))
                    for name, s in readers.items():
                        while s.poll(0):
                            s.recv_multipart()
                            got[name] += 1
                    time.sleep(0.01)
                code, out_b, err_b = gb.wait(timeout=60)
            assert code == 0, out_b + err_b
            config = os.path.join(str(tmp_path / "run_b"), "config", "logger.json")
            assert '"clock": "offset"' in open(config).read()  # the peer's clock reaches its subscriber
            code, out_a, err_a = ga.interrupt()
        assert code == 0, out_a + err_a
    finally:
        for s in socks:
            s.close(linger=0)
        for p in pubs:
            p.close()
        ctx.term()
    log = read_log(str(tmp_path / "run_b" / "log.mcap"))
    assert len(log.get("joint_state", [])) >= 50  # graph A's messages reached graph B
    assert not log.get("forged_curve") and not log.get("forged_plain")  # nothing injected
    assert got == {"stranger": 0, "plain": 0}  # nothing received
    assert "source refused" in out_a, out_a  # the stranger and the plain peer, counted in A's node_status
    assert "logger refused" in out_b, out_b  # the impostors, counted in B's
