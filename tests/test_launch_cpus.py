"""Where a graph's nodes run: ``realtime_cpus`` ([launch] for the realtime-priority nodes, a node's own to
place it elsewhere), resolved against this machine before anything starts, applied on the realtime clock only."""

import os
import re

import pytest

from graphutil import REPO, Graph, wait_for, write
from passive_haptics.graph.launch import LaunchError, cpu_set, load_launch, node_cpus

AVAIL = sorted(os.sched_getaffinity(0))


@pytest.mark.parametrize("value, cpus", [
    ("", ()), ("first", (0,)), ("last", (3,)), ("1", (1,)), ("0,2-3", (0, 2, 3)), (" 3-3 ", (3,)), ([2, 0, 2], (0, 2)),
])
def test_cpu_sets_are_resolved_against_the_machine(value, cpus):
    assert cpu_set(value, "f.toml", "launch.realtime_cpus", cpus=[0, 1, 2, 3]) == cpus


@pytest.mark.parametrize("value, words", [
    ("4", "not available here: 4"), ("1-0", "got '1-0'"), ("one", "got 'one'"), ("1,,2", "got '1,,2'"),
    ([1, "2"], "got list [1, '2']"), ([True], "got list [True]"), (1, "got int 1"),
])
def test_a_cpu_set_this_machine_cannot_give_names_the_key_and_what_it_has(value, words):
    with pytest.raises(LaunchError) as exc:
        cpu_set(value, "f.toml", "node[0] (planner).realtime_cpus", cpus=[0, 1, 2, 3])
    e = exc.value
    assert e.file == "f.toml" and e.key == "node[0] (planner).realtime_cpus"
    assert "CPUs of this machine (0-3)" in e.expected and words in e.expected


GRAPH = '''
[launch]
clock = "{clock}"
realtime_cpus = "{graph}"

[[node]]
name = "chain"
module = "relay"
realtime_priority = 50
remap = {{ joint_state = "a", output = "b" }}

[[node]]
name = "view"
module = "relay"
realtime_cpus = "first"
remap = {{ joint_state = "b", output = "c" }}

[[node]]
name = "other"
module = "relay"
remap = {{ joint_state = "c", output = "a" }}
'''


def cpus_of(tmp_path, clock, graph):
    desc = load_launch(write(str(tmp_path / f"{clock}{len(graph)}.toml"), GRAPH.format(clock=clock, graph=graph)))
    return {n.name: node_cpus(desc, n) for n in desc.nodes}


def test_the_graph_pins_its_realtime_nodes_and_a_node_may_go_elsewhere(tmp_path):
    assert cpus_of(tmp_path, "realtime", "last") == {"chain": (AVAIL[-1],), "view": (AVAIL[0],), "other": ()}


def test_nothing_is_pinned_without_the_graph_setting_or_on_the_lockstep_clock(tmp_path):
    assert cpus_of(tmp_path, "realtime", "") == {"chain": (), "view": (), "other": ()}
    assert cpus_of(tmp_path, "lockstep", "last") == {"chain": (), "view": (), "other": ()}


def test_a_cpu_the_machine_lacks_rejects_the_file_before_anything_starts(tmp_path):
    with pytest.raises(LaunchError) as exc:
        load_launch(write(str(tmp_path / "bad.toml"), GRAPH.format(clock="realtime", graph=str(AVAIL[-1] + 1))))
    assert exc.value.key == "launch.realtime_cpus"


def test_the_graph_is_pinned_as_its_top_file_says_an_included_experiments_setting_is_checked_only(tmp_path):
    nodes = "[[node]]" + GRAPH.format(clock="realtime", graph="").split("[[node]]", 1)[1]
    write(str(tmp_path / "inc.toml"), '[launch]\nrealtime_cpus = "last"\n' + nodes)
    top = load_launch(write(str(tmp_path / "top.toml"), '[launch]\nrealtime_cpus = "first"\n[[include]]\nfile = "inc.toml"\n'))
    assert top.realtime_cpus == (AVAIL[0],)
    write(str(tmp_path / "bad.toml"), f'[launch]\nrealtime_cpus = "{AVAIL[-1] + 1}"\n')
    with pytest.raises(LaunchError) as exc:
        load_launch(write(str(tmp_path / "top2.toml"), '[[include]]\nfile = "bad.toml"\n'))
    assert exc.value.key == "launch.realtime_cpus" and exc.value.file.endswith("bad.toml")


def allowed_cpus(pid: int) -> set[int]:
    """Every thread's CPUs (the ZeroMQ I/O thread included): /proc/PID/task/*/status Cpus_allowed_list."""
    out = set()
    for tid in os.listdir(f"/proc/{pid}/task"):
        with open(f"/proc/{pid}/task/{tid}/status") as fh:
            text = re.search(r"^Cpus_allowed_list:\s*(\S+)", fh.read(), re.M).group(1)
        out.add(cpu_set(text, "status", "Cpus_allowed_list"))
    return {c for s in out for c in s} if len(out) == 1 else out


@pytest.mark.process
def test_a_realtime_run_puts_every_thread_of_each_node_where_the_launch_file_says(tmp_path):
    """virtual_wall on the realtime clock with loop_cpus=last: the 1 kHz chain on the last CPU (graph.json says
    so, and so does the kernel for each of their threads), the logger on any; device=can would put the emulated
    device on the first."""
    with Graph(os.path.join(REPO, "launch", "virtual_wall.toml"), str(tmp_path / "run"), "clock=realtime",
               "sim_duration=60", "loop_cpus=last") as g:
        m = g.wait_running()
        nodes = {n["name"]: n for n in m["nodes"]}
        assert {n: v["cpus"] for n, v in nodes.items()} == {**{n: [AVAIL[-1]] for n in nodes}, "logger": []}
        for name, n in nodes.items():
            if name == "logger":
                continue
            wait_for(lambda n=n: allowed_cpus(n["pid"]) == {AVAIL[-1]}, 10, what=f"{name}'s threads on CPU {AVAIL[-1]}")
        assert [grp["cpus"] for grp in m["realtime"]["groups"]] == [[AVAIL[-1]], []]  # the chain; the logger
        code, _, _ = g.interrupt()
    assert code == 0
