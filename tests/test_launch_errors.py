"""Every launch-file mistake is reported with file, key and what was expected, exit code 2, and starts nothing."""

import json
import os

import pytest

from graphutil import REPO, phd, phd_here, write
from passive_haptics.graph.launch import LaunchError, load_launch

GOOD = """
[launch]
name = "t"
duration_s = "${duration}"

[args.duration]
default = 1.0

[[node]]
name = "source"
module = "signal_source"
params = { rate_hz = 50.0 }
"""

CASES = {
    "unknown_top_key": ("[lanch]\nname = 'x'\n", "lanch", "unknown key"),
    "unknown_node_key": ("[[node]]\nname = 'a'\nmodule = 'signal_source'\nrespwan = true\n", "node[0] (a).respwan", "unknown key"),
    "wrong_type": ("[[node]]\nname = 'a'\nmodule = 'signal_source'\nrespawn = 'yes'\n", "node[0] (a).respawn", "expected true or false"),
    "wrong_param_type": ("[[node]]\nname = 'a'\nmodule = 'signal_source'\nparams = { rate_hz = 'fast' }\n",
                         "node[0] (a).params.rate_hz", "expected a number"),
    "unknown_param": ("[[node]]\nname = 'a'\nmodule = 'signal_source'\nparams = { rate = 5.0 }\n",
                      "node[0] (a).params.rate", "parameter 'rate': not a parameter of this node"),
    "unknown_module": ("[[node]]\nname = 'a'\nmodule = 'no_such_node'\n", "node[0] (a).module", "unknown node module"),
    "missing_include": ("[[include]]\nfile = 'devices/nothing.toml'\n", "include[0].file", "does not exist"),
    "unresolved": ("[[node]]\nname = 'a'\nmodule = 'signal_source'\nparams = { rate_hz = '${speed}' }\n",
                   "node[0] (a).params.rate_hz", "unresolved ${speed}"),
    "syntax": ("[[node]]\nname = 'a\nmodule = 'x'\n", "", "TOML syntax error"),
    "no_publisher": ("[[node]]\nname = 'r'\nmodule = 'relay'\n", "node[0] (r).subscribes.joint_state", "has no publisher"),
    "two_publishers": ("[[node]]\nname = 'a'\nmodule = 'signal_source'\n[[node]]\nname = 'b'\nmodule = 'signal_source'\n",
                       "node[1] (b).publishes.joint_state", "two publishers"),
    "type_mismatch": ("[[external]]\ntopic = 'joint_state'\ntype = 'WallContact'\nendpoint = 'tcp://127.0.0.1:1'\n"
                      "[[node]]\nname = 'r'\nmodule = 'relay'\nremap = { output = 'x' }\n",
                      "node[0] (r).subscribes.joint_state", "carries WallContact"),
    "duplicate_name": ("[[node]]\nname = 'a'\nmodule = 'signal_source'\n[[node]]\nname = 'a'\nmodule = 'relay'\nremap = { joint_state = 'joint_state' }\n",
                       "node[1] (a).name", "duplicate node name"),
    "bad_remap_port": ("[[node]]\nname = 'a'\nmodule = 'signal_source'\nremap = { nothing = 'x' }\n", "node[0] (a).remap.nothing", "no such port"),
    "unknown_clock": ("[launch]\nclock = 'simulated'\n", "launch.clock", "expected one of ['realtime', 'lockstep']"),
    "clock_not_a_string": ("[launch]\nclock = 1\n", "launch.clock", "expected a string"),
    "rate_out_of_range": ("[launch]\nrate_hz = 0.5\n", "launch.rate_hz", "expected a sample rate from 1 to 20000 Hz"),
    "lockstep_timeout_negative": ("[launch]\nlockstep_timeout_s = -1.0\n", "launch.lockstep_timeout_s", "≥ 0"),
    "module_and_exec": ("[[node]]\nname = 'a'\nmodule = 'signal_source'\nexec = ['true']\n", "node[0] (a)", "exactly one of"),
    "remap_onto_node_status": ("[[node]]\nname = 'a'\nmodule = 'signal_source'\nremap = { joint_state = 'node_status' }\n",
                               "node[0] (a).remap.joint_state", "reserved for node heartbeats"),
    "remap_onto_absolute_node_status": ("[[node]]\nname = 'a'\nmodule = 'signal_source'\nnamespace = 'left'\n"
                                        "remap = { joint_state = '/node_status' }\n",
                                        "node[0] (a).remap.joint_state", "reserved for node heartbeats"),
    # numbers beyond float range: TOML's 1e400 is inf, an integer literal of 401 digits stays an int
    "float_param_beyond_float_range": (f"[[node]]\nname = 'a'\nmodule = 'signal_source'\nparams = {{ rate_hz = {10**400} }}\n",
                                       "node[0] (a).params.rate_hz", "expected a number"),
    "float_list_item_beyond_float_range": (f"[[node]]\nname = 'w'\nmodule = 'wall'\nparams = {{ link_lengths_m = [{10**400}, 1.0] }}\n",
                                           "node[0] (w).params.link_lengths_m", "expected a list of numbers"),
    "float_argument_default_beyond_float_range": (f"[args.rate]\ndefault = {10**400}\n[[node]]\nname = 'a'\n"
                                                  "module = 'signal_source'\nparams = { rate_hz = '${rate}' }\n",
                                                  "node[0] (a).params.rate_hz", "expected a number"),
    "launch_rate_beyond_float_range": (f"[launch]\nrate_hz = {10**400}\n", "launch.rate_hz", "expected a sample rate"),
    "launch_duration_beyond_float_range": (f"[launch]\nduration_s = {10**400}\n", "launch.duration_s", "finite number of seconds"),
    "respawn_delay_beyond_float_range": (f"[[node]]\nname = 'a'\nmodule = 'signal_source'\nrespawn_delay_s = {10**400}\n",
                                         "node[0] (a).respawn_delay_s", "expected a finite delay"),
    "wall_point_beyond_float_range": (f"[[node]]\nname = 'w'\nmodule = 'wall'\nparams = {{ walls = [{{ id = 'a', type = 'half_plane', "
                                      f"point_m = [{10**400}, 0.0], normal = [0.0, -1.0] }}] }}\n",
                                      "node[0] (w).params.walls", "walls[0].point_m[0]: expected a finite number"),
    "device_constant_beyond_float_range": (f"[[node]]\nname = 'd'\nmodule = 'sim_device'\n"
                                           f"params = {{ device = {{ brake_time_constant_s = {10**400} }} }}\n",
                                           "node[0] (d).params.device", "brake_time_constant_s: expected a finite number"),
    "encoder_counts_beyond_float_range": (f"[[node]]\nname = 'd'\nmodule = 'sim_device'\n"
                                          f"params = {{ device = {{ counts_per_rev = {10**400} }} }}\n",
                                          "node[0] (d).params.device", "counts_per_rev: expected an integer from 1 to 2**32"),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_mistake_reported(tmp_path, case):
    text, key, expected = CASES[case]
    path = write(str(tmp_path / "bad.toml"), text)
    with pytest.raises(LaunchError) as info:
        load_launch(path)
    err = info.value
    assert err.file.endswith(".toml")
    assert err.key == key, str(err)
    assert expected in err.expected, str(err)


def test_the_graphs_clock_from_arguments(tmp_path):
    """[launch] clock and rate_hz take arguments; every node's config gets them (no node declares them)."""
    path = write(str(tmp_path / "c.toml"), GOOD.replace('duration_s = "${duration}"', 'duration_s = "${duration}"\n'
                                                         'clock = "${clock}"\nrate_hz = "${rate}"')
                 + "\n[args.clock]\ndefault = 'realtime'\n\n[args.rate]\ndefault = 1000.0\n")
    desc = load_launch(path)
    assert (desc.clock, desc.rate_hz, desc.lockstep_timeout_s) == ("realtime", 1000.0, 0.5)
    desc = load_launch(path, {"clock": "lockstep", "rate": "500"})
    assert (desc.clock, desc.rate_hz) == ("lockstep", 500.0)
    assert "clock" not in desc.node("source").params
    with pytest.raises(LaunchError) as info:
        load_launch(path, {"clock": "sim"})
    assert info.value.key == "launch.clock"


def test_the_clock_is_the_top_files(tmp_path):
    write(str(tmp_path / "d.toml"), "[launch]\nclock = 'lockstep'\n\n[[node]]\nname = 'a'\nmodule = 'signal_source'\n")
    path = write(str(tmp_path / "top.toml"), "[[include]]\nfile = 'd.toml'\n")
    with pytest.raises(LaunchError) as info:
        load_launch(path)
    assert info.value.file.endswith("d.toml") and info.value.key == "launch.clock" and "top launch file" in info.value.expected
    # an included experiment that names the graph's own clock is fine (one experiment included by another)
    same = write(str(tmp_path / "same.toml"), "[launch]\nclock = 'lockstep'\n\n[[include]]\nfile = 'd.toml'\n")
    assert load_launch(same).clock == "lockstep"


def test_syntax_error_names_the_line(tmp_path):
    path = write(str(tmp_path / "bad.toml"), "[launch]\nname = 'x'\n\n[[node]]\nname = = 'a'\n")
    with pytest.raises(LaunchError, match="line 5"):
        load_launch(path)


def test_wrong_command_line_argument(tmp_path):
    path = write(str(tmp_path / "good.toml"), GOOD)
    with pytest.raises(LaunchError, match="no such argument to override"):
        load_launch(path, {"durration": "2"})
    with pytest.raises(LaunchError, match="expected a number"):
        load_launch(path, {"duration": "soon"})
    assert load_launch(path, {"duration": "2.5"}).duration_s == 2.5


def test_error_in_included_file_names_that_file(tmp_path):
    write(str(tmp_path / "devices" / "d.toml"), "[[node]]\nname = 'a'\nmodule = 'signal_source'\nparams = { joints = 1.5 }\n")
    path = write(str(tmp_path / "top.toml"), "[[include]]\nfile = 'devices/d.toml'\n")
    with pytest.raises(LaunchError) as info:
        load_launch(path)
    assert info.value.file.endswith(os.path.join("devices", "d.toml"))
    assert "expected an integer" in str(info.value)


@pytest.mark.parametrize("case", ["unknown_param", "unknown_module", "syntax"])
def test_cli_exit_2_and_nothing_started(tmp_path, case):
    text, key, expected = CASES[case]
    path = write(str(tmp_path / "bad.toml"), GOOD + text)
    run_dir = tmp_path / "run"
    r = phd("launch", path, "--run-dir", str(run_dir))
    assert r.returncode == 2
    assert "bad.toml" in r.stderr and expected in r.stderr
    assert "Traceback" not in r.stderr
    assert not run_dir.exists()  # no run directory, so no process was started


def test_dry_run_prints_wiring(tmp_path):
    path = write(str(tmp_path / "good.toml"), GOOD)
    r = phd_here("launch", path, "--dry-run", "--json")
    assert r.returncode == 0, r.stderr
    wiring = json.loads(r.stdout)
    assert wiring["topics"]["joint_state"]["publisher"] == "source"


def test_emulator_refuses_a_hardware_bus(tmp_path):
    """device=can with a real interface but the emulator left on would put fake sensor frames on the
    device's bus: rejected before anything starts, pointing at emulator=false."""
    run_dir = tmp_path / "run"
    r = phd("launch", os.path.join("launch", "virtual_wall.toml"), "--run-dir", str(run_dir), "device=can",
            "can_interface=socketcan", "can_channel=can0")
    assert r.returncode == 2 and "emulator=false" in r.stderr and "socketcan" in r.stderr, r.stderr
    assert not run_dir.exists()
    ok = phd_here("launch", os.path.join(REPO, "launch", "virtual_wall.toml"), "--dry-run", "device=can",
                  "emulator=false", "can_interface=socketcan", "can_channel=can0")
    assert ok.returncode == 0, ok.stderr


# -- plain executables are checked at load time ---------------------------------------------------
def test_missing_executable_is_a_launch_error(tmp_path):
    path = write(str(tmp_path / "bad.toml"), "[[node]]\nname = 'a'\nexec = ['/nonexistent/binary']\n")
    with pytest.raises(LaunchError) as info:
        load_launch(path)
    assert info.value.file == path and info.value.key == "node[0] (a).exec", str(info.value)
    assert "/nonexistent/binary does not exist" in info.value.expected


def test_executable_not_on_path_or_not_executable(tmp_path):
    path = write(str(tmp_path / "bad.toml"), "[[node]]\nname = 'a'\nexec = ['no-such-program-phd-test', '-x']\n")
    with pytest.raises(LaunchError, match=r"node\[0\] \(a\)\.exec: .*'no-such-program-phd-test' is not found on PATH"):
        load_launch(path)
    plain = write(str(tmp_path / "data.txt"), "not a program\n")
    os.chmod(plain, 0o644)
    path = write(str(tmp_path / "bad2.toml"), f"[[node]]\nname = 'a'\nexec = ['{plain}']\n")
    with pytest.raises(LaunchError, match="is not an executable file"):
        load_launch(path)
    path = write(str(tmp_path / "bad3.toml"), f"[[node]]\nname = 'a'\nexec = ['{tmp_path}']\n")  # a directory
    with pytest.raises(LaunchError, match="is not an executable file"):
        load_launch(path)


def test_executable_found_on_path_or_by_path(tmp_path):
    tool = write(str(tmp_path / "bin" / "phd-test-tool"), "#!/bin/sh\nexit 0\n")
    os.chmod(tool, 0o755)
    text = f"""
        [[node]]
        name = "by_name"
        exec = ["python3", "-c", "pass"]

        [[node]]
        name = "by_env_path"
        exec = ["phd-test-tool"]
        env = {{ PATH = "{tmp_path / 'bin'}" }}

        [[node]]
        name = "by_path"
        exec = ["${{launch_dir}}/bin/phd-test-tool"]
    """
    desc = load_launch(write(str(tmp_path / "ok.toml"), text))
    assert desc.node("by_name").exec[0] == "python3"
    assert desc.node("by_env_path").exec[0] == "phd-test-tool"
    assert desc.node("by_path").exec[0] == tool
    # a relative path is relative to where phd launch runs, and made absolute (nodes run in the run directory)
    r = phd("launch", "ok.toml", "--dry-run", "--json", cwd=str(tmp_path))
    assert r.returncode == 0, r.stderr
    rel = write(str(tmp_path / "rel.toml"), "[[node]]\nname = 'a'\nexec = ['bin/phd-test-tool']\n")
    r = phd("launch", rel, "--dry-run", "--json", cwd=str(tmp_path))
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["nodes"][0]["exec"] == [tool]
    r = phd("launch", rel, "--dry-run")  # from another directory the relative path names nothing
    assert r.returncode == 2 and "bin/phd-test-tool does not exist" in r.stderr, r.stderr


def test_cli_missing_executable_exit_2_and_nothing_started(tmp_path):
    path = write(str(tmp_path / "bad.toml"), GOOD + "\n[[node]]\nname = 'a'\nexec = ['/nonexistent/binary']\n")
    run_dir = tmp_path / "run"
    r = phd("launch", path, "--run-dir", str(run_dir))
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert "bad.toml: node[1] (a).exec:" in r.stderr and "does not exist" in r.stderr
    assert not run_dir.exists()


# -- global parameters must be declared by some node ------------------------------------------------
def test_global_param_no_node_declares(tmp_path):
    path = write(str(tmp_path / "bad.toml"), "[params]\nbogus_param = 3\n" + GOOD)
    with pytest.raises(LaunchError) as info:
        load_launch(path)
    assert info.value.file == path and info.value.key == "params.bogus_param"
    assert "no node declares this parameter" in info.value.expected
    r = phd_here("launch", path, "--dry-run")
    assert r.returncode == 2 and "params.bogus_param: no node declares this parameter" in r.stderr


def test_global_param_in_an_included_file_names_that_file(tmp_path):
    inc = write(str(tmp_path / "devices" / "d.toml"), "[params]\nbogus_param = 3\n")
    path = write(str(tmp_path / "top.toml"), GOOD + "\n[[include]]\nfile = 'devices/d.toml'\n")
    with pytest.raises(LaunchError) as info:
        load_launch(path)
    assert info.value.file == inc and info.value.key == "params.bogus_param"


def test_global_params_shared_across_files_and_conditions(tmp_path):
    """A global parameter is fine when one node anywhere in the launch declares it: a node of an included
    file, several nodes (each gets it), or a node or include that an `if` leaves out."""
    write(str(tmp_path / "devices" / "d.toml"), """
        [[node]]
        name = "relay"
        module = "relay"
    """)
    write(str(tmp_path / "devices" / "opt.toml"), """
        [[node]]
        name = "dev"
        module = "sim_device"
    """)
    path = write(str(tmp_path / "top.toml"), """
        [args.with_tap]
        default = false

        [args.with_dev]
        default = false

        [params]
        joints = 2            # signal_source (and brake, can_sensing) declare it
        keep_all = true       # only the relay, in an included file
        include_status = true # only the tap, left out by its condition
        operator = {}         # only sim_device, in an include left out by its condition

        [[include]]
        file = "devices/d.toml"

        [[include]]
        file = "devices/opt.toml"
        if = "${with_dev}"

        [[node]]
        name = "source"
        module = "signal_source"

        [[node]]
        name = "tap"
        module = "tap"
        if = "${with_tap}"
    """)
    desc = load_launch(path)
    assert desc.node("source").params["joints"] == 2 and desc.node("relay").params["keep_all"] is True
    assert "include_status" not in desc.node("source").params
    assert load_launch(path, {"with_tap": "true"}).node("tap").params["include_status"] is True


def test_unless_leaves_a_node_out_when_true_and_both_conditions_must_hold(tmp_path):
    write(str(tmp_path / "part.toml"), 'node = [{ name = "relay", module = "relay" }]')
    path = write(str(tmp_path / "top.toml"), """
        args = { a = { default = true }, b = { default = false } }
        include = [{ file = "part.toml", unless = "${a}" }]
        node = [{ name = "source", module = "signal_source" },
                { name = "tap", module = "tap", if = "${a}", unless = "${b}" }]
    """)
    assert {n.name for n in load_launch(path).nodes} == {"source", "tap"}
    assert {n.name for n in load_launch(path, {"b": "true"}).nodes} == {"source"}
    assert {n.name for n in load_launch(path, {"a": "false"}).nodes} == {"source", "relay"}  # the include is in
    bad = write(str(tmp_path / "bad.toml"), """
        [[node]]
        name = "source"
        module = "signal_source"
        unless = "yes"
    """)
    with pytest.raises(LaunchError) as e:
        load_launch(bad)
    assert e.value.key == "node[0] (source).unless" and "true or false" in e.value.expected


def test_the_emulated_bus_is_served_by_a_server_process_or_by_the_emulator():
    from passive_haptics.graph.launch import parse_overrides

    wall = os.path.join(REPO, "launch", "virtual_wall.toml")
    separate = load_launch(wall, parse_overrides(["device=can"]))
    assert "can_server" in {n.name for n in separate.nodes} and not separate.node("device_emulator").params["serve_bus"]
    inside = load_launch(wall, parse_overrides(["device=can", "bus_in_emulator=true"]))
    assert "can_server" not in {n.name for n in inside.nodes} and inside.node("device_emulator").params["serve_bus"]
    real = load_launch(wall, parse_overrides(["device=can", "emulator=false", "bus_in_emulator=true"]))
    assert not {"can_server", "device_emulator"} & {n.name for n in real.nodes}


@pytest.mark.parametrize("args", [
    [], ["device=can"], ["device=can", "clock=lockstep"], ["device=can", "faults=stuck"],
    ["device=can", "bus_in_emulator=true"],
    ["device=can", "emulator=false", "can_interface=socketcan", "can_channel=can0"],
])
@pytest.mark.parametrize("name", ["virtual_wall.toml", "wall_corner.toml", "path_guidance.toml"])
def test_repository_launch_files_load(name, args):
    """The experiments' global parameters (link_lengths_m, operator, device, the CAN parameters)
    are all declared by some node, for every device back-end; emulator=false leaves out the nodes that
    take [params.operator], which still counts as declared."""
    from passive_haptics.graph.launch import parse_overrides

    desc = load_launch(os.path.join(REPO, "launch", name), parse_overrides(args))
    assert desc.nodes
    for extra in (["case=b"] if name == "path_guidance.toml" else []):
        assert load_launch(os.path.join(REPO, "launch", name), parse_overrides(args + [extra])).nodes


def test_demo_launch_file_loads():
    assert {n.name for n in load_launch(os.path.join(REPO, "launch", "demo.toml")).nodes} == {"source", "relay", "tap"}


# -- include arguments must be declared by the included file --------------------------------------
def test_include_argument_not_declared(tmp_path):
    write(str(tmp_path / "d.toml"), "[args.rate]\ndefault = 50.0\n\n[[node]]\nname = 's'\nmodule = 'signal_source'\n"
                                    "params = { rate_hz = '${rate}' }\n")
    path = write(str(tmp_path / "top.toml"), "[[include]]\nfile = 'd.toml'\nargs = { rate = 20.0 }\n\n"
                                             "[[include]]\nfile = 'd.toml'\nnamespace = 'b'\nargs = { nosuch = 1 }\n")
    with pytest.raises(LaunchError) as info:
        load_launch(path)
    assert info.value.file == path and info.value.key == "include[1].args.nosuch", str(info.value)
    assert "declares no argument 'nosuch'" in info.value.expected and "rate" in info.value.expected
    r = phd_here("launch", path, "--dry-run")
    assert r.returncode == 2 and "include[1].args.nosuch" in r.stderr


def test_include_arguments_declared_and_implicit(tmp_path):
    """Explicit args that the file declares are taken; the including file's own arguments still reach it by name."""
    write(str(tmp_path / "d.toml"), "[args.rate]\ndefault = 50.0\n\n[args.joints]\ndefault = 1\n\n"
                                    "[[node]]\nname = 's'\nmodule = 'signal_source'\n"
                                    "params = { rate_hz = '${rate}', joints = '${joints}' }\n")
    path = write(str(tmp_path / "top.toml"), "[args.joints]\ndefault = 3\n\n"
                                             "[[include]]\nfile = 'd.toml'\nargs = { rate = 20.0 }\n")
    params = load_launch(path).node("s").params
    assert params["rate_hz"] == 20.0 and params["joints"] == 3


# -- times must be finite numbers -------------------------------------------------------------------
@pytest.mark.parametrize("value", ["nan", "inf", "-inf"])
def test_non_finite_command_line_number(tmp_path, value):
    path = write(str(tmp_path / "ok.toml"), GOOD)
    with pytest.raises(LaunchError) as info:
        load_launch(path, {"duration": value})
    assert info.value.key == "args.duration" and "expected a finite number" in info.value.expected
    r = phd_here("launch", path, f"duration={value}", "--dry-run")
    assert r.returncode == 2 and "args.duration" in r.stderr and "finite" in r.stderr, r.stderr


@pytest.mark.parametrize("text, key", [
    ("[launch]\nduration_s = nan\n", "launch.duration_s"),
    ("[launch]\nduration_s = inf\n", "launch.duration_s"),
    ("[launch]\nstartup_timeout_s = inf\n", "launch.startup_timeout_s"),
    ("[launch]\nstop_timeout_s = nan\n", "launch.stop_timeout_s"),
    ("[launch]\nstop_timeout_s = -1.0\n", "launch.stop_timeout_s"),
    ("[args.d]\ndefault = nan\n[launch]\nduration_s = '${d}'\n", "launch.duration_s"),
    ("[[node]]\nname = 'a'\nexec = ['python3']\nrespawn_delay_s = nan\n", "node[0] (a).respawn_delay_s"),
    ("[[node]]\nname = 'a'\nexec = ['python3']\nrespawn_delay_s = inf\n", "node[0] (a).respawn_delay_s"),
])
def test_non_finite_times_in_the_file(tmp_path, text, key):
    path = write(str(tmp_path / "bad.toml"), text)
    with pytest.raises(LaunchError) as info:
        load_launch(path)
    assert info.value.file == path and info.value.key == key, str(info.value)
    assert "finite" in info.value.expected


def test_finite_times_still_accepted(tmp_path):
    path = write(str(tmp_path / "ok.toml"), "[launch]\nduration_s = 0\nstartup_timeout_s = 2.5\nstop_timeout_s = 1\n\n"
                                            "[[node]]\nname = 'a'\nexec = ['python3']\nrespawn_delay_s = 0.5\n")
    desc = load_launch(path)
    assert (desc.duration_s, desc.startup_timeout_s, desc.stop_timeout_s) == (0.0, 2.5, 1.0)


# -- --json means something only with --dry-run -----------------------------------------------------
def test_json_without_dry_run_is_an_error(tmp_path):
    path = write(str(tmp_path / "good.toml"), GOOD)
    run_dir = tmp_path / "run"
    r = phd("launch", path, "--json", "--run-dir", str(run_dir), timeout=30)
    assert r.returncode == 2 and "--json" in r.stderr and "only with --dry-run" in r.stderr, (r.stdout, r.stderr)
    assert not run_dir.exists()


def test_lockstep_refuses_a_hardware_bus(tmp_path):
    """Lockstep switches off the wall-clock watchdogs (device time is the emulator's): never on a real bus."""
    r = phd_here("launch", os.path.join(REPO, "launch", "virtual_wall.toml"), "--dry-run", "device=can",
                 "emulator=false", "clock=lockstep", "can_interface=socketcan", "can_channel=can0")
    assert r.returncode == 2 and "virtual_wall.toml: launch.clock:" in r.stderr and "'socketcan'" in r.stderr \
        and "clock=realtime" in r.stderr, r.stderr


# -- the post-run step ------------------------------------------------------------------------------
@pytest.mark.parametrize("text, key, expected", [
    ("post_run = 'report.sh'", "launch.post_run", "expected a non-empty list of strings"),
    ("post_run = []", "launch.post_run", "expected a non-empty list of strings"),
    ("post_run = [{ a = 1 }]", "launch.post_run", "expected a non-empty list of strings"),
    ("post_run = ['/nonexistent/report']", "launch.post_run", "/nonexistent/report does not exist"),
    ("post_run = ['no-such-program-xyz', '${run_dir}']", "launch.post_run", "'no-such-program-xyz' is not found on PATH"),
    ("report = true\npost_run = ['${python}', '-c', 'pass']", "launch.post_run", "either report = true"),
    ("report = 'yes'", "launch.report", "expected true or false, got str 'yes'"),
])
def test_post_run_checked_before_start(tmp_path, text, key, expected):
    path = write(str(tmp_path / "bad.toml"), GOOD.replace('name = "t"', f'name = "t"\n{text}', 1))
    with pytest.raises(LaunchError) as info:
        load_launch(path, run_dir=str(tmp_path / "run"))
    assert info.value.key == key and expected in info.value.expected, str(info.value)


def test_post_run_command(tmp_path):
    import sys

    run_dir = str(tmp_path / "run")
    report = write(str(tmp_path / "report.toml"), GOOD.replace('name = "t"', 'name = "t"\nreport = true', 1))
    assert load_launch(report, run_dir=run_dir).post_run == [sys.executable, "-m", "passive_haptics.cli", "report", run_dir]
    own = write(str(tmp_path / "own.toml"), GOOD.replace(
        'name = "t"', 'name = "t"\npost_run = ["${python}", "-m", "mypkg.report", "${run_dir}", 3]', 1))
    assert load_launch(own, run_dir=run_dir).post_run == [sys.executable, "-m", "mypkg.report", run_dir, "3"]
    assert load_launch(write(str(tmp_path / "none.toml"), GOOD), run_dir=run_dir).post_run == []


@pytest.mark.process
def test_post_run_step_runs_after_the_graph_and_never_changes_its_exit_code(tmp_path):
    """The step runs once the graph has stopped (after the summary), with the run directory; its output
    shows, and its failure is reported without changing the exit code."""
    step = ("import os, sys; print('post-run step in', sys.argv[1], os.path.isfile(os.path.join(sys.argv[1], 'graph.json'))); "
            "print('step stderr', file=sys.stderr); sys.exit(int(sys.argv[2]))")
    for code in (0, 3):
        path = write(str(tmp_path / f"g{code}.toml"), f"""
            [launch]
            name = "post"
            post_run = ["${{python}}", "-c", "{step}", "${{run_dir}}", "{code}"]

            [[node]]
            name = "source"
            module = "signal_source"
            required = true
            params = {{ rate_hz = 50.0, exit_after_s = 0.2 }}
        """)
        run_dir = str(tmp_path / f"run{code}")
        r = phd("launch", path, "--run-dir", run_dir, "--no-console")
        assert r.returncode == 0, (r.stdout, r.stderr)
        lines = r.stdout.splitlines()
        assert lines[-1] == f"post-run step in {os.path.abspath(run_dir)} True", r.stdout
        assert any(line.startswith("  run directory: ") for line in lines[:-1])  # the summary came first
        assert "step stderr" in r.stderr
        assert ("[launch] post-run step failed (exit code 3)" in r.stderr) == (code == 3), r.stderr


@pytest.mark.process
def test_no_report_skips_the_post_run_step(tmp_path):
    """`phd launch --no-report`: the graph runs and is summarised as usual, its post-run step (report = true,
    or post_run) does not run."""
    marker = str(tmp_path / "step-ran")
    step = f"open({marker!r}, 'w').close(); print('post-run step ran')"
    path = write(str(tmp_path / "g.toml"), f"""
        [launch]
        name = "post"
        post_run = ["${{python}}", "-c", "{step}"]

        [[node]]
        name = "source"
        module = "signal_source"
        required = true
        params = {{ rate_hz = 50.0, exit_after_s = 0.2 }}
    """)
    run_dir = str(tmp_path / "run")
    r = phd_here("launch", path, "--run-dir", run_dir, "--no-console", "--no-report")
    assert r.returncode == 0, (r.stdout, r.stderr)
    assert any(line.startswith("  run directory: ") for line in r.stdout.splitlines()), r.stdout  # the summary
    assert "post-run step ran" not in r.stdout and not os.path.exists(marker)
    assert os.path.isfile(os.path.join(run_dir, "graph.json")) and not os.path.exists(os.path.join(run_dir, "report.json"))


def test_show_args_lists_a_default_file_that_does_not_exist(tmp_path):
    """--show-args lists the arguments without checking the nodes: replan.toml's default log (runs/latest/log.mcap,
    relative to where phd runs) need not exist for that; the launch itself still refuses it."""
    replan = os.path.join(REPO, "launch", "replan.toml")
    r = phd("launch", replan, "--show-args", cwd=str(tmp_path))
    assert r.returncode == 0, r.stderr
    assert "log = 'runs/latest/log.mcap'\n    the log to take the joint states from" in r.stdout
    assert "strategy = 'nearest_reference'  (one of ['nearest_reference', 'projection'])" in r.stdout
    r = phd("launch", replan, "--show-args", "strategy=projection", cwd=str(tmp_path))
    assert r.returncode == 0 and "strategy = 'projection'" in r.stdout, r.stderr
    r = phd("launch", replan, "--show-args", "stratgy=projection", cwd=str(tmp_path))
    assert r.returncode == 2 and "args.stratgy: no such argument to override" in r.stderr
    r = phd("launch", replan, "--dry-run", cwd=str(tmp_path))
    assert r.returncode == 2 and "params.file: parameter 'file': no such file" in r.stderr
    assert "Traceback" not in r.stderr


def test_show_args_names_the_included_file_of_an_argument(tmp_path):
    write(str(tmp_path / "devices" / "d.toml"), "[args.gain]\ndefault = 2.0\ndoc = 'the gain'\n"
                                                "[[node]]\nname = 'a'\nmodule = 'no_such_node'\n")
    path = write(str(tmp_path / "top.toml"), "[args.speed]\ndefault = 1\n[[include]]\nfile = 'devices/d.toml'\n")
    r = phd("launch", path, "--show-args", "gain=3")
    assert r.returncode == 0, r.stderr
    assert "speed = 1\n" in r.stdout and f"gain = 3.0  [{os.path.join('devices', 'd.toml')}]\n    the gain" in r.stdout
