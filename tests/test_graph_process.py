"""Real graphs: processes started by `phd launch`, real ZeroMQ sockets, real files."""

import json
import math
import os
import signal
import socket
import time

import msgpack
import pytest
import zmq

from graphutil import Graph, node_status, phd, phd_together, pid_alive, wait_for, write
from passive_haptics.graph.launch import load_launch
from passive_haptics.graph.launcher import Launcher

pytestmark = pytest.mark.process


def read_tap(run_dir, name="tap.jsonl"):
    path = os.path.join(run_dir, name)
    if not os.path.exists(path):
        return []
    with open(path) as fh:
        return [json.loads(line) for line in fh if line.endswith("\n")]


CHAIN = """
[launch]
name = "chain"
duration_s = "${duration}"

[args.duration]
default = 0.0

[args.respawn]
default = false

[[node]]
name = "source"
module = "signal_source"
params = { rate_hz = 200.0, joints = 2 }

[[node]]
name = "relay"
module = "relay"
remap = { output = "joint_state_relayed" }
respawn = "${respawn}"
respawn_delay_s = 0.2

[[node]]
name = "tap"
module = "tap"
"""


def test_messages_flow_through_a_chain(tmp_path):
    launch = write(str(tmp_path / "chain.toml"), CHAIN)
    run_dir = str(tmp_path / "run")
    with Graph(launch, run_dir, "duration=1.5") as g:
        code, out, err = g.wait(timeout=60)
    assert code == 0, err
    assert "duration 1.5 s reached" in out
    manifest = g.manifest()
    assert manifest["state"] == "stopped"
    assert {n["name"] for n in manifest["nodes"]} == {"source", "relay", "tap"}
    assert manifest["topics"]["joint_state_relayed"] == {
        "type": "JointState", "publisher": "relay", "endpoint": manifest["nodes"][1]["endpoint"], "subscribers": ["tap"]}
    assert manifest["nodes"][0]["params"]["rate_hz"] == 200.0
    # the graph's clock (no [launch] clock: realtime at the default rate), and every node's config has it
    assert manifest["clock"] == {"clock": "realtime", "rate_hz": 1000.0, "lockstep_timeout_s": 0.5}
    with open(os.path.join(run_dir, "config", "relay.json")) as fh:
        assert json.load(fh)["clock"] == "realtime"
    rows = read_tap(run_dir)
    raw = [r["msg"] for r in rows if r["topic"] == "joint_state"]
    relayed = [r["msg"] for r in rows if r["topic"] == "joint_state_relayed"]
    # 300 at 200 Hz for 1.5 s on an idle machine; how many a loaded one sends is not this test's business (no
    # timed assert): that they flowed, none lost, each traced to its input
    assert len(raw) > 20 and len(relayed) > 20
    seqs = [m["seq"] for m in raw]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs))), "sequence gap on joint_state"
    by_stamp = {m["stamp_ns"]: m for m in raw}
    for m in relayed:
        src = by_stamp[m["source_stamp_ns"]]  # every relayed sample traces to its input
        assert src["q_rad"] == m["q_rad"] and m["stamp_ns"] >= src["stamp_ns"]
    assert os.path.isfile(os.path.join(run_dir, "logs", "relay.stderr"))
    assert not os.path.exists(os.path.join(run_dir, "ipc"))


def test_remapping_namespaces_and_exact_topics(tmp_path):
    write(str(tmp_path / "arm.toml"), """
        [args.amplitude]
        default = 0.1

        [[node]]
        name = "source"
        module = "signal_source"
        params = { rate_hz = 100.0, amplitude_rad = "${amplitude}" }

        [[node]]
        name = "relay"
        module = "relay"
    """)
    launch = write(str(tmp_path / "two.toml"), """
        [[include]]
        file = "arm.toml"
        namespace = "left"
        args = { amplitude = 0.1 }

        [[include]]
        file = "arm.toml"
        namespace = "right"
        args = { amplitude = 0.2 }

        # a three-joint source on joint_state_raw: a prefix of nothing above, and never received by them
        [[node]]
        name = "raw"
        module = "signal_source"
        namespace = "left"
        params = { rate_hz = 100.0, joints = 3 }
        remap = { joint_state = "joint_state_raw" }

        [[node]]
        name = "shared"
        module = "relay"
        remap = { joint_state = "/right/output", output = "/both" }

        [[node]]
        name = "tap"
        module = "tap"
    """)
    run_dir = str(tmp_path / "run")
    with Graph(launch, run_dir) as g:
        g.wait_running()
        wait_for(lambda: len([r for r in read_tap(run_dir) if r["topic"] == "both"]) > 20, 20, what="messages on /both")
        code, _, err = g.interrupt()
    assert code == 0, err
    topics = g.manifest()["topics"]
    assert set(topics) == {"left/joint_state", "left/output", "right/joint_state", "right/output", "left/joint_state_raw", "both"}
    rows = read_tap(run_dir)

    def amplitude(topic):
        msgs = [r["msg"] for r in rows if r["topic"] == topic]
        assert msgs, topic
        return max(abs(q) for m in msgs for q in m["q_rad"]), {len(m["q_rad"]) for m in msgs}

    assert amplitude("left/output") == (pytest.approx(0.1, abs=0.01), {2})
    assert amplitude("right/output") == (pytest.approx(0.2, abs=0.02), {2})
    assert amplitude("both")[1] == {2}
    assert amplitude("left/joint_state_raw")[1] == {3}


def test_respawn_restarts_a_killed_node(tmp_path):
    launch = write(str(tmp_path / "chain.toml"), CHAIN)
    run_dir = str(tmp_path / "run")
    with Graph(launch, run_dir, "respawn=true") as g:
        g.wait_running()
        old = g.node_pid("relay")
        wait_for(lambda: any(r["topic"] == "joint_state_relayed" for r in read_tap(run_dir)), 20, what="relay output")
        os.kill(old, signal.SIGKILL)
        new = wait_for(lambda: (p := g.node_pid("relay")) != old and p, 20, what="a new relay pid")
        killed_at = time.monotonic_ns()
        assert pid_alive(new) and not pid_alive(old)
        # the new process is wired again: fresh relayed samples arrive
        wait_for(lambda: any(r["topic"] == "joint_state_relayed" and r["msg"]["stamp_ns"] > killed_at
                             for r in read_tap(run_dir)), 20, what="relayed samples after the respawn")
        node = next(n for n in g.manifest()["nodes"] if n["name"] == "relay")
        assert node["restarts"] == 1 and node["exit_codes"][0] == -signal.SIGKILL
        code, out, _ = g.interrupt()
    assert code == 0


def test_required_node_exit_stops_the_graph(tmp_path):
    launch = write(str(tmp_path / "req.toml"), """
        [[node]]
        name = "source"
        module = "signal_source"
        required = true
        params = { rate_hz = 50.0, exit_after_s = 1.0, exit_code = 3 }

        [[node]]
        name = "relay"
        module = "relay"
    """)
    run_dir = str(tmp_path / "run")
    with Graph(launch, run_dir) as g:
        code, out, err = g.wait(timeout=60)
    assert code == 1
    assert "required node source exited with code 3" in out
    for n in g.manifest()["nodes"]:
        assert not pid_alive(n["pid"])


def test_ctrl_c_leaves_no_process_and_no_socket(tmp_path):
    launch = write(str(tmp_path / "g.toml"), CHAIN + """
        [[node]]
        name = "sleeper"
        exec = ["python3", "-c", "import time; time.sleep(120)"]
    """.replace("        ", ""))
    run_dir = str(tmp_path / "run")
    with Graph(launch, run_dir) as g:
        manifest = g.wait_running()
        pids = [n["pid"] for n in manifest["nodes"]]
        ipc_dir = manifest["ipc_dir"]
        assert all(pid_alive(p) for p in pids) and os.listdir(ipc_dir)
        code, out, err = g.interrupt()
    assert code == 0, err
    assert "interrupted" in out
    assert not any(pid_alive(p) for p in pids)
    assert not os.path.exists(ipc_dir)
    assert g.manifest()["state"] == "stopped"


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_node_fed_garbage_keeps_running_and_counts(tmp_path):
    port = free_port()
    launch = write(str(tmp_path / "ext.toml"), f"""
        [[external]]
        topic = "joint_state"
        type = "JointState"
        endpoint = "tcp://127.0.0.1:{port}"

        [[node]]
        name = "relay"
        module = "relay"
        params = {{ keep_all = true }}
        optional = []

        [[node]]
        name = "tap"
        module = "tap"
    """)
    ctx = zmq.Context.instance()
    pub = ctx.socket(zmq.XPUB)
    pub.bind(f"tcp://127.0.0.1:{port}")
    run_dir = str(tmp_path / "run")
    try:
        with Graph(launch, run_dir) as g:
            manifest = g.wait_running()
            assert pub.poll(20000), "relay never subscribed"
            pub.recv()

            def js(**over):
                m = dict(type="JointState", version=1, stamp_ns=time.monotonic_ns(), seq=0, source_stamp_ns=0,
                         q_rad=[0.1, 0.2], qdot_rad_s=[0.0, 0.0], tau_h_N_m=[0.0, 0.0], valid=[True, True])
                m.update(over)
                return msgpack.packb(m)

            frame = b"joint_state\0"
            bad = [
                [frame, b"\xc1\xc1 garbage"],  # not msgpack
                [frame, msgpack.packb({"type": "WallContact", "version": 1})],  # wrong type
                [frame, js(q_rad=[math.nan, 0.0])],  # NaN
                [frame, js(q_rad=[0.1, 0.2, 0.3])],  # wrong length
                [frame, js(valid="yes")],  # wrong field type
                [frame],  # one frame only
                [frame, b"x", b"y"],  # three frames
            ]
            for frames in bad:
                pub.send_multipart(frames)  # keep_all: the relay decodes every one, however close together
            pub.send_multipart([frame, js(q_rad=[0.5, 0.6])])
            endpoint = next(n["endpoint"] for n in manifest["nodes"] if n["name"] == "relay")
            st = node_status(endpoint, "relay", predicate=lambda s: s["counters"]["decode_errors"] >= len(bad) and s["counters"]["received"] >= 1)
            assert st["counters"]["decode_errors"] == len(bad)
            assert st["state"] == "running" and pid_alive(g.node_pid("relay"))
            wait_for(lambda: any(r["topic"] == "output" and r["msg"]["q_rad"] == [0.5, 0.6] for r in read_tap(run_dir)), 10,
                     what="the valid message relayed")
            assert not any(r["topic"] == "output" and r["msg"]["q_rad"] != [0.5, 0.6] for r in read_tap(run_dir))
            code, _, _ = g.interrupt()
        with open(os.path.join(run_dir, "logs", "relay.stderr")) as fh:
            log = fh.read()
        assert "NaN" in log or "finite" in log
    finally:
        pub.close()


def test_introspection_commands(tmp_path):
    launch = write(str(tmp_path / "chain.toml"), CHAIN)
    run_dir = str(tmp_path / "run")
    with Graph(launch, run_dir, transport="tcp") as g:
        g.wait_running()
        # independent looks at the running graph, side by side (topic hz measures for its 2.5 s meanwhile)
        listed, echoed, hz, nodes, nope = phd_together([
            ["topic", "list", "--run-dir", run_dir, "--json"],
            ["topic", "echo", "joint_state_relayed", "--run-dir", run_dir, "-n", "3", "--json", "--timeout", "20"],
            ["topic", "hz", "joint_state", "--run-dir", run_dir, "--duration", "2.5", "--json"],
            ["node", "list", "--runs", str(tmp_path), "--json"],  # found as the newest running graph
            ["topic", "echo", "nope", "--run-dir", run_dir],
        ])
        r = listed
        assert r.returncode == 0, r.stderr
        assert {t["topic"] for t in json.loads(r.stdout)} == {"joint_state", "joint_state_relayed"}
        assert json.loads(r.stdout)[0]["endpoint"].startswith("tcp://127.0.0.1:")
        r = echoed
        assert r.returncode == 0, r.stderr
        msgs = [json.loads(line) for line in r.stdout.splitlines()]
        assert len(msgs) == 3 and all(m["type"] == "JointState" for m in msgs)
        r = hz
        assert r.returncode == 0, r.stderr
        rep = json.loads(r.stdout)
        assert 100 < rep["rate_hz"] < 400 and rep["lost"] == 0
        r = nodes
        assert r.returncode == 0, r.stderr
        assert {n["name"]: n["alive"] for n in json.loads(r.stdout)} == {"source": True, "relay": True, "tap": True}
        r = nope
        assert r.returncode == 2 and "no such topic" in r.stderr
        g.interrupt()
    r = phd("topic", "list", "--run-dir", run_dir)
    assert r.returncode == 2 and "not running" in r.stderr


def test_node_that_cannot_start_fails_the_launch(tmp_path):
    """An executable that passes the load-time check but cannot be exec'd (no #! line, not a binary): the
    graph is not run, what did start is stopped, and phd launch exits 1, not 0."""
    bad = write(str(tmp_path / "not_a_program"), "this is not a program\n")
    os.chmod(bad, 0o755)
    launch = write(str(tmp_path / "g.toml"), f"""
        [launch]
        duration_s = 30.0

        [[node]]
        name = "source"
        module = "signal_source"
        params = {{ rate_hz = 50.0 }}

        [[node]]
        name = "broken"
        exec = ["{bad}"]
    """)
    run_dir = str(tmp_path / "run")
    with Graph(launch, run_dir) as g:
        code, out, err = g.wait(timeout=60)
    assert code == 1, (out, err)
    assert "node broken could not be started" in out and "Exec format error" in out
    manifest = g.manifest()
    assert manifest["state"] == "stopped"
    nodes = {n["name"]: n for n in manifest["nodes"]}
    assert nodes["broken"]["exit_codes"] == [127] and nodes["broken"]["pid"] is None
    assert not pid_alive(nodes["source"]["pid"])
    with open(os.path.join(run_dir, "logs", "broken.stderr")) as fh:
        assert "cannot start" in fh.read()


def test_required_executable_exit_codes(tmp_path):
    """A required node ending with 0 ends the graph with 0 (the simulated device at the end of its
    sim_duration); with an error code, the launch fails."""
    def graph(code: int, name: str) -> Graph:
        launch = write(str(tmp_path / f"{name}.toml"), f"""
            [[node]]
            name = "source"
            module = "signal_source"
            params = {{ rate_hz = 50.0 }}

            [[node]]
            name = "device"
            exec = ["python3", "-c", "import time, sys; time.sleep(1.0); sys.exit({code})"]
            required = true
        """)
        return Graph(launch, str(tmp_path / name))

    with graph(0, "ok") as ok, graph(4, "fails") as fails:  # the two graphs side by side
        ok_result, fails_result = ok.wait(timeout=60), fails.wait(timeout=60)
    code, out, err = ok_result
    assert code == 0 and "required node device exited with code 0" in out, (out, err)
    code, out, err = fails_result
    assert code == 1 and "required node device exited with code 4" in out, (out, err)


@pytest.mark.timeout(240)
def test_graph_of_failed_nodes_does_not_report_success(tmp_path):
    """Every node exited, one of them with an error: not a success."""
    failing = write(str(tmp_path / "g.toml"), """
        [[node]]
        name = "ok"
        exec = ["python3", "-c", "pass"]

        [[node]]
        name = "fails"
        exec = ["python3", "-c", "import sys; sys.exit(3)"]
    """)
    succeeding = write(str(tmp_path / "g2.toml"), """
        [[node]]
        name = "ok"
        exec = ["python3", "-c", "pass"]
    """)
    # the two graphs side by side; a launcher's own start and end took 10-36 s of a 2-core machine at load 20
    # (imports, launch check) and once outlasted 60 s: the bound is only there to fail a launcher that never stops
    with Graph(failing, str(tmp_path / "run")) as g, Graph(succeeding, str(tmp_path / "run2")) as g2:
        (code, out, err), (code2, out2, err2) = g.wait(timeout=200), g2.wait(timeout=200)
    assert code == 1, (out, err)
    assert "all nodes exited (fails with an error)" in out
    assert code2 == 0 and "all nodes exited" in out2, (out2, err2)


class _ExitInTheWindow(Launcher):
    """The launcher, with node ``late`` made to exit in the window between its poll and the pass's decision: the
    graph.json written in that pass (state ``when``, once another node's exit is seen) waits until ``late`` has
    exited (waitid WNOWAIT: not reaped, so the launcher's next poll is the first to see it)."""

    def __init__(self, desc, run_dir, late: str, when: str):
        super().__init__(desc, run_dir, console=False)
        self.late, self.when = late, when

    def write_manifest(self, state: str) -> None:
        late = next(c for c in self.children if c.spec.name == self.late)
        if (state == self.when and late.proc is not None and not late.exit_codes
                and any(c.exit_codes for c in self.children if c is not late)):
            open(os.path.join(self.run_dir, "go"), "w").close()
            os.waitid(os.P_PID, late.proc.pid, os.WEXITED | os.WNOWAIT)
        super().write_manifest(state)


LATE = '''
[[node]]
name = "late"
exec = ["sh", "-c", "while [ ! -e go ]; do sleep 0.01; done; exit 3"]
'''


@pytest.mark.parametrize("other, when, reason", [
    ('[[node]]\nname = "ok"\nexec = ["true"]\n', "running", "all nodes exited (late with an error)"),
    ('[[node]]\nname = "device"\nexec = ["true"]\nrequired = true\n', "stopping", "required node device exited with code 0"),
], ids=["all_exited", "required_ended"])
def test_a_failure_seen_after_the_pass_that_decided_to_stop_still_fails_the_graph(tmp_path, capsys, other, when, reason):
    """The node fails after the launcher polled it, before it decided (every node gone, or a required one): it
    is not taken for a success (issue 21: the graph of a node that exited with 3 once returned 0)."""
    desc = load_launch(write(str(tmp_path / "g.toml"), other + LATE))
    launcher = _ExitInTheWindow(desc, str(tmp_path / "run"), "late", when)
    code = launcher.run()
    out = capsys.readouterr().out
    assert code == 1 and f"stopped: {reason}" in out, out
    assert [(n["name"], n["exit_code"]) for n in launcher.lost if n["exit_code"]] == [("late", 3)]


def test_recorder_subscriptions_are_shown(tmp_path):
    """tap subscribes to every topic: node list and graph.json say so, as topic list does."""
    launch = write(str(tmp_path / "chain.toml"), CHAIN)
    run_dir = str(tmp_path / "run")
    with Graph(launch, run_dir) as g:
        manifest = g.wait_running()
        tap = next(n for n in manifest["nodes"] if n["name"] == "tap")
        assert tap["subscribes_all"] is True
        assert {s["topic"] for s in tap["subscribes"].values()} == {"joint_state", "joint_state_relayed"}
        assert all(s["all_topics"] for s in tap["subscribes"].values())
        relay = next(n for n in manifest["nodes"] if n["name"] == "relay")
        assert relay["subscribes_all"] is False and list(relay["subscribes"]) == ["joint_state"]
        verbose, as_json, topics = phd_together([["node", "list", "-v", "--run-dir", run_dir],
                                                 ["node", "list", "--json", "--run-dir", run_dir],
                                                 ["topic", "list", "-v", "--json", "--run-dir", run_dir]])
        r = verbose
        assert r.returncode == 0, r.stderr
        lines = r.stdout.splitlines()
        at = next(i for i, line in enumerate(lines) if line.startswith("tap "))
        assert lines[at + 2].strip() == "subscribes: * (all topics): joint_state, joint_state_relayed", r.stdout
        r = as_json
        rows = {n["name"]: n for n in json.loads(r.stdout)}
        assert rows["tap"]["subscribes"] == ["joint_state", "joint_state_relayed"] and rows["tap"]["subscribes_all"]
        assert rows["relay"]["subscribes"] == ["joint_state"] and not rows["relay"]["subscribes_all"]
        r = topics
        listed = {t["topic"] for t in json.loads(r.stdout) if "tap" in t["subscribers"]}
        assert listed == set(rows["tap"]["subscribes"])
        code, _, err = g.interrupt()
    assert code == 0, err


def test_respawn_that_cannot_start_counts_as_a_failed_exit(tmp_path):
    """The program removes itself and fails: each respawn cannot start (exit 127, up to respawn_max),
    and the graph, whose every node has then exited with an error, fails."""
    tool = write(str(tmp_path / "vanishing.sh"), '#!/bin/sh\nrm -f "$0"\nexit 1\n')
    os.chmod(tool, 0o755)
    launch = write(str(tmp_path / "g.toml"), f"""
        [[node]]
        name = "vanishing"
        exec = ["{tool}"]
        respawn = true
        respawn_delay_s = 0.1
        respawn_max = 2
    """)
    with Graph(launch, str(tmp_path / "run")) as g:
        code, out, err = g.wait(timeout=60)
    assert code == 1, (out, err)
    node = g.manifest()["nodes"][0]
    assert node["exit_codes"] == [1, 127, 127] and node["restarts"] == 2, node
    assert "vanishing: cannot start" in out and "not respawned again" in out
