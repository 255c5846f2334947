"""The in-process executor (graph/inproc.py): the same graph in one process, on simulated lockstep time.

Equivalence with the multi-process launcher on the control topics of the three experiments, the whole
log reproducible run to run, the scheduler's documented order, and the refusals before anything starts.
"""

import json
import os

import pytest

from graphutil import REPO, run_inproc, write
from passive_haptics.cli import main as phd_main
from passive_haptics import api
from passive_haptics.graph.inproc import SIM_ORIGIN_NS, refusals
from passive_haptics.graph.launch import LaunchError, load_launch
from passive_haptics.graph.node import Timer
from passive_haptics.records.compare import compare_logs
from passive_haptics.records.mcaplog import LogReader

CONTROL_TOPICS = ("joint_state", "wall_contact", "brake_command", "brake_drive", "device_truth")
EXPERIMENTS = {
    "virtual_wall": ("virtual_wall.toml", "sim_duration=2.5"),
    "path_guidance_a": ("path_guidance.toml", "case=a", "sim_duration=2.0"),
    "wall_corner": ("wall_corner.toml", "sim_duration=2.5"),
}


def run(executor: str, file: str, run_dir: str, *args: str) -> str:
    """One lockstep run (seed 3) by ``api.run``, without its post-run report; returns the log's path."""
    overrides = dict(a.split("=", 1) for a in ("clock=lockstep", "seed=3", *args))
    desc = api.LaunchDescription.load(os.path.join(REPO, "launch", file), run_dir=run_dir, **overrides)
    assert api.run(desc, executor, run_dir).exit_code == 0
    return os.path.join(run_dir, "log.mcap")


@pytest.mark.process
@pytest.mark.timeout(300)
@pytest.mark.parametrize("name", list(EXPERIMENTS))
def test_both_executors_give_the_same_control_topics(tmp_path, name):
    file, *args = EXPERIMENTS[name]
    processes = run("processes", file, str(tmp_path / "processes"), *args)
    inproc = run("inproc", file, str(tmp_path / "inproc"), *args)
    diffs = compare_logs(processes, inproc, topics=CONTROL_TOPICS)
    assert all(d.identical and d.count_a > 100 for d in diffs), "\n".join(map(str, diffs))
    manifest = json.load(open(tmp_path / "inproc" / "graph.json"))
    assert manifest["executor"] == "inproc" and manifest["state"] == "stopped"
    assert json.load(open(tmp_path / "processes" / "graph.json"))["executor"] == "processes"


TAPPED = """
[launch]
clock = "lockstep"
executor = "inproc"

[[include]]
file = "{launch}/virtual_wall.toml"
args = {{ clock = "lockstep", sim_duration = 1.2, seed = 3 }}

[[node]]
name = "tap"
module = "tap"
params = {{ include_status = true }}
"""


@pytest.fixture(scope="module")
def tapped(tmp_path_factory):
    """virtual_wall with a tap (every message as delivered, node_status too), run twice in this process."""
    base = tmp_path_factory.mktemp("tapped")
    launch = write(str(base / "tapped.toml"), TAPPED.format(launch=os.path.join(REPO, "launch")))
    runs = []
    assert load_launch(launch).executor == "inproc"
    for i in range(2):
        run_dir = str(base / f"run{i}")
        assert run_inproc(launch, run_dir)[0] == 0
        runs.append(run_dir)
    return runs


def tap_lines(run_dir: str) -> list[dict]:
    return [json.loads(line) for line in open(os.path.join(run_dir, "tap.jsonl"))]


@pytest.mark.process
def test_two_inproc_runs_give_the_same_log_on_every_topic(tapped):
    a, b = (os.path.join(r, "log.mcap") for r in tapped)
    topics = list(LogReader(a).topics())
    assert "node_status" in topics and "scene" in topics and "brake_status" in topics
    diffs = compare_logs(a, b, topics=topics, ignore=frozenset({"pid"}), align="seq")  # header stamps included
    assert all(d.identical for d in diffs), "\n".join(map(str, diffs))
    assert {d.topic: d.count_a for d in diffs}["node_status"] > 20


@pytest.mark.process
def test_a_recorder_sees_every_message_in_publication_order_stamped_on_simulated_time(tapped):
    lines = tap_lines(tapped[0])
    stamps = [m["msg"]["stamp_ns"] for m in lines]
    assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps)  # one publication after another
    js = [m["msg"] for m in lines if m["topic"] == "joint_state"]
    ticks = [s["stamp_ns"] // 1_000_000 * 1_000_000 for s in js]
    assert [b - a for a, b in zip(ticks, ticks[1:])] == [1_000_000] * (len(ticks) - 1)  # one device period a tick
    assert len(js) == 1201
    first_scene = next(m["msg"]["stamp_ns"] for m in lines if m["topic"] == "scene")
    assert first_scene < js[0]["stamp_ns"]  # the wall's on_ready scene comes before the first sample
    # every command of a tick follows its state within the tick's instant
    commands = [m["msg"] for m in lines if m["topic"] == "brake_command"]
    assert [c["source_stamp_ns"] for c in commands] == [s["stamp_ns"] for s in js]
    assert all(c["stamp_ns"] - c["source_stamp_ns"] < 1_000_000 for c in commands)


@pytest.mark.process
def test_heartbeats_run_on_simulated_time(tapped):
    status = [m["msg"] for m in tap_lines(tapped[0]) if m["topic"] == "node_status" and m["msg"]["node"] == "planner"]
    states = [s["state"] for s in status]
    assert states[:3] == ["starting", "ready", "running"] and states[-1] == "stopping"
    beats = [s["uptime_s"] for s in status if s["state"] == "running"][1:]
    assert beats == pytest.approx([0.5 * k for k in range(1, len(beats) + 1)]) and len(beats) == 2
    assert status[-1]["counters"]["published"] >= 2 * 1201  # a command and a contact per state, all counted


def test_a_timer_runs_on_its_injected_time():
    now = [SIM_ORIGIN_NS]
    fired = []
    t = Timer(0.01, lambda: fired.append(now[0]), time_ns=lambda: now[0])
    t.start()
    now[0] += 9_000_000
    assert not t.due(now[0])
    t.postpone()  # a watchdog's look put off: one period from the injected now
    now[0] += 10_000_000
    assert t.due(now[0]) and t.next_ns == now[0] + 10_000_000


@pytest.mark.parametrize("args,named", [
    (["clock=realtime"], ["the graph's clock is realtime", "clock=lockstep"]),
    (["clock=lockstep", "device=can"], ["can_server: a plain executable", "can_sensing: module", "brake: module"]),
    (["clock=lockstep", "viz=foxglove"], ["foxglove"]),
])
def test_what_cannot_run_in_one_process_is_a_launch_error_naming_it(tmp_path, capsys, args, named):
    code = phd_main(["launch", os.path.join(REPO, "launch", "virtual_wall.toml"), *args, "--inproc",
                     "--run-dir", str(tmp_path / "run"), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and "launch.executor" in err and all(n in err for n in named), err
    assert not (tmp_path / "run" / "graph.json").exists()  # nothing started


def test_the_executor_key_is_the_top_files_and_checked(tmp_path):
    bad = write(str(tmp_path / "bad.toml"), '[launch]\nexecutor = "threads"\n[[node]]\nname = "r"\nmodule = "relay"\n')
    with pytest.raises(LaunchError, match="launch.executor: expected one of"):
        load_launch(bad)
    desc = load_launch(os.path.join(REPO, "launch", "virtual_wall.toml"), {"clock": "lockstep"})
    assert desc.executor == "processes" and refusals(desc) == []


def test_a_node_in_one_process_is_handed_the_published_map_and_a_recorder_its_bytes(tmp_path):
    """The in-process bus hands a decoding subscriber the checked map itself (as a container does), a recorder
    (``records_raw``) and the launcher the encoded payload, byte for byte what ZeroMQ would carry."""
    from passive_haptics.graph.inproc import InprocBus, InprocLauncher, InprocPublisher, InprocSubscriber, SimulatedTime, Slot
    from passive_haptics.messages import JointState, encode

    bus = InprocBus(SimulatedTime())
    pub = InprocPublisher(bus, "inproc://source")
    decoding, raw = InprocSubscriber(bus, Slot(0, None)), InprocSubscriber(bus, Slot(1, None))
    decoding.takes_maps = True
    for sub in (decoding, raw):
        sub.connect("inproc://source")
        sub.subscribe("joint_state")
    sent = pub.publish("joint_state", JointState, JointState.make(q_rad=[0.1, 0.2], qdot_rad_s=[0.0, 0.0],
                                                                  tau_h_N_m=[0.0, 0.0], valid=[True, True]))
    assert decoding.inbox == [(b"joint_state\0", sent)] and decoding.inbox[0][1] is sent
    assert raw.inbox == [(b"joint_state\0", encode(sent))]

    desc = api.LaunchDescription.load("virtual_wall", run_dir=str(tmp_path / "run"), clock="lockstep", sim_duration=0.3)
    desc.post_run = []
    launcher = InprocLauncher(desc, str(tmp_path / "run"), quiet=True, console=False)
    assert launcher.run() == 0
    nodes = {s.child.spec.name: s.node for s in launcher.slots}
    assert nodes["planner"].subscriber.takes_maps and not nodes["logger"].subscriber.takes_maps
    counts = {t: s["count"] for t, s in LogReader(str(tmp_path / "run" / "log.mcap")).summary()["topics"].items()}
    assert counts["brake_command"] == counts["joint_state"] > 200 and nodes["planner"].counters["decode_errors"] == 0
