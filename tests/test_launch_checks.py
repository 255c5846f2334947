"""The launch checks that keep a graph on one device: every node resolves the graph-wide parameters (design, CVT)
alike, and a disagreement is refused at the setting that departs from the rest, naming both sides."""

import pytest

from graphutil import write
from passive_haptics.graph.launch import LaunchError, load_launch

GRAPH = """
[launch]
name = "exp"
clock = "lockstep"

[params]
design = "cvt"
{global_params}

[[node]]
name = "sim_device"
module = "sim_device"
params = {{ {sim} }}

[[node]]
name = "brake"
module = "brake"
params = {{ {brake} }}

[[node]]
name = "wall"
module = "wall"
params = {{ walls = [{{ id = "w", type = "half_plane", point_m = [0.0, 0.45], normal = [0.0, -1.0] }}]{wall} }}

[[node]]
name = "planner"
module = "planner"
params = {{ {planner} }}
"""


def graph(tmp_path, global_params="", sim="", brake="", wall="", planner="") -> str:
    return write(str(tmp_path / "exp.toml"), GRAPH.format(global_params=global_params, sim=sim, brake=brake,
                                                           wall=", " + wall if wall else "", planner=planner))


def refused(tmp_path, **settings) -> LaunchError:
    path = graph(tmp_path, **settings)
    with pytest.raises(LaunchError) as info:
        load_launch(path)
    info.value.path = path
    return info.value


def test_agreeing_nodes_are_one_graph(tmp_path):
    desc = load_launch(graph(tmp_path, global_params="cvt_ratio = 2.0", planner="cvt_ratio = 2.0"))
    assert {n.name: n.params["cvt_ratio"] for n in desc.nodes} == dict.fromkeys(("sim_device", "brake", "wall", "planner"), 2.0)


def test_one_node_departing_from_the_global_value_is_refused_at_its_setting(tmp_path):
    err = refused(tmp_path, global_params="cvt_ratio = 2.0", planner="cvt_ratio = 1.5")
    assert (err.file, err.key) == (err.path, "node[3] (planner).params.cvt_ratio")
    assert err.expected == ("node planner resolves cvt_ratio = 1.5, but brake, sim_device, wall resolve 2.0: every node "
                            "of the graph serves one device; set cvt_ratio once, globally ([params] or the launch argument)")


def test_the_global_value_is_the_common_one_even_in_the_minority(tmp_path):
    err = refused(tmp_path, global_params="cvt_ratio = 2.0", sim="cvt_ratio = 1.5", brake="cvt_ratio = 1.5",
                  wall="cvt_ratio = 1.5")
    assert err.key == "node[0] (sim_device).params.cvt_ratio"
    assert err.expected.startswith("node sim_device resolves cvt_ratio = 1.5, but planner resolves 2.0: ")


def test_without_a_global_value_the_most_taken_one_is_common(tmp_path):
    err = refused(tmp_path, brake="cvt_ratio = 1.5", wall="cvt_ratio = 1.5", planner="cvt_ratio = 1.5")
    # the one that departs set nothing itself (its default): the error names the parameter in the top file
    assert (err.file, err.key) == (err.path, "cvt_ratio")
    assert err.expected.startswith("node sim_device resolves cvt_ratio = 1.0, but brake, planner, wall resolve 1.5: ")


def test_a_departing_node_level_setting_is_named_before_a_default(tmp_path):
    err = refused(tmp_path, brake="cvt_ratio = 1.5", wall="cvt_ratio = 1.5", planner="cvt_ratio = 3.0")
    assert err.key == "node[3] (planner).params.cvt_ratio"  # sim_device's default departs too, but set nowhere
    assert err.expected.startswith("node planner resolves cvt_ratio = 3.0, but brake, wall resolve 1.5: ")


def test_two_nodes_writing_one_file_are_refused_at_the_second(tmp_path):
    """A file of the run directory has one writer (here the logger's log and the sensing node's CAN record,
    under two spellings of one path)."""
    path = write(str(tmp_path / "two.toml"), """
[[node]]
name = "source"
module = "signal_source"

[[node]]
name = "logger"
module = "logger"
params = { file = "records/x.mcap" }

[[node]]
name = "tap"
module = "logger"
params = { file = "./records//x.mcap" }
""")
    with pytest.raises(LaunchError) as info:
        load_launch(path)
    assert (info.value.file, info.value.key) == (path, "node[2] (tap).params.file")
    assert info.value.expected == (f"expected a file of its own in the run directory, but 'records/x.mcap' is also "
                                   f"written by node 'logger' ({path}: node[1] (logger).params.file)")


@pytest.mark.parametrize("namespace, length", [("", 128), ("left", 128 - len("left/"))])
def test_a_topic_of_at_most_128_bytes_namespace_included(tmp_path, namespace, length):
    """A topic name is a ZeroMQ subscription prefix and an MCAP channel: at most 128 bytes with its namespace;
    one more is refused at the port it came from."""
    def launch(n):
        return write(str(tmp_path / f"t{n}.toml"), f"[[node]]\nname = 'a'\nmodule = 'signal_source'\n"
                                                  f"namespace = '{namespace}'\nremap = {{ joint_state = '{'t' * n}' }}\n")

    desc = load_launch(launch(length))
    assert len(desc.nodes[0].publishes["joint_state"]["topic"]) == 128
    path = launch(length + 1)
    with pytest.raises(LaunchError) as info:
        load_launch(path)
    assert (info.value.file, info.value.key) == (path, "node[0] (a).publishes.joint_state")
    assert info.value.expected == "expected a topic name of at most 128 characters, namespace included, got 129"


EXTERNAL = "[[external]]\ntopic = '{topic}'\ntype = 'JointState'\nendpoint = 'tcp://127.0.0.1:1'\n"


def test_an_external_topic_is_wired_with_its_endpoint_and_bounded_like_the_others(tmp_path):
    relay = "[[node]]\nname = 'r'\nmodule = 'relay'\nremap = { output = 'out' }\n"
    desc = load_launch(write(str(tmp_path / "ext.toml"), EXTERNAL.format(topic="joint_state") + relay))
    assert desc.topics["joint_state"]["endpoint"] == "tcp://127.0.0.1:1" and desc.topics["joint_state"]["publisher"] is None
    assert desc.topics["joint_state"]["subscribers"] == ["r"]
    path = write(str(tmp_path / "long.toml"), EXTERNAL.format(topic="t" * 129) + relay)
    with pytest.raises(LaunchError) as info:
        load_launch(path)
    assert (info.value.file, info.value.key) == (path, "external[0].topic") and "got 129" in info.value.expected
    path = write(str(tmp_path / "two.toml"), EXTERNAL.format(topic="joint_state") + "[[node]]\nname = 'a'\nmodule = 'signal_source'\n")
    with pytest.raises(LaunchError) as info:
        load_launch(path)
    assert info.value.key == "node[0] (a).publishes.joint_state"
    assert info.value.expected == "topic 'joint_state' has two publishers: external endpoint tcp://127.0.0.1:1 and a"


def test_the_wired_topics_carry_exactly_their_fields(tmp_path):
    """desc.topics (graph.json's wiring): type, publisher, endpoint (an external's, else None), subscribers; an
    external also its declaration; nothing of the checks' own bookkeeping."""
    relay = "[[node]]\nname = 'r'\nmodule = 'relay'\nremap = { output = 'out' }\n"
    desc = load_launch(write(str(tmp_path / "ext.toml"), EXTERNAL.format(topic="joint_state") + relay))
    assert desc.topics["out"] == {"type": "JointState", "publisher": "r", "endpoint": None, "subscribers": []}
    ext = desc.topics["joint_state"]
    assert sorted(ext) == ["clock", "clock_window", "declared", "endpoint", "publisher", "server_key", "subscribers", "type"]


def test_two_node_publishers_of_a_topic_are_named(tmp_path):
    path = write(str(tmp_path / "two.toml"), "[[node]]\nname = 'a'\nmodule = 'signal_source'\n"
                                             "[[node]]\nname = 'b'\nmodule = 'signal_source'\n")
    with pytest.raises(LaunchError) as info:
        load_launch(path)
    assert (info.value.file, info.value.key) == (path, "node[1] (b).publishes.joint_state")
    assert info.value.expected == "topic 'joint_state' has two publishers: a and b"


def test_a_port_with_nothing_to_read_leaves_the_nodes_other_ports_wired(tmp_path):
    """An optional port without a publisher, or a port on node_status (the heartbeats, not a graph topic), is
    skipped; the node's later ports are still wired. The recorder (subscribes_all) is on every topic, once."""
    desc = load_launch(write(str(tmp_path / "opt.toml"), """
[[node]]
name = "wall"
module = "wall"
params = { walls = [{ id = "w", type = "half_plane", point_m = [0.0, 0.45], normal = [0.0, -1.0] }] }

[[node]]
name = "planner"
module = "planner"
optional = ["joint_state"]

[[node]]
name = "p2"
module = "planner"
remap = { joint_state = "node_status", brake_command = "bc2", wall_contact = "wc2", planner_diagnostics = "pd2" }

[[node]]
name = "r"
module = "relay"
remap = { joint_state = "node_status", output = "relayed" }

[[node]]
name = "logger"
module = "logger"
"""))
    # p2's scene port comes after its port on node_status: still wired
    assert desc.topics["scene"]["subscribers"] == ["planner", "p2", "logger"]
    assert "joint_state" not in desc.topics and "node_status" not in desc.topics
    assert all(t["subscribers"].count("logger") == 1 for t in desc.topics.values())


def test_a_type_mismatch_names_the_external_publisher(tmp_path):
    path = write(str(tmp_path / "t.toml"), "[[external]]\ntopic = 'joint_state'\ntype = 'WallContact'\n"
                                           "endpoint = 'tcp://127.0.0.1:1'\n[[node]]\nname = 'r'\nmodule = 'relay'\n"
                                           "remap = { output = 'x' }\n")
    with pytest.raises(LaunchError) as info:
        load_launch(path)
    assert info.value.expected == ("topic 'joint_state' carries WallContact (from an external endpoint) but this port "
                                   "expects JointState")


def test_a_subscription_to_a_topic_beyond_128_bytes_is_refused_at_its_port(tmp_path):
    path = write(str(tmp_path / "s.toml"), f"[[node]]\nname = 'r'\nmodule = 'relay'\nremap = {{ joint_state = '{'t' * 129}' }}\n")
    with pytest.raises(LaunchError) as info:
        load_launch(path)
    assert (info.value.file, info.value.key) == (path, "node[0] (r).subscribes.joint_state")


def test_one_node_alone_agrees_with_itself(tmp_path):
    desc = load_launch(write(str(tmp_path / "one.toml"), "[[node]]\nname = 'planner'\nmodule = 'planner'\n"
                                                         "optional = ['joint_state', 'scene']\n"))
    assert [n.name for n in desc.nodes] == ["planner"] and desc.nodes[0].params["design"] == "2link"
