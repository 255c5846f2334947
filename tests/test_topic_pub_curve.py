"""phd topic pub, echo and hz on a running graph that uses CURVE: pub's endpoint is a CURVE server with the run's
key pair (or --key), which the graph's subscribers accept; echo and hz connect with the run's pair or a --key the
graph admits (allowed_keys). A key the graph refuses is an error naming the key, and the refusals are counted by
the graph (refused_peers). Bounded waits, processes killed by pid."""

import pytest

from graphutil import Graph, phd, phd_together, wait_for, write
from test_graph_process import free_port, read_tap
from passive_haptics.graph.auth import create_keypair

pytestmark = pytest.mark.process

STATE = "{q_rad: [0.5, 0.6], qdot_rad_s: [0, 0], tau_h_N_m: [0.0, 0.0], valid: [true, true]}"


def test_pub_echo_and_hz_on_a_curve_graph_with_its_key_pair_or_a_key_and_a_refused_key_named(tmp_path):
    keys = str(tmp_path / "keys")
    create_keypair(keys, "lab")
    stranger, peer = create_keypair(keys, "stranger"), create_keypair(keys, "peer")
    launch = write(str(tmp_path / "curve.toml"), f"""
        [launch]
        name = "curve_pub"
        curve_key = "keys/lab.key_secret"
        allowed_keys = ["keys/peer.key"]   # the peer may read this graph (phd topic echo --key)

        [[external]]
        topic = "joint_state"
        type = "JointState"
        endpoint = "tcp://127.0.0.1:{free_port()}"
        server_key = "keys/lab.key"    # fed by the lab's own tools: phd topic pub with the graph's key pair

        [[external]]
        topic = "peer_state"
        type = "JointState"
        endpoint = "tcp://127.0.0.1:{free_port()}"
        server_key = "keys/peer.key"   # fed by a peer with a key pair of its own: phd topic pub --key

        [[node]]
        name = "tap"
        module = "tap"
    """)
    run_dir = str(tmp_path / "run")
    with Graph(launch, run_dir, transport="tcp") as g:
        assert g.wait_running()["curve"]["on"]
        r = phd("topic", "pub", "joint_state", "JointState", STATE, "-n", "3", "--rate", "20", "-p", "1", "--run-dir", run_dir)
        assert r.returncode == 0, r.stderr
        assert r.stdout.count("publishing #") == 3 and "subscribers connected" not in r.stderr  # -p 1: each
        wait_for(lambda: len([m for m in read_tap(run_dir) if m["topic"] == "joint_state"]) >= 3, 20,
                 what="3 states through CURVE")

        # the refusals, each waiting its fixed time for a handshake that never succeeds: side by side
        stranger_pub, own_pair_pub, stranger_echo, stranger_hz, public_only_pub = phd_together([
            ["topic", "pub", "joint_state", "JointState", STATE, "--wait", "2", "--key", stranger.secret_file,
             "--run-dir", run_dir],
            ["topic", "pub", "peer_state", "JointState", STATE, "--wait", "2", "--run-dir", run_dir],
            ["topic", "echo", "node_status", "-n", "1", "--timeout", "2", "--key", stranger.secret_file,
             "--run-dir", run_dir],
            ["topic", "hz", "node_status", "--duration", "2", "--key", stranger.secret_file, "--run-dir", run_dir],
            ["topic", "pub", "joint_state", "JointState", STATE, "--key", str(tmp_path / "keys" / "lab.key"),
             "--run-dir", run_dir],  # a public key only: nothing to serve with
        ])
        r = stranger_pub
        assert r.returncode == 2 and "publishing" not in r.stdout, r.stdout + r.stderr
        assert f"--key {stranger.secret_file}: the graph refused this key" in r.stderr, r.stderr
        assert "refused_peers" in r.stderr and stranger.public_key.decode() in r.stderr

        r = own_pair_pub
        assert r.returncode == 2 and "the run's key pair" in r.stderr and "the graph refused this key" in r.stderr
        assert f"expects the server key {peer.public_key.decode()}" in r.stderr and "--key" in r.stderr, r.stderr
        r = phd("topic", "pub", "peer_state", "JointState", STATE, "--key", peer.secret_file, "--run-dir", run_dir)
        assert r.returncode == 0 and "subscribers connected" not in r.stderr, r.stderr
        wait_for(lambda: [m for m in read_tap(run_dir) if m["topic"] == "peer_state"], 20, what="the peer's state")

        r = phd("topic", "echo", "node_status", "-n", "1", "--key", peer.secret_file, "--run-dir", run_dir)
        assert r.returncode == 0 and "node: tap" in r.stdout, r.stdout + r.stderr  # an allowed key reads
        r = stranger_echo
        assert r.returncode == 2 and not r.stdout, r.stdout
        assert f"--key {stranger.secret_file}: the graph refused this key" in r.stderr, r.stderr
        r = stranger_hz
        assert r.returncode == 2 and "the graph refused this key" in r.stderr, r.stderr

        r = public_only_pub
        assert r.returncode == 2 and "not a CURVE key pair with its secret" in r.stderr, r.stderr
        code, out, err = g.interrupt()
    assert code == 0, out + err
    assert "tap refused" in out, out  # the stranger's handshakes, counted by the graph
    assert len([m for m in read_tap(run_dir) if m["topic"] == "joint_state"]) == 3  # the stranger injected nothing
    assert len([m for m in read_tap(run_dir) if m["topic"] == "peer_state"]) == 1  # nor did the refused pair
