"""graph/client.py: a tool attached to a running graph; and phd record, which uses it, on a real graph."""

import json
import os
import time

import numpy as np
import pytest
import zmq

from graphutil import Graph, phd, write
from passive_haptics.graph.bus import Publisher
from passive_haptics.graph.client import GraphClient, GraphNotFound, UnknownTopic, load_manifest
from passive_haptics.messages import JointState, MessageError
from passive_haptics.records.mcaplog import LogReader


def joint_state(q):
    return JointState.make(q_rad=[q, 0.0], qdot_rad_s=[0.0, 0.0], tau_h_N_m=[0.0, 0.0], valid=[True, True])


@pytest.fixture
def graph(tmp_path):
    """A publisher on 127.0.0.1 and a graph.json naming it, as a launcher writes one (this process as launcher)."""
    pub = Publisher(zmq.Context.instance(), "tcp://127.0.0.1:*")
    run_dir = tmp_path / "runs" / "fake"
    run_dir.mkdir(parents=True)
    manifest = {"name": "fake", "run_dir": str(run_dir), "launcher_pid": os.getpid(), "state": "running",
                "topics": {"joint_state": {"type": "JointState", "endpoint": pub.endpoint, "publisher": "p",
                                           "subscribers": []}},
                "nodes": [{"name": "p", "endpoint": pub.endpoint}]}
    (run_dir / "graph.json").write_text(json.dumps(manifest))
    yield pub, str(run_dir)
    pub.close()


def wait_subscribed(pub, topic, timeout_s=20.0):
    end = time.monotonic() + timeout_s
    while not pub.subscriptions.get(topic):
        assert time.monotonic() < end, "the subscription never arrived"
        pub.sock.poll(100)
        pub.drain_subscriptions()


def test_manifest_lookup(graph, tmp_path):
    _, run_dir = graph
    assert load_manifest(run_dir)["name"] == "fake"
    assert load_manifest(None, str(tmp_path / "runs"))["run_dir"] == run_dir  # the newest running one
    with pytest.raises(GraphNotFound) as e:
        load_manifest(str(tmp_path))
    assert (e.value.reason, e.value.run_dir) == ("no_manifest", str(tmp_path))
    with pytest.raises(GraphNotFound) as e:
        load_manifest(None, str(tmp_path / "elsewhere"))
    assert (e.value.reason, e.value.runs_root) == ("none_running", str(tmp_path / "elsewhere"))
    done = tmp_path / "done"
    done.mkdir()
    (done / "graph.json").write_text(json.dumps({"state": "stopped", "launcher_pid": 0}))
    with pytest.raises(GraphNotFound) as e:
        load_manifest(str(done))
    assert (e.value.reason, e.value.state) == ("not_running", "stopped")
    assert load_manifest(str(done), need_running=False)["state"] == "stopped"
    (done / "graph.json").write_text(json.dumps({"state": "stopped", "launcher_pid": os.getpid()}))
    with pytest.raises(GraphNotFound) as e:  # a launcher that lived on after its graph (api.start)
        load_manifest(str(done))
    assert (e.value.reason, e.value.state) == ("not_running", "stopped")


def test_subscription_yields_checked_messages_and_counts_bad_frames(graph):
    pub, run_dir = graph
    client = GraphClient.attach(run_dir)
    assert client.topics == ["joint_state"] and client.name == "fake"
    with pytest.raises(UnknownTopic) as e:
        client.subscribe(["nope"])
    assert (e.value.topic, e.value.topics) == ("nope", ["joint_state"])
    rejected = []
    with client.subscribe(["joint_state"], duration_s=60, on_rejected=lambda t, exc: rejected.append((t, exc))) as sub:
        wait_subscribed(pub, "joint_state")
        pub.publish("joint_state", JointState, joint_state(0.1))
        pub.sock.send_multipart([b"joint_state\0", b"\xc1 not msgpack"])
        pub.sock.send_multipart([b"joint_state\0"])  # one frame only
        pub.publish("joint_state", JointState, joint_state(0.2))
        got = []
        for topic, msg in sub:
            got.append((topic, msg["q_rad"][0], msg["seq"]))
            if len(got) == 2:
                break
    assert got == [("joint_state", 0.1, 0), ("joint_state", 0.2, 1)]
    assert sub.rejected == 2
    assert isinstance(rejected[0][1], MessageError) and rejected[1] == ("joint_state", None)


def test_subscription_ticks_stops_and_ends(graph):
    pub, run_dir = graph
    client = GraphClient.attach(run_dir)
    with client.subscribe(["joint_state"], tick_s=0.01) as sub:
        items = []
        for item in sub:
            items.append(item)
            if len(items) == 2:
                break
    assert items == [None, None]  # ticks while nothing comes
    with client.subscribe(["joint_state"]) as sub:
        sub.stop()
        assert list(sub) == []
    with client.subscribe(["joint_state"], duration_s=0.05) as sub:
        assert list(sub) == []  # the duration ends it


SOURCE = """
[launch]
name = "source"

[[node]]
name = "source"
module = "signal_source"
params = { rate_hz = 200.0, joints = 2 }
"""


def test_record_from_outside_a_running_graph(tmp_path):
    launch = write(str(tmp_path / "source.toml"), SOURCE)
    run_dir, out = str(tmp_path / "run"), str(tmp_path / "js.mcap")
    with Graph(launch, run_dir, transport="tcp") as g:
        g.wait_running()
        r = phd("record", "--run-dir", run_dir, "--topics", "joint_state", "--duration", "1.5", "-o", out, "--json",
                timeout=60)
        assert r.returncode == 0, r.stderr
        r2 = phd("record", "--run-dir", run_dir, "--topics", "nope", "-o", str(tmp_path / "x.mcap"))
        assert r2.returncode == 2 and "TOPIC 'nope': no such topic (topics: joint_state, node_status)" in r2.stderr
        g.interrupt()
    summary = json.loads(r.stdout)
    assert summary["file"] == out and summary["rejected"] == 0 and summary["messages"]["joint_state"] > 0
    reader = LogReader(out)
    seq = reader.arrays("joint_state")["seq"]
    assert len(seq) == summary["messages"]["joint_state"]
    assert np.all(np.diff(seq) == 1)  # nothing lost between the graph and the file
    assert "graph.json" in [a.name for a in reader.attachments] and reader.metadata["record"]["graph"] == "source"
    # log times on the epoch clock, as the logger's; the clock metadata maps them back onto the stamps
    offset = reader.epoch_offset_ns()
    assert reader.metadata["clock"]["log_time_clock"] == "epoch" and offset > 0
    rows = [(log_ns, pub_ns) for log_ns, _, _, pub_ns, _ in reader.raw_messages()]
    assert all(abs(log_ns - time.time_ns()) < 3600e9 for log_ns, _ in rows)
    assert all(0 <= log_ns - pub_ns < 5e9 for log_ns, pub_ns in rows)  # received after it was published (one clock)


def test_subscription_ends_when_its_graphs_launcher_has_ended(graph):
    """phd topic echo/hz must not wait forever on a stopped graph: the iteration ends, graph_stopped set."""
    import subprocess
    import sys

    pub, run_dir = graph
    launcher = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(600)"])
    try:
        manifest = json.loads(open(os.path.join(run_dir, "graph.json")).read())
        manifest["launcher_pid"] = launcher.pid
        with GraphClient(manifest).subscribe(["joint_state"], poll_ms=20) as sub:
            wait_subscribed(pub, "joint_state")
            pub.publish("joint_state", JointState, joint_state(0.1))
            got = []
            for item in sub:
                got.append(item)
                if launcher.poll() is None:
                    launcher.kill()  # the graph stops after its first message
                    launcher.wait()
            assert sub.graph_stopped and [m["q_rad"][0] for _, m in got] == [0.1]
    finally:
        launcher.kill()
        launcher.wait()


def test_subscription_ends_when_graph_json_says_stopped_though_its_launcher_lives_on(graph):
    """A launcher that outlives its graph (api.start in a Python session: this process here) writes
    "stopped" into graph.json at the end: echo/hz end on that too."""
    pub, run_dir = graph
    path = os.path.join(run_dir, "graph.json")
    manifest = json.loads(open(path).read())
    with GraphClient(manifest).subscribe(["joint_state"], poll_ms=20) as sub:
        wait_subscribed(pub, "joint_state")
        pub.publish("joint_state", JointState, joint_state(0.2))
        got = []
        for item in sub:
            got.append(item)
            with open(path, "w") as fh:
                json.dump(manifest | {"state": "stopped"}, fh)
        assert sub.graph_stopped and [m["q_rad"][0] for _, m in got] == [0.2]


def test_topic_echo_says_its_graph_stopped_and_ends(graph, capsys, monkeypatch):
    """`phd topic echo` on a graph whose launcher ends while it listens: the message it got, then a line saying
    the graph stopped, and it returns (it waited forever before)."""
    import io
    import subprocess
    import sys
    import threading

    class Printed(io.StringIO):  # echo's stdout: the launcher ends once the message is printed
        def __init__(self):
            super().__init__()
            self.event = threading.Event()

        def write(self, text):
            self.event.set()
            return super().write(text)

    printed = Printed()
    monkeypatch.setattr(sys, "stdout", printed)

    from passive_haptics.cli import main as phd_main

    pub, run_dir = graph
    launcher = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(600)"])
    path = os.path.join(run_dir, "graph.json")
    manifest = json.loads(open(path).read()) | {"launcher_pid": launcher.pid}
    with open(path, "w") as fh:
        json.dump(manifest, fh)

    def stop_after_one():
        wait_subscribed(pub, "joint_state")
        pub.publish("joint_state", JointState, joint_state(0.3))
        printed.event.wait(60)
        launcher.kill()
        launcher.wait()

    stopper = threading.Thread(target=stop_after_one)
    stopper.start()
    try:
        assert phd_main(["topic", "echo", "joint_state", "--run-dir", run_dir, "--json"]) == 0
    finally:
        stopper.join(timeout=60)
        launcher.kill()
        launcher.wait()
    err = capsys.readouterr().err
    assert [json.loads(line)["q_rad"][0] for line in printed.getvalue().splitlines()] == [0.3]
    assert (f"# graph 'fake' stopped (its launcher, pid {launcher.pid}, has ended): 1 message(s) on 'joint_state'; "
            "nothing more will come") in err


def test_topic_list_verbose_names_an_external_publisher(graph, capsys):
    """`phd topic list -v`: a topic published outside the graph ([[external]]) says so, not `None`."""
    from passive_haptics.cli import main as phd_main

    pub, run_dir = graph
    path = os.path.join(run_dir, "graph.json")
    manifest = json.loads(open(path).read())
    manifest["topics"]["cvt_ratio"] = {"type": "CvtRatio", "endpoint": "tcp://127.0.0.1:1", "publisher": None,
                                       "subscribers": ["sim_device"]}
    with open(path, "w") as fh:
        json.dump(manifest, fh)
    assert phd_main(["topic", "list", "-v", "--run-dir", run_dir]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines == ["cvt_ratio  [CvtRatio]  (outside the graph: [[external]]) -> sim_device",
                     "joint_state  [JointState]  p -> (no subscribers)"]
