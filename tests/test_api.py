"""passive_haptics.api: docs/api.md's code runs as it stands; a live graph stopped by Ctrl-C leaves no node behind;
a description built in code is checked as a file is."""

import os
import re
import signal
import sys
import threading
import time

import pytest

from graphutil import REPO, pid_alive
from passive_haptics import api

DOC = os.path.join(REPO, "docs", "api.md")


def code_blocks(path: str) -> list[str]:
    return re.findall(r"```python\n(.*?)```", open(path).read(), flags=re.S)


@pytest.mark.process
@pytest.mark.timeout(600)
def test_the_docs_walk_through_runs(tmp_path, monkeypatch):
    blocks = code_blocks(DOC)
    assert len(blocks) >= 8
    monkeypatch.chdir(tmp_path)
    scope: dict = {}
    for i, block in enumerate(blocks):
        try:
            exec(compile(block, f"docs/api.md block {i}", "exec"), scope)
        except Exception as exc:
            raise AssertionError(f"docs/api.md block {i} fails: {type(exc).__name__}: {exc}\n{block}") from exc
    assert os.path.getsize(tmp_path / "runs" / "theta1.png") > 0
    assert (tmp_path / "runs" / "wall-inproc" / "report.json").is_file()


def test_a_built_description_is_checked_as_a_file_and_names_its_key():
    with pytest.raises(api.LaunchError) as info:
        api.LaunchDescription.build("mine", [api.node("wall", name="w"), api.node("wall", name="w")])
    assert info.value.file == "<mine>" and "w" in str(info.value)
    with pytest.raises(api.LaunchError) as info:
        api.LaunchDescription.build("mine", [api.node("wall")], clock="sundial")
    assert (info.value.file, info.value.key) == ("<mine>", "launch.clock")
    desc = api.LaunchDescription.build("mine", [api.node("wall", params={"update_rate_hz": 50.0}, remap={"scene": "world"})])
    assert desc.nodes[0].params["update_rate_hz"] == 50.0 and desc.nodes[0].publishes["scene"]["topic"] == "world"
    assert desc.files == [] and desc.built


def test_a_node_class_must_be_its_modules_node():
    from passive_haptics.graph.node import Node

    class Stray(Node):
        pass

    with pytest.raises(TypeError, match="NODE"):
        api.node(Stray)


def test_a_run_directory_that_holds_a_run_is_refused(tmp_path):
    (tmp_path / "graph.json").write_text("{}")
    desc = api.LaunchDescription.load("virtual_wall", clock="lockstep")
    with pytest.raises(api.RunDirError, match="already holds a run"):
        api.run(desc, "inproc", str(tmp_path))


@pytest.mark.process
@pytest.mark.timeout(300)
def test_ctrl_c_while_waiting_stops_the_live_graph_and_leaves_no_node(tmp_path, request):
    # Ctrl-C as the interpreter has it, whatever an earlier in-process command of this worker left behind
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    request.addfinalizer(lambda: signal.signal(signal.SIGINT, previous))
    graph = api.start(api.LaunchDescription.load("virtual_wall", sim_duration=60.0), run_dir=str(tmp_path / "run"))
    pids = [n["pid"] for n in graph.client.manifest["nodes"]]
    assert pids and all(pid_alive(p) for p in pids)

    main = threading.main_thread().ident
    heard: list = []

    def interrupt() -> None:  # once the main thread waits in wait(): Ctrl-C, as a notebook's interrupt
        # no assert here: a failure in this thread would only leave wait() to its 60 s end (seen under load:
        # the 10 s echo timed out, and no Ctrl-C came); what it heard is checked below
        heard.extend(graph.echo("joint_state", count=1, timeout_s=50.0))
        for _ in range(6000):
            frame = sys._current_frames().get(main)
            names = set()
            while frame is not None:
                names.add(frame.f_code.co_name)
                frame = frame.f_back
            if "wait" in names and "test_ctrl_c_while_waiting_stops_the_live_graph_and_leaves_no_node" in names:
                break
            time.sleep(0.01)
        os.kill(os.getpid(), signal.SIGINT)

    threading.Thread(target=interrupt, daemon=True).start()
    with pytest.raises(KeyboardInterrupt):
        graph.wait()
    assert heard, "the live graph published no joint_state"
    assert not graph.running
    assert not [p for p in pids if pid_alive(p)]
    result = api.RunResult(graph.run_dir, 1)
    assert result.graph["state"] == "stopped" and "interrupted" in result.stop_reason


GRAPH = [api.node("signal_source", "source", params={"rate_hz": 50.0}), api.node("relay", remap={"output": "relayed"}),
         api.node("tap"), api.node("relay", "again", respawn=True, remap={"joint_state": "relayed", "output": "twice"})]
CONTAINER_MISTAKES = {  # a [[container]] built in code: the launch file's checks, at the file's keys (test_container.py)
    "unknown_node": ([api.container("c1", ["source", "nope"])], "container[0] (c1).nodes[1]", "no node 'nope' in the graph"),
    "in_two": ([api.container("c1", ["source", "relay"]), api.container("c2", [GRAPH[1]])], "container[1] (c2).nodes[0]",
               "already in container 'c1'"),
    "a_recorder": ([api.container("c1", [GRAPH[0], GRAPH[2]])], "container[0] (c1).nodes[1]",
                   "must run in a process of its own: it records or shows the whole graph"),
    "respawned": ([api.container("c1", ["source", "again"])], "container[0] (c1).nodes[1]", "respawn = true"),
    "a_nodes_name": ([api.container("relay", ["source"])], "container[0] (relay).name", "already names a node"),
    "no_nodes": ([api.container("c1", [])], "container[0] (c1).nodes", "non-empty list of node names"),
    "unknown_key": ([api.container("c1", ["source"], cpus=[0])], "container[0].cpus", "unknown key"),
    "bad_priority": ([api.container("c1", ["source"], priority=120)], "container[0] (c1).realtime_priority",
                     "SCHED_FIFO priority 1-99"),
}


@pytest.mark.parametrize("case", sorted(CONTAINER_MISTAKES))
def test_a_container_built_in_code_is_checked_as_a_files_and_names_its_key(case):
    containers, key, expected = CONTAINER_MISTAKES[case]
    with pytest.raises(api.LaunchError) as info:
        api.LaunchDescription.build("mine", GRAPH, containers=containers)
    assert (info.value.file, info.value.key) == ("<mine>", key), str(info.value)
    assert expected in info.value.expected, str(info.value)


def test_a_container_takes_node_tables_and_their_namespaces():
    nodes = [api.node("signal_source", "source", namespace="left"), api.node("relay", namespace="left")]
    desc = api.LaunchDescription.build("mine", nodes, containers=[api.container("c1", nodes, stall_timeout_s=0.5)])
    (con,) = desc.containers
    assert con.nodes == ["left/source", "left/relay"] and con.stall_timeout_s == 0.5
    assert desc.node("left/relay").container == "c1"


CHAIN = ["sim_device", "wall", "planner", "brake"]
LOCKSTEP = {"clock": "lockstep", "seed": 3, "sim_duration": 0.6}


@pytest.mark.process
@pytest.mark.timeout(300)
def test_a_composed_graph_built_in_code_gives_the_compose_loop_runs_control_topics(tmp_path):
    """The virtual wall with its control chain in a container built in code, run in processes (the container
    process runs it), against the launch file's compose=loop run on the in-process executor: the same container,
    and the same control topics, message for message (lockstep)."""
    from passive_haptics.records.compare import compare_logs

    wall = os.path.join(REPO, "launch", "virtual_wall.toml")
    built = api.LaunchDescription.build("wall_composed", [], include=[{"file": wall, "args": LOCKSTEP}],
                                        containers=[api.container("loop", CHAIN)], clock="lockstep")
    loaded = api.LaunchDescription.load(wall, compose="loop", **LOCKSTEP)
    fields = ("name", "nodes", "realtime_priority", "realtime_cpus", "stall_timeout_s", "required")
    assert [[getattr(c, f) for f in fields] for c in built.containers] == \
        [[getattr(c, f) for f in fields] for c in loaded.containers]
    composed = api.run(built, "processes", str(tmp_path / "built"))
    assert composed.ok and [c["name"] for c in composed.graph["containers"]] == ["loop"]
    assert {n["name"] for n in composed.graph["nodes"] if n["container"] == "loop"} == set(CHAIN)
    inproc = api.run(loaded, "inproc", str(tmp_path / "loaded"))
    diffs = compare_logs(inproc.log_path, composed.log_path, topics=("joint_state", "wall_contact", "brake_command",
                                                                    "brake_drive", "device_truth"))
    assert all(d.identical and d.count_a > 300 for d in diffs), "\n".join(map(str, diffs))
