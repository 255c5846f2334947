"""phd topic pub and phd topic info against a running graph: a topic declared [[external]] fed from the CLI."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from graphutil import REPO, Graph, phd, phd_here, wait_for, write
from test_graph_process import free_port, read_tap

pytestmark = pytest.mark.process

STATE = "{q_rad: [0.5, 0.6], qdot_rad_s: [0, 0], tau_h_N_m: [0.0, 0.0], valid: [true, true]}"


@pytest.fixture
def external_graph(tmp_path):
    launch = write(str(tmp_path / "ext.toml"), f"""
        [[external]]
        topic = "joint_state"
        type = "JointState"
        endpoint = "tcp://127.0.0.1:{free_port()}"

        [[node]]
        name = "relay"
        module = "relay"
        params = {{ keep_all = true }}

        [[node]]
        name = "tap"
        module = "tap"
    """)
    run_dir = str(tmp_path / "run")
    with Graph(launch, run_dir) as g:
        g.wait_running()
        yield run_dir
        g.interrupt()


def test_pub_feeds_an_external_topic_and_info_describes_it(external_graph):
    run_dir = external_graph
    r = phd("topic", "info", "joint_state", "--run-dir", run_dir, "--duration", "0", "--json")
    assert r.returncode == 0, r.stderr
    info = json.loads(r.stdout)
    assert info["type"] == "JointState" and info["publisher"] is None and info["external"]
    assert info["subscribers"] == ["relay", "tap"]  # the tap records every topic

    r = phd("topic", "pub", "joint_state", "JointState", STATE, "-n", "3", "--rate", "20", "--run-dir", run_dir)
    assert r.returncode == 0, r.stderr
    assert r.stdout.count("publishing #") == 1 and "published 3 messages on 'joint_state'" in r.stdout  # not 3 JSON lines
    assert "subscribers connected" not in r.stderr
    wait_for(lambda: len([m for m in read_tap(run_dir) if m["topic"] == "output"]) >= 3, 20, what="3 relayed states")
    relayed = [m["msg"] for m in read_tap(run_dir) if m["topic"] == "output"]
    assert all(m["q_rad"] == [0.5, 0.6] for m in relayed) and [m["seq"] for m in relayed][:3] == [0, 1, 2]

    # the relay's own output, measured while pub runs at 50 Hz
    pub = subprocess.Popen([sys.executable, "-m", "passive_haptics.cli", "topic", "pub", "joint_state", "JointState",
                            json.dumps({"q_rad": [0.1, 0.2], "qdot_rad_s": [0, 0], "tau_h_N_m": [0, 0],
                                        "valid": [True, True]}),
                            "--rate", "50", "-n", "3000", "--quiet", "--run-dir", run_dir], cwd=REPO,
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        wait_for(lambda: any(m["topic"] == "output" and m["msg"]["q_rad"] == [0.1, 0.2] for m in read_tap(run_dir)), 30,
                 what="the second publisher's states relayed")
        r = phd("topic", "info", "output", "--run-dir", run_dir, "--duration", "1", "--json")
        assert r.returncode == 0, r.stderr
        info = json.loads(r.stdout)
        assert info["publisher"] == "relay" and info["subscribers"] == ["tap"] and not info["external"]
        assert info["messages"] >= 2 and info["rate_hz"] > 0
        r = phd("topic", "info", "output", "--run-dir", run_dir, "--duration", "0")
        assert "Publisher: relay" in r.stdout and "Subscription count: 1" in r.stdout
    finally:
        pub.kill()
        pub.communicate(timeout=10)


def test_pub_refuses_what_it_cannot_publish(external_graph):
    run_dir = external_graph
    cases = [
        (("output", "JointState", STATE), "published by node relay"),
        (("joint_state", "WallContact", "{}"), "carries JointState"),
        (("joint_state", "NoSuchType", "{}"), "TYPE"),
        (("nosuch", "JointState", STATE), "no such topic"),
        (("joint_state", "JointState", "{q_rad: [0.5], qdot_rad_s: [0], tau_h_N_m: [0], valid: [true, true]}"), "valid"),
        (("joint_state", "JointState", "{q_rad: [0.1, 0.2], nosuch: 1}"), "nosuch"),
        (("joint_state", "JointState", "[1, 2]"), "expected a map"),
        (("joint_state", "JointState", "{q_rad: [0.5, 0.6"), "not YAML or JSON"),
        (("joint_state", "JointState", STATE, "--key", "lab.key_secret"), "--key lab.key_secret: this graph runs without CURVE"),
    ]
    for argv, expected in cases:  # by phd's main() in this process: each is refused before anything is sent
        r = phd_here("topic", "pub", *argv, "--run-dir", run_dir)
        assert r.returncode == 2 and expected in r.stderr, (argv, r.stderr)
        assert "publishing" not in r.stdout
    assert not read_tap(run_dir)
