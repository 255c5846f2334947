"""Component containers (graph/container.py): several nodes in one process, messages handed over in memory.

The launch checks of ``[[container]]``, the ``compose`` argument of the shipped experiments, the hand-over
itself (the published map to the composed subscriber, the same bytes on ZeroMQ), and the composed graph
running: graph.json and ``phd node list`` name the container, every topic reaches the logger.
"""

import json
import os
import time

import pytest
import zmq

from graphutil import REPO, Graph, first_message, phd, wait_for, write
from passive_haptics import api
from passive_haptics.graph.container import build
from passive_haptics.graph.launch import LaunchError, load_launch
from passive_haptics.graph.node import NodeConfig
from passive_haptics.messages import BrakeCommand, BrakeDrive, JointState, encode
from passive_haptics.records.compare import compare_logs
from passive_haptics.records.mcaplog import LogReader

CONTROL_TOPICS = ("joint_state", "wall_contact", "brake_command", "brake_drive", "device_truth")

GRAPH = """
[launch]
name = "c"
duration_s = 1.0

[[node]]
name = "source"
module = "signal_source"
params = {{ rate_hz = 50.0 }}

[[node]]
name = "relay"
module = "relay"
remap = {{ output = "joint_state_relayed" }}

[[node]]
name = "tap"
module = "tap"

[[node]]
name = "clock"
exec = ["${{python}}", "-c", "pass"]

[[node]]
name = "again"
module = "relay"
respawn = true
remap = {{ joint_state = "joint_state_relayed", output = "joint_state_twice" }}
{containers}
"""

MISTAKES = {
    "unknown_node": ('[[container]]\nname = "c1"\nnodes = ["source", "nope"]\n', "container[0] (c1).nodes[1]",
                     "no node 'nope' in the graph"),
    "in_two": ('[[container]]\nname = "c1"\nnodes = ["source", "relay"]\n[[container]]\nname = "c2"\nnodes = ["relay"]\n',
               "container[1] (c2).nodes[0]", "already in container 'c1'"),
    "a_recorder": ('[[container]]\nname = "c1"\nnodes = ["source", "tap"]\n', "container[0] (c1).nodes[1]",
                   "must run in a process of its own: it records or shows the whole graph"),
    "an_executable": ('[[container]]\nname = "c1"\nnodes = ["clock", "source"]\n', "container[0] (c1).nodes[0]",
                      "must run in a process of its own: a plain executable"),
    "respawned": ('[[container]]\nname = "c1"\nnodes = ["source", "again"]\n', "container[0] (c1).nodes[1]",
                  "respawn = true"),
    "a_nodes_name": ('[[container]]\nname = "relay"\nnodes = ["source"]\n', "container[0] (relay).name",
                     "already names a node"),
    "no_nodes": ('[[container]]\nname = "c1"\nnodes = []\n', "container[0] (c1).nodes", "non-empty list of node names"),
    "unknown_key": ('[[container]]\nname = "c1"\nnodes = ["source"]\npriority = 3\n', "container[0].priority", "unknown key"),
    "bad_priority": ('[[container]]\nname = "c1"\nnodes = ["source"]\nrealtime_priority = 120\n',
                     "container[0] (c1).realtime_priority", "SCHED_FIFO priority 1-99"),
}


@pytest.mark.parametrize("case", sorted(MISTAKES))
def test_a_wrong_container_is_a_launch_error_at_its_key(tmp_path, case):
    text, key, expected = MISTAKES[case]
    path = write(str(tmp_path / "c.toml"), GRAPH.format(containers=text))
    with pytest.raises(LaunchError) as info:
        load_launch(path)
    assert info.value.file == path and info.value.key == key, str(info.value)
    assert expected in info.value.expected, str(info.value)


def test_the_command_line_says_which_node_and_exits_2(tmp_path):
    path = write(str(tmp_path / "c.toml"), GRAPH.format(containers=MISTAKES["unknown_node"][0]))
    proc = phd("launch", path, "--run-dir", str(tmp_path / "run"))
    assert proc.returncode == 2, proc.stderr
    assert "container[0] (c1).nodes[1]: no node 'nope'" in proc.stderr and "Traceback" not in proc.stderr
    assert not os.path.exists(tmp_path / "run")


def test_a_container_holds_its_nodes_in_the_graphs_order_at_their_highest_priority(tmp_path):
    path = write(str(tmp_path / "c.toml"), GRAPH.format(containers='[[container]]\nname = "c1"\nnodes = ["relay", "source"]\n'))
    desc = load_launch(path)
    (con,) = desc.containers
    assert con.nodes == ["source", "relay"] and con.realtime_priority == 0 and not con.required
    assert desc.node("relay").container == "c1" and desc.node("tap").container == ""


@pytest.mark.parametrize("file,args,sensing", [
    ("virtual_wall.toml", (), "sim_device"), ("virtual_wall.toml", ("device=can",), "can_sensing"),
    ("path_guidance.toml", ("case=a",), "sim_device"), ("wall_corner.toml", (), "sim_device"),
    ("wall_corner.toml", ("device=can",), "can_sensing"),
])
def test_compose_loop_puts_the_control_chain_of_each_experiment_in_one_container(file, args, sensing):
    overrides = dict(a.split("=", 1) for a in args)
    path = os.path.join(REPO, "launch", file)
    assert load_launch(path, overrides).containers == []  # compose=none, the default
    desc = load_launch(path, {**overrides, "compose": "loop"})
    (con,) = desc.containers
    assert sorted(con.nodes) == sorted([sensing, "wall", "planner", "brake"])
    assert con.realtime_priority == 50 and con.required  # the chain's priority; the brake and the wall are required
    separate = {n.name for n in desc.nodes if not n.container}
    assert "logger" in separate and (device_side := separate - {"logger"}) == (
        {"can_server", "device_emulator"} if sensing == "can_sensing" else set()), device_side


def test_the_handed_over_map_is_the_published_one_and_zeromq_carries_its_bytes(tmp_path):
    source_ep, probe_ep = f"ipc://{tmp_path}/source.sock", f"ipc://{tmp_path}/probe.sock"
    source = NodeConfig(name="source", module="passive_haptics.nodes.signal_source", pub_endpoint=source_ep,
                        topics={"joint_state": "joint_state"}, expected_subscribers={"joint_state": 2})
    probe = NodeConfig(name="probe", module="containerprobe", pub_endpoint=probe_ep,
                       topics={"joint_state": "joint_state", "state": "probe_state", "command": "probe_command"},
                       connect={"joint_state": [source_ep]})
    executor = build([source, probe], {"source": source_ep, "probe": probe_ep})
    assert source.expected_subscribers == {"joint_state": 1}  # the probe's subscription is made in memory
    src, prb = (s.node for s in executor.slots)
    assert prb.subscriber.endpoints == set()  # no ZeroMQ connection to a publisher of its container
    outside = zmq.Context.instance().socket(zmq.SUB)
    outside.setsockopt(zmq.LINGER, 0)
    outside.connect(source_ep)
    outside.subscribe(b"joint_state\0")
    try:
        for slot in executor.slots:
            executor.setup(slot)
        wait_for(src.wired, 30, what="the outside subscriber")
        sent = src.publish("joint_state", JointState.make(q_rad=[0.1, 0.2], qdot_rad_s=[0.0, 0.5], tau_h_N_m=[0.0, 0.0],
                                                          valid=[True, True]))
        executor.deliver()
        assert len(prb.got) == 1 and prb.got[0] is sent  # the map itself: neither encoded nor decoded for it
        assert prb.counters["received"] == 1 and prb.counters["decode_errors"] == 0
        assert outside.poll(30_000), "nothing on ZeroMQ"
        assert outside.recv_multipart() == [b"joint_state\0", encode(sent)]  # byte for byte
    finally:
        outside.close()
        for slot in executor.slots:
            executor.end(slot)


def test_the_brakes_watchdog_looks_inside_the_container_and_releases_a_command_gone_stale(tmp_path):
    """A command drives the brakes, then none comes: the brake node's periodic watchdog look, one of its timers, runs
    on the container executor's wall-clock timers and releases (no message wakes it)."""
    probe_ep, brake_ep = f"ipc://{tmp_path}/probe.sock", f"ipc://{tmp_path}/brake.sock"
    probe = NodeConfig(name="probe", module="containerprobe", pub_endpoint=probe_ep,
                       topics={"state": "joint_state", "command": "brake_command", "joint_state": "unused"})
    brake = NodeConfig(name="brake", module="passive_haptics.nodes.brake", pub_endpoint=brake_ep,
                       topics={"brake_command": "brake_command", "joint_state": "joint_state"},
                       connect={"brake_command": [probe_ep], "joint_state": [probe_ep]})
    executor = build([probe, brake], {"probe": probe_ep, "brake": brake_ep})
    prb, brk = (s.node for s in executor.slots)
    try:
        for slot in executor.slots:
            executor.setup(slot)
            slot.node.start_running()
        state = prb.publish("state", JointState.make(q_rad=[0.8, 1.6], qdot_rad_s=[0.0, 0.0], tau_h_N_m=[0.0, 0.0],
                                                     valid=[True, True]))
        prb.publish("command", BrakeCommand.make(torque_N_m=[0.5, 0.5], mode=[2, 2], displayable=True),
                    source_stamp_ns=state["stamp_ns"])
        executor.deliver()
        assert min(brk.current) > 0.0 and not brk.watchdog.released  # driven, from the state it was computed from
        end = time.monotonic() + 30
        while not brk.watchdog.released and time.monotonic() < end:  # the container's timers, as its loop runs them
            if executor.next_deadline_ns() is not None:
                executor.run_due(time.monotonic_ns())
            executor.deliver()
        assert brk.watchdog.released and brk.watchdog.reason in ("command_timeout", "stale_state")
        assert brk.current == [0.0, 0.0]
    finally:
        for slot in executor.slots:
            executor.end(slot)


@pytest.mark.process
@pytest.mark.timeout(180)
def test_a_composed_realtime_run_records_every_topic_and_names_its_container(tmp_path):
    run_dir = str(tmp_path / "run")
    # no end of its own (a 1.5 s run once ended under load before `phd node list` asked): stopped with Ctrl-C once
    # the brake has driven 1,500 commands, so that the log holds more than a second of the loop
    with Graph(os.path.join(REPO, "launch", "virtual_wall.toml"), run_dir, "compose=loop", "sim_duration=120") as g:
        manifest = g.wait_running()
        listed = phd("node", "list", "--run-dir", run_dir)
        listed_json = json.loads(phd("node", "list", "--run-dir", run_dir, "--json").stdout)
        brake = next(n["endpoint"] for n in manifest["nodes"] if n["name"] == "brake")
        first_message(brake, "brake_drive", BrakeDrive, timeout=120, predicate=lambda d: d["seq"] >= 1500)
        code, out, err = g.interrupt(timeout=60)
    assert code == 0, out + err
    (con,) = manifest["containers"]
    assert con["name"] == "loop" and sorted(con["nodes"]) == ["brake", "planner", "sim_device", "wall"]
    nodes = {n["name"]: n for n in manifest["nodes"]}
    assert {nodes[n]["pid"] for n in con["nodes"]} == {con["pid"]}  # one process
    assert nodes["logger"]["pid"] != con["pid"] and nodes["logger"]["container"] is None
    assert all(nodes[n]["container"] == "loop" and nodes[n]["realtime_priority"] == 50 for n in con["nodes"])
    assert "planner" in listed.stdout and "(container loop)" in listed.stdout.split("planner", 1)[1].splitlines()[0]
    assert {r["name"]: r["container"] for r in listed_json}["brake"] == "loop"
    per = LogReader(os.path.join(run_dir, "log.mcap")).summary()["topics"]
    counts = {t: s["count"] for t, s in per.items()}
    samples = counts["joint_state"]
    assert samples > 1000
    for topic in ("device_truth", "wall_contact", "brake_command", "brake_drive"):  # every one on ZeroMQ too
        assert counts[topic] >= samples - 5 and per[topic]["seq_gaps"] == 0, per[topic]


def lockstep_run(file: str, run_dir: str, *args: str) -> str:
    """One lockstep run (seed 3) in processes by ``api.run``, without its report; the log's path."""
    overrides = dict(a.split("=", 1) for a in ("clock=lockstep", "seed=3", *args))
    desc = api.LaunchDescription.load(os.path.join(REPO, "launch", file), run_dir=run_dir, **overrides)
    assert api.run(desc, "processes", run_dir).exit_code == 0
    return os.path.join(run_dir, "log.mcap")


@pytest.mark.process
@pytest.mark.timeout(400)
@pytest.mark.parametrize("file,args", [
    ("virtual_wall.toml", ("sim_duration=2.5",)),
    ("wall_corner.toml", ("sim_duration=2.5",)),
    ("virtual_wall.toml", ("device=can", "sim_duration=2.0")),
], ids=["virtual_wall", "wall_corner", "virtual_wall_can"])
def test_a_composed_lockstep_run_gives_the_process_runs_control_topics(tmp_path, file, args):
    processes = lockstep_run(file, str(tmp_path / "processes"), *args)
    composed = lockstep_run(file, str(tmp_path / "composed"), *args, "compose=loop")
    diffs = compare_logs(processes, composed, topics=CONTROL_TOPICS)
    assert all(d.identical and d.count_a > 100 for d in diffs), "\n".join(map(str, diffs))
    manifest = json.load(open(tmp_path / "composed" / "graph.json"))
    assert [c["name"] for c in manifest["containers"]] == ["loop"] and manifest["state"] == "stopped"


@pytest.mark.parametrize("clock,killed", [("realtime", True), ("lockstep", False)])
def test_a_silent_container_is_stalled_on_the_realtime_clock_only(tmp_path, clock, killed):
    """On the lockstep clock a node's heartbeats run on simulated time, which stands still until the graph starts
    (a slow logger's start-up: 15 s once under load) and while any node is late: no silence there is a stall."""
    import subprocess
    import sys

    from passive_haptics.graph.launcher import Launcher

    desc = load_launch(os.path.join(REPO, "launch", "virtual_wall.toml"), {"compose": "loop", "clock": clock})
    launcher = Launcher(desc, str(tmp_path / "run"))
    os.makedirs(launcher.run_dir)
    # the container, alive and silent, in a session of its own as the launcher starts it
    proc = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"], start_new_session=True)
    try:
        now = time.monotonic()
        for c in launcher.children:
            if c.spec.container == "loop":
                c.proc, c.started_at, c.status_at = proc, now - 20.0, now - 15.0
        launcher.graph_started_at = now - 1.0  # started a second ago: silent since the start for the realtime check
        launcher._check_stalls(now)
        assert launcher.stalled == {}
        launcher._check_stalls(now + 2.5)
        assert (launcher.stalled == {"loop": 3.5}) is killed, launcher.stalled
        assert (proc.wait(timeout=30) == -9) if killed else proc.poll() is None
    finally:
        proc.kill()
        proc.wait()
        launcher.ctx.term()
